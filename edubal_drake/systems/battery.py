"""The 3-cell LiFePO4 battery, discharged by the motor current (paper Sec. 4.1, 4.4).

Each cell: open-circuit voltage from a piecewise-linear LiFePO4 curve of the
state of charge (assumption: the typical flat 3.2-3.35 V plateau and the knee
below 10 %), minus an internal-resistance drop. The pack current is the
electrical power the motors draw through the 12 V converter and H-bridges
(efficiency ``converter_efficiency``; braking energy is not recovered) divided
by the pack voltage, plus the electronics' quiescent current.
"""

from __future__ import annotations

import numpy as np
from numba import njit
from pydrake.systems.framework import BasicVector, LeafSystem

from ..params import BatteryParams

__all__ = ["LIFEPO4_OCV", "BatteryPack", "battery_constants", "battery_step", "cell_voltage"]

#: (state of charge, open-circuit cell voltage [V]) of a LiFePO4 cell.
LIFEPO4_OCV = np.array([
    [0.00, 2.50], [0.03, 2.85], [0.06, 3.05], [0.10, 3.20], [0.20, 3.25],
    [0.50, 3.29], [0.80, 3.32], [0.95, 3.40], [1.00, 3.60],
])


def battery_constants(battery: BatteryParams, period: float) -> np.ndarray:
    """Constants of the battery kernels: cells, efficiency, quiescent current, capacity [A h],
    internal resistance, period."""
    return np.array([battery.cells, battery.converter_efficiency, battery.quiescent_current,
                     battery.capacity_ah, battery.internal_resistance, period])


@njit(cache=True)
def battery_step(x, U, i, c):
    """State (soc, pack current) after one period with voltages ``U`` (saturated) and armature
    currents ``i``."""
    power = (max(U[0] * i[0], 0.0) + max(U[1] * i[1], 0.0)) / c[1]
    pack = c[0] * max(np.interp(x[0], LIFEPO4_OCV[:, 0], LIFEPO4_OCV[:, 1]), 1e-3)
    current = power / pack + c[2]
    return np.array([max(x[0] - current * c[5] / (3600.0 * c[3]), 0.0), current])


@njit(cache=True)
def cell_voltage(x, c):
    """Terminal voltage of each cell [V] of state ``x``."""
    return np.interp(x[0], LIFEPO4_OCV[:, 0], LIFEPO4_OCV[:, 1]) - c[4] * x[1]


class BatteryPack(LeafSystem):
    """Battery state of charge and cell voltages, discrete at ``period``.

    Input ports
    -----------
    motor_voltage : 2
        Armature voltages actually applied [V].
    motor_current : 2
        Armature currents [A].

    Output ports
    ------------
    battery_cell_voltage : 3 (``cells``)
        Terminal voltage of each cell [V].
    state_of_charge : 1
        [0..1].
    """

    def __init__(self, battery: BatteryParams, period: float, voltage_limit: float):
        super().__init__()
        self._b = battery
        self._limit = voltage_limit
        self._c = battery_constants(battery, period)
        self._voltage = self.DeclareVectorInputPort("motor_voltage", 2)
        self._current = self.DeclareVectorInputPort("motor_current", 2)
        # State: [soc, pack current of the last step].
        self._state = self.DeclareDiscreteState(BasicVector([battery.initial_soc, 0.0]))
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)
        self.DeclareVectorOutputPort("battery_cell_voltage", battery.cells, self._calc_cells,
                                     prerequisites_of_calc={self.xd_ticket()})
        self.DeclareVectorOutputPort("state_of_charge", 1, self._calc_soc,
                                     prerequisites_of_calc={self.xd_ticket()})

    def open_circuit_voltage(self, soc: float) -> float:
        """Open-circuit cell voltage at state of charge ``soc`` [V]."""
        return float(np.interp(soc, LIFEPO4_OCV[:, 0], LIFEPO4_OCV[:, 1]))

    def _update(self, context, state):
        x = context.get_discrete_state(self._state).get_value()
        U = np.clip(self._voltage.Eval(context), -self._limit, self._limit)
        state.get_mutable_vector(self._state).SetFromVector(
            battery_step(x, U, self._current.Eval(context), self._c))

    def _calc_cells(self, context, output):
        x = context.get_discrete_state(self._state).get_value()
        output.SetFromVector(np.full(self._b.cells, cell_voltage(x, self._c)))

    def _calc_soc(self, context, output):
        output.SetAtIndex(0, context.get_discrete_state(self._state).get_value()[0])
