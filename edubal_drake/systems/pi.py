"""The discrete PI wheel-speed loops (paper Sec. 2.2), one per wheel."""

from __future__ import annotations

import numpy as np
from numba import njit
from pydrake.systems.framework import BasicVector

from .sampled import SampledBlock

__all__ = ["WheelSpeedPi", "pi_step"]


@njit(cache=True)
def pi_step(x, ref, speed, enable, kp, ki, h, limit):
    """One PI sample of both wheels: state (integrators [2], voltages [2]) (see WheelSpeedPi)."""
    scale = min(max(enable, 0.0), 1.0)
    new = np.zeros(4)
    if scale <= 0.0:
        return new
    for j in range(2):
        e = ref[j] - speed[j]
        z = x[j]
        v_unsat = kp * e + z
        v = min(max(v_unsat, -limit), limit)
        winding_up = abs(v_unsat) > limit and np.sign(e) == np.sign(v_unsat)
        new[j] = z if winding_up else z + ki * h * e
        # Fail safe: a voltage that is not a number is no voltage.
        new[2 + j] = scale * v if np.isfinite(v) else 0.0
    return new


class WheelSpeedPi(SampledBlock):
    """PI speed control of both wheels at ``period`` with anti-windup and an enable scale.

    V = kp e + z, z+ = z + ki h e, e = speed_ref - speed; the integrator holds
    while the output saturates in the direction of e (conditional
    integration). The voltage is multiplied by the supervisor's enable scale
    (0 = motors off, ramping to 1 in the soft start); at 0 the integrators
    reset; a non-finite voltage (a NaN measurement) is 0. A zero-latency
    sampled block (:mod:`edubal_drake.systems.sampled`):
    the voltage computed from a sample's speeds is applied from that sample on
    and held for the period, as the interrupt writes the PWM duty cycle.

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
        # State: integrators [2], output voltages [2].
        super().__init__(period, np.zeros(4))
        self._kp, self._ki, self._h, self._limit = kp, ki, period, voltage_limit
        self._ref = self.DeclareVectorInputPort("wheel_speed_ref", 2)
        self._speed = self.DeclareVectorInputPort("wheel_speed", 2)
        self._enable = self.DeclareVectorInputPort("enable", 1)
        self.declare_sampled_output("motor_voltage", 2, lambda x: x[2:4])
        # (kp, ki) as a numeric parameter: retuned live by an on-board firmware.
        self._gains_index = self.DeclareNumericParameter(BasicVector(np.array([kp, ki])))

    def gains(self, context) -> tuple[float, float]:
        """(kp, ki) as set in ``context`` (this system's own)."""
        kp, ki = context.get_numeric_parameter(self._gains_index).get_value()
        return float(kp), float(ki)

    def set_gains(self, context, kp: float, ki: float) -> None:
        """Replace (kp, ki) in ``context`` (this system's own)."""
        context.get_mutable_numeric_parameter(self._gains_index).SetFromVector([kp, ki])

    def _step(self, context, x):
        kp, ki = context.get_numeric_parameter(self._gains_index).get_value()
        return pi_step(x, self._ref.Eval(context), self._speed.Eval(context),
                       self._enable.Eval(context)[0], kp, ki, self._h, self._limit)
