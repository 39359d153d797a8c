"""Sampled firmware blocks that act within their own sample, as the robot's interrupt does.

On the robot one timer interrupt per sample reads the sensors, updates every
filter and controller in data-flow order and writes the PWM duty cycle, all
within microseconds. In a Drake diagram every discrete update at a time t
reads the values *before* the updates at t, so a chain of blocks whose
outputs are their states (encoder -> odometry -> PI -> motor) adds one whole
sample per block, and the voltage reaches the plant one plant step after it
was computed: the loop's delay, and with it its stability, then depends on
the plant's time step.

A :class:`SampledBlock` avoids both. Its state holds the last sample's result
and the index of that sample. At a sample instant that has not been taken
yet, its outputs are computed afresh from the current inputs (``_step``), so a
downstream block evaluated at the same instant sees the new value, exactly
like the next line of code in the interrupt. Between samples, and after the
update at the instant, the outputs are the stored result (a zero-order hold).
The periodic update stores what ``_step`` computed.

Drake's discrete ``MultibodyPlant`` advances its state in an *unrestricted*
update, which the simulator processes before the discrete updates of the same
instant; a block whose update were discrete would therefore sample the plant
state after that instant's step. A :class:`SampledBlock` updates in an
unrestricted event too, so it samples the same state as the plant's step
(``x(t_k)``), and the voltage computed from it drives that step.

Subclasses implement ``_step(context, x) -> x_next`` (pure: reads inputs
through ``Eval``, returns the new block state) and declare outputs with
:meth:`SampledBlock.declare_sampled_output`, each a function of the state.
``_step`` must not depend on the sample's own outputs.
"""

from __future__ import annotations

from typing import Callable

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, LeafSystem, ValueProducer

__all__ = ["SampledBlock", "whole_multiple"]


def whole_multiple(period: float, step: float) -> bool:
    """Whether ``period`` is a whole number (>= 1) of ``step`` (to 1e-9 relative)."""
    ratio = period / step
    return ratio >= 1 - 1e-9 and abs(ratio - round(ratio)) <= 1e-9


class SampledBlock(LeafSystem):
    """Base class of the firmware's zero-latency sampled blocks (see the module docstring).

    Parameters
    ----------
    period : float
        Sample time [s].
    x0 : array
        Initial block state (the tick index is added behind it).
    offset : float
        Time of the first sample [s].
    """

    def __init__(self, period: float, x0, offset: float = 0.0):
        super().__init__()
        self._period = float(period)
        self._offset = float(offset)
        x0 = np.asarray(x0, dtype=float)
        self._nx = len(x0)
        # The last entry is the index of the sample the stored state belongs to (-1: none yet).
        self._block_state = self.DeclareDiscreteState(BasicVector(np.append(x0, -1.0)))
        # An unrestricted update, like the discrete MultibodyPlant's step: the simulator
        # processes all unrestricted updates of an instant together, from the state before
        # them (discrete updates come after them), so the block samples the plant state the
        # plant's step at the same instant starts from.
        self.DeclarePeriodicUnrestrictedUpdateEvent(self._period, self._offset, self._on_sample)
        # The sample at an untaken instant, computed once for every output port and the update
        # that read it (``_step`` is pure): a cache entry on all of the context's sources.
        self._fresh = self.DeclareCacheEntry(
            description="the block state after the sample at the context's time",
            value_producer=ValueProducer(
                allocate=lambda: AbstractValue.Make(BasicVector(self._nx)),
                calc=self._calc_fresh),
            prerequisites_of_calc={self.all_sources_ticket()})

    @property
    def period(self) -> float:
        """Sample time [s]."""
        return self._period

    @property
    def block_state_size(self) -> int:
        """Size of the block state (without the sample index)."""
        return self._nx

    def _step(self, context, x: np.ndarray) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def sample(self, context, x: np.ndarray) -> np.ndarray:
        """The sample function: the block state after a sample from state ``x`` with the
        context's inputs (``x`` is not modified). The linear analyses differentiate it."""
        return np.array(self._step(context, np.array(x, dtype=float)), dtype=float)

    def stored_state(self, context) -> np.ndarray:
        """The block state of the last sample taken (a copy)."""
        return context.get_discrete_state(self._block_state).get_value()[:-1].copy()

    def _sample_index(self, t: float) -> int | None:
        """The index of the sample at time ``t``, or None between samples."""
        k = round((t - self._offset) / self._period)
        if k < 0 or abs(t - self._offset - k * self._period) > 1e-9 * max(1.0, abs(t)):
            return None
        return int(k)

    def _calc_fresh(self, context, value) -> None:
        stored = context.get_discrete_state(self._block_state).get_value()
        value.get_mutable_value().SetFromVector(self.sample(context, stored[:-1]))

    def current_state(self, context) -> np.ndarray:
        """The block state as seen at the context's time: fresh at an untaken sample, else stored."""
        stored = context.get_discrete_state(self._block_state).get_value()
        k = self._sample_index(context.get_time())
        if k is not None and k != int(stored[-1]):
            return self._fresh.Eval(context).get_value().copy()
        return stored[:-1].copy()

    def _sampled(self, context) -> np.ndarray:
        """The stored vector after a sample at the context's time (state and sample index)."""
        stored = context.get_discrete_state(self._block_state).get_value()
        k = self._sample_index(context.get_time())
        if k is None:
            return np.append(self.sample(context, stored[:-1]), stored[-1] + 1)
        return np.append(self._fresh.Eval(context).get_value(), k)

    def _on_sample(self, context, state):
        state.get_mutable_discrete_state().get_mutable_vector(self._block_state).SetFromVector(
            self._sampled(context))

    def take_sample(self, context) -> None:
        """Take one sample in ``context`` (this system's own), as the periodic update does."""
        context.SetDiscreteState(self._sampled(context))

    def declare_sampled_output(self, name: str, size: int,
                               select: Callable[[np.ndarray], np.ndarray]):
        """Declare an output port ``name`` of ``size`` whose value is ``select(current_state)``."""

        def calc(context, output):
            output.SetFromVector(select(self.current_state(context)))

        return self.DeclareVectorOutputPort(name, size, calc)
