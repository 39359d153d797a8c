"""The linear model of a controller law given only as a Drake system (e.g. a student's LeafSystem).

:func:`linearize_law` returns ``xc+ = A xc + B y, u = C xc + D y`` at rest
(state of the default context, ``y = 0``, ``command = 0``, ``enable = 1``):

1. Drake's ``Linearize`` (the discrete linearization by automatic
   differentiation) when the system converts to AutoDiff (``ToAutoDiffXd``:
   C++ systems, ``TemplateSystem``\\ s);
2. otherwise central finite differences (step ``eps``) of its discrete update
   (``EvalUniquePeriodicDiscreteUpdate``) and of the output port; exact up to
   rounding for a linear law, the Jacobian at rest for a nonlinear one;
3. a :class:`~edubal_drake.systems.sampled.SampledBlock` by its own sample
   function (:func:`law_as_lti`, :mod:`edubal_drake.systems.linear_block`).

The rest state must be an equilibrium (``xc+ = xc``); otherwise ValueError.
"""

from __future__ import annotations

import numpy as np

from ..systems.linear_block import LinearBlock, linear_block
from .linear import LinearController

__all__ = ["linearize_law", "fix_law_inputs", "law_as_lti", "sampled_law_block"]


def fix_law_inputs(system, context, y=None) -> None:
    """Fix the law's inputs in ``context``: y (default 0), command 0, enable 1."""
    system.GetInputPort("y").FixValue(context, np.zeros(4) if y is None else np.asarray(y, float))
    if system.HasInputPort("command"):
        system.GetInputPort("command").FixValue(context, np.zeros(4))
    if system.HasInputPort("enable"):
        system.GetInputPort("enable").FixValue(context, np.ones(1))


def _discrete_state(context) -> np.ndarray:
    state = context.get_discrete_state()
    return np.concatenate([state.get_vector(i).CopyToVector()
                           for i in range(state.num_groups())]) if state.num_groups() else np.zeros(0)


def _set_discrete_state(context, x) -> None:
    state = context.get_mutable_discrete_state()
    k = 0
    for i in range(state.num_groups()):
        n = state.get_vector(i).size()
        state.get_mutable_vector(i).SetFromVector(x[k:k + n])
        k += n


def _finite_differences(system, period: float, eps: float):
    context = system.CreateDefaultContext()
    fix_law_inputs(system, context)
    x0 = _discrete_state(context)
    n = len(x0)
    out = system.GetOutputPort("wheel_speed_ref")

    def evaluate(x, y):
        _set_discrete_state(context, x)
        system.GetInputPort("y").FixValue(context, y)
        u = out.Eval(context).copy()
        if n:
            values = system.EvalUniquePeriodicDiscreteUpdate(context)
            x_next = np.concatenate([values.get_vector(i).CopyToVector()
                                     for i in range(values.num_groups())])
        else:
            x_next = np.zeros(0)
        return x_next, u

    y0 = np.zeros(4)
    x_next, _ = evaluate(x0, y0)
    if n and np.max(np.abs(x_next - x0)) > 1e-9 * max(1.0, np.max(np.abs(x0))):
        raise ValueError("controller: the law's default state is not at rest for y = 0; start "
                         "it at its equilibrium")
    A, C = np.zeros((n, n)), np.zeros((1, n))
    B, D = np.zeros((n, 4)), np.zeros((1, 4))
    for i in range(n):
        d = np.zeros(n)
        d[i] = eps
        (xp, up), (xm, um) = evaluate(x0 + d, y0), evaluate(x0 - d, y0)
        A[:, i], C[:, i] = (xp - xm) / (2 * eps), (up - um) / (2 * eps)
    for j in range(4):
        d = np.zeros(4)
        d[j] = eps
        (xp, up), (xm, um) = evaluate(x0, y0 + d), evaluate(x0, y0 - d)
        B[:, j], D[:, j] = (xp - xm) / (2 * eps), (up - um) / (2 * eps)
    return A, B, C, D


def linearize_law(system, period: float, eps: float = 1e-6):
    """The law's linear model at rest (see the module docstring).

    Returns ``(LinearController, method)`` with method ``"drake"``,
    ``"finite differences"`` or ``"sample function"``.
    """
    from pydrake.systems.primitives import Linearize

    from ..systems.sampled import SampledBlock

    if isinstance(system, SampledBlock):
        return law_as_lti(system, period), "sample function"
    context = system.CreateDefaultContext()
    fix_law_inputs(system, context)
    try:
        system.ToAutoDiffXd()
    except (RuntimeError, TypeError):
        A, B, C, D = _finite_differences(system, period, eps)
        return LinearController(A, B, C, D, period), "finite differences"
    lin = Linearize(system, context, input_port_index=system.GetInputPort("y").get_index(),
                    output_port_index=system.GetOutputPort("wheel_speed_ref").get_index(),
                    equilibrium_check_tolerance=1e-9)
    n = np.asarray(lin.A()).shape[0] if np.asarray(lin.A()).size else 0
    return LinearController(np.asarray(lin.A()).reshape(n, n), np.asarray(lin.B()).reshape(n, 4),
                            np.asarray(lin.C()).reshape(1, n), np.asarray(lin.D()).reshape(1, 4),
                            period), "drake"


def sampled_law_block(law_system, eps: float = 1e-6) -> LinearBlock:
    """A SampledBlock law linearized by its own sample function (inputs y; output u)."""
    ports = {"y": np.zeros(4)}
    fixed = []
    for name, value in (("command", np.zeros(4)), ("enable", np.ones(1))):
        if law_system.HasInputPort(name):
            ports[name] = value
            fixed.append(name)
    return linear_block(law_system, ports, {"wheel_speed_ref": lambda s: s[0:1]},
                         fixed=tuple(fixed), eps=eps)


def law_as_lti(law_system, period: float):
    """A SampledBlock law linearized by its sample function, as a LinearController."""
    block = sampled_law_block(law_system)
    S = block.S["wheel_speed_ref"]
    return LinearController(block.A, block.B["y"], S @ block.A, S @ block.B["y"], period)
