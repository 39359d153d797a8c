"""A :class:`~edubal_drake.systems.sampled.SampledBlock` linearized by its own sample function.

:func:`linear_block` settles a block at constant inputs and takes the Jacobians of its
sample function by central differences (:func:`linearize_block`): a :class:`LinearBlock`
``x+ = A x + sum B_p u_p``, outputs ``y = S x+``, with the states that never move dropped
(:func:`reduce_constants`). The as-run model (:mod:`edubal_drake.analysis.models.as_run`) is built
from these, and so is the linear model of a law given as a SampledBlock
(:mod:`edubal_drake.controllers.linearization`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["LinearBlock", "linear_block", "linearize_block", "reduce_constants", "settle",
           "output_map"]


def linearize_block(block, inputs: dict, state: np.ndarray, eps: float = 1e-6):
    """Jacobians of a :class:`~edubal_drake.systems.sampled.SampledBlock`'s sample function.

    ``x_next = step(x, u)`` at the operating point (``state``, ``inputs``, a
    mapping port name -> value) by central differences of the block's own
    sample function (:meth:`SampledBlock.sample`). Returns ``(A, {port: B_port})``.
    """
    context = block.CreateDefaultContext()
    for name, value in inputs.items():
        block.GetInputPort(name).FixValue(context, np.asarray(value, dtype=float))
    x0 = np.asarray(state, dtype=float)
    n = len(x0)

    def step(x):
        return block.sample(context, x)

    A = np.zeros((n, n))
    for i in range(n):
        d = np.zeros(n)
        d[i] = eps
        A[:, i] = (step(x0 + d) - step(x0 - d)) / (2 * eps)
    Bs = {}
    for name, value in inputs.items():
        u0 = np.asarray(value, dtype=float)
        Bp = np.zeros((n, len(u0)))
        for j in range(len(u0)):
            d = np.zeros(len(u0))
            d[j] = eps
            block.GetInputPort(name).FixValue(context, u0 + d)
            plus = step(x0)
            block.GetInputPort(name).FixValue(context, u0 - d)
            minus = step(x0)
            Bp[:, j] = (plus - minus) / (2 * eps)
        block.GetInputPort(name).FixValue(context, u0)
        Bs[name] = Bp
    return A, Bs


def settle(block, inputs: dict, samples: int = 50) -> np.ndarray:
    """The block's state after ``samples`` samples at constant ``inputs`` (its operating point)."""
    context = block.CreateDefaultContext()
    for name, value in inputs.items():
        block.GetInputPort(name).FixValue(context, np.asarray(value, dtype=float))
    for _ in range(samples):
        block.take_sample(context)
    return block.stored_state(context)


def output_map(select, x0: np.ndarray, eps: float = 1e-6) -> np.ndarray:
    """Jacobian of an output selection ``select(x)`` (linear in practice)."""
    y0 = np.asarray(select(x0))
    S = np.zeros((len(y0), len(x0)))
    for i in range(len(x0)):
        d = np.zeros(len(x0))
        d[i] = eps
        S[:, i] = (np.asarray(select(x0 + d)) - np.asarray(select(x0 - d))) / (2 * eps)
    return S


@dataclass
class LinearBlock:
    """x+ = A x + sum B_p u_p; outputs y = S x+ (the sample's new state)."""

    A: np.ndarray
    B: dict
    S: dict

    def step(self, x, **u):
        x_new = self.A @ x
        for name, value in u.items():
            x_new = x_new + self.B[name] @ value
        return x_new

    def out(self, name, x_new):
        return self.S[name] @ x_new

    @property
    def size(self) -> int:
        return len(self.A)


def reduce_constants(block: LinearBlock, tol: float = 1e-8) -> LinearBlock:
    """Drop states that never move (x_i+ = x_i, no input): references such as a position origin.

    The blocks are linearized by central differences (step 1e-6), whose rounding is about
    1e-10 on an entry of 1: ``tol`` separates that from a real coupling.
    """
    n = len(block.A)
    keep = []
    for i in range(n):
        row = block.A[i].copy()
        row[i] -= 1.0
        moves = np.any(np.abs(row) > tol) or any(np.any(np.abs(B[i]) > tol)
                                                  for B in block.B.values())
        keep.append(moves)
    keep = np.array(keep)
    return LinearBlock(block.A[np.ix_(keep, keep)], {k: B[keep] for k, B in block.B.items()},
                        {k: S[:, keep] for k, S in block.S.items()})


def linear_block(system, inputs: dict, outputs: dict, fixed: tuple = (),
                  eps: float = 1e-6) -> LinearBlock:
    """Linearize ``system`` at its settled state; ``fixed`` inputs stay at their value; ``eps``
    the central differences' step (1e-6; 2^-4 for the C firmware's float32 blocks, whose
    rounding, 6e-8 of a value, a step of 1e-6 could not resolve)."""
    x0 = settle(system, inputs)
    A, Bs = linearize_block(system, inputs, x0, eps)
    Bs = {k: B for k, B in Bs.items() if k not in fixed}
    return reduce_constants(LinearBlock(A, Bs, {k: output_map(f, x0) for k, f in outputs.items()}))
