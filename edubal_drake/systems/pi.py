"""The discrete PI wheel-speed loops (paper Sec. 2.2), one per wheel."""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

__all__ = ["WheelSpeedPi"]


class WheelSpeedPi(LeafSystem):
    """PI speed control of both wheels at ``period`` with anti-windup and an enable scale.

    V = kp e + z, z+ = z + ki h e, e = speed_ref - speed; the integrator holds
    while the output saturates in the direction of e (conditional
    integration). The voltage is multiplied by the supervisor's enable scale
    (0 = motors off, ramping to 1 in the soft start); at 0 the integrators
    reset.

    Input ports
    -----------
    wheel_speed_ref : 2
        Commanded wheel speeds relative to the body (left, right) [rad/s].
    wheel_speed : 2
        Measured wheel speeds [rad/s].
    enable : 1
        Enable scale in [0, 1].

    Output ports
    ------------
    motor_voltage : 2
        Armature voltage command [V] (held over the period).
    """

    def __init__(self, kp: float, ki: float, period: float, voltage_limit: float):
        super().__init__()
        self._kp, self._ki, self._h, self._limit = kp, ki, period, voltage_limit
        self._ref = self.DeclareVectorInputPort("wheel_speed_ref", 2)
        self._speed = self.DeclareVectorInputPort("wheel_speed", 2)
        self._enable = self.DeclareVectorInputPort("enable", 1)
        # State: integrators [2], output voltages [2].
        self._state = self.DeclareDiscreteState(BasicVector(np.zeros(4)))
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)
        self.DeclareVectorOutputPort("motor_voltage", 2, self._calc,
                                     prerequisites_of_calc={self.xd_ticket()})

    def _update(self, context, state):
        x = context.get_discrete_state(self._state).get_value()
        scale = float(np.clip(self._enable.Eval(context)[0], 0.0, 1.0))
        if scale <= 0.0:
            state.get_mutable_vector(self._state).SetFromVector(np.zeros(4))
            return
        e = self._ref.Eval(context) - self._speed.Eval(context)
        z = x[0:2]
        v_unsat = self._kp * e + z
        v = np.clip(v_unsat, -self._limit, self._limit)
        winding_up = (np.abs(v_unsat) > self._limit) & (np.sign(e) == np.sign(v_unsat))
        z_new = np.where(winding_up, z, z + self._ki * self._h * e)
        state.get_mutable_vector(self._state).SetFromVector(np.concatenate([z_new, scale * v]))

    def _calc(self, context, output):
        output.SetFromVector(context.get_discrete_state(self._state).get_value()[2:4])
