"""Sampled state-feedback controllers of the firmware (paper Sec. 3).

* ``lqr4`` — full-state feedback u = -K (x - x_ref), x = (phi, phi_d, theta, theta_d)
  with theta from the equilibrium tilt (Sec. 3.2).
* ``lqr3_siso`` — 3-state LQR on (phi_d, theta - theta_ref, theta_d) with the
  P position loop theta_ref = Kp (p_ref - p) around it (Sec. 3.1, Fig. 3).

Both run at their own rate as zero-latency sampled blocks
(:mod:`edubal_drake.systems.sampled`): with ``delay_samples = 0`` the value
computed at a sample is applied at once, with ``delay_samples = 1`` at the
next sample (the compute delay). A gain with
``len(K) == n + 1`` includes the delayed input as an extra state (a discrete
LQR designed on the delay-augmented model).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.systems.framework import BasicVector

from .sampled import SampledBlock

__all__ = ["COMMAND_NAMES", "FeedbackGains", "StateFeedbackController"]

#: Layout of the ``command`` port.
COMMAND_NAMES = ("theta_ref", "position_ref", "velocity_ref", "yaw_rate")


@dataclass
class FeedbackGains:
    """Gains of a state-feedback controller.

    Attributes
    ----------
    kind : str
        ``"lqr4"`` or ``"lqr3_siso"``.
    K : array
        Feedback row (4 or 3 entries, plus 1 for the delayed input).
    kp_position : float
        P gain of the position loop [rad/m] (``lqr3_siso`` only).
    period : float
        Sample time [s].
    delay_samples : int
        0 or 1.
    """

    kind: str
    K: np.ndarray
    kp_position: float
    period: float
    delay_samples: int


class StateFeedbackController(SampledBlock):
    """Discrete state feedback with references, at ``gains.period``.

    Input ports
    -----------
    wheel : 6
        Odometry (phi, phi_dot, phi_ddot, ...) [rad, rad/s, rad/s^2].
    tilt : 2
        Estimated body-axis pitch and rate (theta, theta_dot) [rad, rad/s].
    command : 4
        (theta_ref [rad], position_ref [m], velocity_ref [m/s], yaw_rate [rad/s]).
    enable : 1
        Enable scale from the supervisor; while 0 the controller holds u = 0
        and re-zeroes its position origin, so arming never jumps.

    Output ports
    ------------
    wheel_speed_ref : 1
        u = phi_dot_ref [rad/s].
    estimated_state : 4
        (phi, phi_dot, theta - theta_eq, theta_dot) as used by the feedback.
    """

    def __init__(self, gains: FeedbackGains, theta_eq: float, wheel_radius: float):
        # State: u_out, u_pending, phi origin, integrated velocity reference, x_hat[4].
        super().__init__(gains.period, np.zeros(8))
        if gains.kind not in ("lqr4", "lqr3_siso"):
            raise ValueError(f"controller.type: unknown {gains.kind!r}; use 'lqr4' or 'lqr3_siso'")
        n = 4 if gains.kind == "lqr4" else 3
        self._K = np.asarray(gains.K, dtype=float).ravel()
        if len(self._K) not in (n, n + 1):
            raise ValueError(f"controller.K: {gains.kind} needs {n} gains (or {n + 1} with the "
                             f"delayed input), got {len(self._K)}")
        if gains.delay_samples not in (0, 1):
            raise ValueError("controller.delay_samples: use 0 or 1")
        if len(self._K) == n + 1 and gains.delay_samples != 1:
            raise ValueError(f"controller.K: {n + 1} gains include the delayed input; "
                             "set delay_samples: 1")
        self._g = gains
        self._n = n
        self._theta_eq = theta_eq
        self._r = wheel_radius
        self._wheel = self.DeclareVectorInputPort("wheel", 6)
        self._tilt = self.DeclareVectorInputPort("tilt", 2)
        self._command = self.DeclareVectorInputPort("command", 4)
        self._enable = self.DeclareVectorInputPort("enable", 1)
        # The gains are a numeric parameter, so they can be tuned live (set_gains).
        self._gains_index = self.DeclareNumericParameter(BasicVector(self._K))
        self.declare_sampled_output("wheel_speed_ref", 1, lambda s: s[0:1])
        self.declare_sampled_output("estimated_state", 4, lambda s: s[4:8])

    def _step(self, context, s):
        wheel = self._wheel.Eval(context)
        theta, theta_dot = self._tilt.Eval(context)
        theta_ref, p_ref, v_ref, _yaw = self._command.Eval(context)
        enabled = self._enable.Eval(context)[0] > 0.0
        phi, phi_dot = wheel[0], wheel[1]
        if not enabled:
            s[:] = 0.0
            s[2] = phi
            s[4:8] = [0.0, phi_dot, theta - self._theta_eq, theta_dot]
            return s
        h = self._g.period
        s[3] += v_ref * h
        target = p_ref + s[3]
        x = np.array([phi - s[2], phi_dot, theta - self._theta_eq, theta_dot])
        if self._n == 4:
            error = x - np.array([target / self._r, v_ref / self._r, 0.0, 0.0])
        else:
            p = self._r * (x[0] + x[2])
            theta_cmd = theta_ref + self._g.kp_position * (target - p)
            error = np.array([x[1], x[2] - theta_cmd, x[3]])
        K = context.get_numeric_parameter(self._gains_index).get_value()
        if len(K) == self._n + 1:
            # The augmented state: the input computed last sample, applied during this one.
            error = np.append(error, s[1])
        u = -float(K @ error)
        if self._g.delay_samples:
            s[0], s[1] = s[1], u
        else:
            s[0] = u
        s[4:8] = x
        return s

    @property
    def nominal_gains(self) -> np.ndarray:
        """The gains the controller was built with."""
        return self._K.copy()

    def set_gains(self, context, K) -> None:
        """Replace the gains in ``context`` (this system's context) for live tuning."""
        K = np.asarray(K, dtype=float).ravel()
        if K.shape != self._K.shape or not np.all(np.isfinite(K)):
            raise ValueError(f"controller gains: expected {self._K.size} finite values")
        context.get_mutable_numeric_parameter(self._gains_index).SetFromVector(K)
