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
from pydrake.systems.framework import BasicVector, LeafSystem

from ..params import BatteryParams

__all__ = ["LIFEPO4_OCV", "BatteryPack"]

#: (state of charge, open-circuit cell voltage [V]) of a LiFePO4 cell.
LIFEPO4_OCV = np.array([
    [0.00, 2.50], [0.03, 2.85], [0.06, 3.05], [0.10, 3.20], [0.20, 3.25],
    [0.50, 3.29], [0.80, 3.32], [0.95, 3.40], [1.00, 3.60],
])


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
        self._period = period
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
        soc, current = context.get_discrete_state(self._state).get_value()
        U = np.clip(self._voltage.Eval(context), -self._limit, self._limit)
        i = self._current.Eval(context)
        power = float(np.sum(np.maximum(U * i, 0.0))) / self._b.converter_efficiency
        pack = self._b.cells * max(self.open_circuit_voltage(soc), 1e-3)
        current = power / pack + self._b.quiescent_current
        soc = max(soc - current * self._period / (3600.0 * self._b.capacity_ah), 0.0)
        state.get_mutable_vector(self._state).SetFromVector([soc, current])

    def _calc_cells(self, context, output):
        soc, current = context.get_discrete_state(self._state).get_value()
        v = self.open_circuit_voltage(soc) - self._b.internal_resistance * current
        output.SetFromVector(np.full(self._b.cells, v))

    def _calc_soc(self, context, output):
        output.SetAtIndex(0, context.get_discrete_state(self._state).get_value()[0])
