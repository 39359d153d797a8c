"""The firmware's balancing controller: measured error, control law, compute delay (paper Sec. 3).

Every controller the firmware runs is the same chain of three sampled blocks
at the controller period (zero-latency, :mod:`edubal_drake.systems.sampled`):

1. :class:`ControllerInputs` forms the controller's input
   ``y = x_hat - x_ref`` [4] from the odometry and the tilt estimate, with
   ``x_hat = (phi - phi_0, phi_dot, theta - theta_eq, theta_dot)`` (``phi_0`` the
   wheel angle when the supervisor enabled the controller) and the reference
   state ``x_ref = (s / r, v_ref / r, theta_ref, 0)`` of the command, where
   ``s = position_ref + integral of velocity_ref``.
2. A **law** from ``y`` (and the ``command`` [4]) to the wheel-speed
   reference ``u`` [rad/s]: :class:`LtiController` (``xc+ = A xc + B y``,
   ``u = C xc + D y``; state feedback is ``D = -K``), :class:`PidController`,
   or a user's Drake system with the same ports.
3. :class:`ControlDelay` applies ``u`` ``delay_samples`` controller samples
   later (the compute delay) and holds zero while the supervisor has the
   controller disabled.

While disabled every block resets (the law's state to zero, the position
origin to the current wheel angle), so arming never jumps.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from pydrake.systems.framework import BasicVector

from ..ports import COMMAND_NAMES, Y_NAMES
from .sampled import SampledBlock

__all__ = ["COMMAND_NAMES", "Y_NAMES", "ControllerInputs", "LtiController", "PidController",
           "ControlDelay", "inputs_step", "lti_step", "pid_step", "delay_step"]


@njit(cache=True)
def inputs_step(s, wheel, tilt, command, enable, period, theta_eq, r):
    """ControllerInputs sample: state (y [4], x_hat [4], phi origin, integrated velocity ref)."""
    s = s.copy()
    theta, theta_dot = tilt[0], tilt[1]
    theta_ref, p_ref, v_ref = command[0], command[1], command[2]
    phi, phi_dot = wheel[0], wheel[1]
    if enable <= 0.0:
        s[:] = 0.0
        s[8] = phi
        s[4], s[5], s[6], s[7] = 0.0, phi_dot, theta - theta_eq, theta_dot
        return s
    s[9] += v_ref * period
    target = p_ref + s[9]
    s[4], s[5], s[6], s[7] = phi - s[8], phi_dot, theta - theta_eq, theta_dot
    s[0] = s[4] - target / r
    s[1] = s[5] - v_ref / r
    s[2] = s[6] - theta_ref
    s[3] = s[7]
    return s


@njit(cache=True)
def lti_step(s, y, A, B, C, D, enable):
    """LtiController sample: state (u, xc [n]); ``y`` the 4 (or 8, with the command) inputs."""
    new = np.zeros_like(s)
    if enable <= 0.0:
        return new
    n = A.shape[0]
    u = 0.0
    for j in range(y.shape[0]):
        u += D[j] * y[j]
    for i in range(n):
        u += C[i] * s[1 + i]
    new[0] = u
    for i in range(n):
        acc = 0.0
        for j in range(n):
            acc += A[i, j] * s[1 + j]
        for j in range(y.shape[0]):
            acc += B[i, j] * y[j]
        new[1 + i] = acc
    return new


# Layout of the PID constants vector (PidController.constants).
_KP, _KI, _KD, _SPEED, _KPOS, _RADIUS, _ULIM, _RATE, _ALPHA, _PERIOD = range(10)


@njit(cache=True)
def pid_step(s, y, enable, c):
    """PidController sample: state (u, z, e_d, e_prev)."""
    if enable <= 0.0:
        return np.zeros(4)
    h = c[_PERIOD]
    theta_cmd = -c[_KPOS] * c[_RADIUS] * (y[0] + y[2])
    e = y[2] - theta_cmd
    if c[_RATE] != 0.0:
        e_d = y[3]
    else:
        e_d = c[_ALPHA] * s[2] + (1 - c[_ALPHA]) * (e - s[3]) / h
    u_unsat = c[_KP] * e + c[_KI] * s[1] + c[_KD] * e_d + c[_SPEED] * y[1]
    limit = c[_ULIM]
    u = min(max(u_unsat, -limit), limit)
    winding_up = abs(u_unsat) > limit and np.sign(e) == np.sign(u_unsat)
    # No integral action: the integrator stays at zero (no hidden marginal mode).
    hold = winding_up or c[_KI] == 0.0
    return np.array([u, s[1] if hold else s[1] + h * e, e_d, e])


@njit(cache=True)
def delay_step(s, u, enable):
    """ControlDelay sample: state (applied value, pending values oldest first)."""
    new = np.zeros_like(s)
    if enable <= 0.0:
        return new
    d = s.shape[0] - 1
    if d == 0:
        new[0] = u
        return new
    new[0] = s[1]
    for i in range(1, d):
        new[i] = s[i + 1]
    new[d] = u
    return new



class ControllerInputs(SampledBlock):
    """The controller's input y = x_hat - x_ref at the controller period (see the module docstring).

    Input ports
    -----------
    wheel : 6
        Odometry (phi, phi_dot, phi_ddot, ...) [rad, rad/s, rad/s^2].
    tilt : 2
        Estimated body-axis pitch and rate (theta, theta_dot) [rad, rad/s].
    command : 4
        (theta_ref [rad], position_ref [m], velocity_ref [m/s], yaw_rate [rad/s]).
    enable : 1
        Enable scale from the supervisor; while 0, y = 0 and the position origin follows phi.

    Output ports
    ------------
    y : 4
        x_hat - x_ref [rad, rad/s, rad, rad/s].
    estimated_state : 4
        x_hat = (phi - phi_0, phi_dot, theta - theta_eq, theta_dot).
    """

    def __init__(self, period: float, theta_eq: float, wheel_radius: float):
        # State: y[4], x_hat[4], phi origin, integrated velocity reference.
        super().__init__(period, np.zeros(10))
        self._theta_eq = theta_eq
        self._r = wheel_radius
        self._wheel = self.DeclareVectorInputPort("wheel", 6)
        self._tilt = self.DeclareVectorInputPort("tilt", 2)
        self._command = self.DeclareVectorInputPort("command", 4)
        self._enable = self.DeclareVectorInputPort("enable", 1)
        self.declare_sampled_output("y", 4, lambda s: s[0:4])
        self.declare_sampled_output("estimated_state", 4, lambda s: s[4:8])

    def _step(self, context, s):
        return inputs_step(s, self._wheel.Eval(context), self._tilt.Eval(context),
                           self._command.Eval(context), self._enable.Eval(context)[0],
                           self.period, self._theta_eq, self._r)


class LtiController(SampledBlock):
    """A discrete LTI law: xc[k+1] = A xc[k] + B y[k], u[k] = C xc[k] + D y[k].

    ``y`` is the 4-vector of :class:`ControllerInputs`, extended by the 4
    command values when ``B`` and ``D`` have 8 columns. ``D`` is a numeric
    parameter of the context, so the gains can be tuned live
    (:meth:`set_gains`; for state feedback ``D = -K``). While ``enable`` is 0
    the state is reset and u = 0.

    Input ports: ``y`` [4], ``command`` [4], ``enable`` [1].
    Output port: ``wheel_speed_ref`` [1] (u [rad/s]).
    """

    def __init__(self, A, B, C, D, period: float):
        A, B, C, D = (np.atleast_2d(np.asarray(M, dtype=float)) for M in (A, B, C, D))
        n = A.shape[0] if A.size else 0
        self._A = A.reshape(n, n)
        self._B = B.reshape(n, -1) if n else np.zeros((0, D.shape[1]))
        self._C = C.reshape(1, n)
        self._D = D.reshape(1, -1)
        if self._D.shape[1] not in (4, 8) or self._B.shape[1] != self._D.shape[1]:
            raise ValueError("controller: B and D need 4 columns (y) or 8 (y and the command)")
        self._n = n
        # State: u, xc[n].
        super().__init__(period, np.zeros(1 + n))
        self._y = self.DeclareVectorInputPort("y", 4)
        self._command = self.DeclareVectorInputPort("command", 4)
        self._enable = self.DeclareVectorInputPort("enable", 1)
        self._gains_index = self.DeclareNumericParameter(BasicVector(self._D.ravel()))
        self.declare_sampled_output("wheel_speed_ref", 1, lambda s: s[0:1])

    def _step(self, context, s):
        y = self._y.Eval(context)
        if self._D.shape[1] == 8:
            y = np.concatenate([y, self._command.Eval(context)])
        D = context.get_numeric_parameter(self._gains_index).get_value()
        return lti_step(s, y, self._A, self._B, self._C[0], D, self._enable.Eval(context)[0])

    @property
    def matrices(self) -> tuple:
        """(A, B, C, D) the law was built with."""
        return self._A.copy(), self._B.copy(), self._C.copy(), self._D.copy()

    @property
    def tunable(self) -> bool:
        """True for a static row on y (no state): only then is D alone the whole law."""
        return self._n == 0 and self._D.shape[1] == 4

    @property
    def nominal_gains(self) -> np.ndarray:
        """K = -D of the law as built (u = -K y for state feedback)."""
        return -self._D.ravel().copy()

    def gains(self, context) -> np.ndarray:
        """K = -D as set in ``context`` (this system's context)."""
        return -context.get_numeric_parameter(self._gains_index).get_value().copy()

    def set_gains(self, context, K) -> None:
        """Replace K = -D in ``context`` (this system's context) for live tuning."""
        K = np.asarray(K, dtype=float).ravel()
        if K.shape != (self._D.size,) or not np.all(np.isfinite(K)):
            raise ValueError(f"controller gains: expected {self._D.size} finite values")
        context.get_mutable_numeric_parameter(self._gains_index).SetFromVector(-K)


class PidController(SampledBlock):
    """PID on the tilt with a derivative filter, anti-windup and an optional P position loop.

    With the error e = y_theta - theta_cmd and theta_cmd = -kp_position r (y_phi + y_theta)
    (the position loop: r (phi + theta) is the axle position, paper Fig. 3)::

        u = kp e + ki z + kd e_d + speed_gain y_phi_dot,   |u| <= u_limit

    ``z`` is the integral of e (forward Euler, held while u saturates in the
    direction of e: conditional integration), ``e_d`` the derivative: the
    measured rate y_theta_dot (``derivative: rate``; exact for a constant
    theta_cmd without the position loop) or the backward difference of e through
    a first-order low-pass at ``filter_hz`` (``derivative: filtered``). u > 0
    drives the wheels forward, so a forward lean needs kp > 0.

    Ports as :class:`LtiController`.
    """

    def __init__(self, kp: float, ki: float, kd: float, speed_gain: float, kp_position: float,
                 wheel_radius: float, u_limit: float, derivative: str, filter_hz: float,
                 period: float):
        # State: u, z, e_d (filtered derivative), e_prev.
        super().__init__(period, np.zeros(4))
        self.gains = dict(kp=kp, ki=ki, kd=kd, speed_gain=speed_gain, kp_position=kp_position)
        self._r = wheel_radius
        self._limit = u_limit
        self._rate = derivative == "rate"
        self._alpha = math.exp(-2 * math.pi * filter_hz * period) if not self._rate else 0.0
        self._y = self.DeclareVectorInputPort("y", 4)
        self._command = self.DeclareVectorInputPort("command", 4)
        self._enable = self.DeclareVectorInputPort("enable", 1)
        self.declare_sampled_output("wheel_speed_ref", 1, lambda s: s[0:1])

    def constants(self) -> np.ndarray:
        """The constants vector of :func:`pid_step`."""
        g = self.gains
        return np.array([g["kp"], g["ki"], g["kd"], g["speed_gain"], g["kp_position"], self._r,
                         self._limit, 1.0 if self._rate else 0.0, self._alpha, self.period])

    def _step(self, context, s):
        return pid_step(s, self._y.Eval(context), self._enable.Eval(context)[0], self.constants())


class ControlDelay(SampledBlock):
    """u applied ``delay`` controller samples after it was computed; 0 while disabled.

    Input ports: ``u`` [1], ``enable`` [1]. Output port: ``wheel_speed_ref`` [1].
    """

    def __init__(self, delay: int, period: float):
        if not (isinstance(delay, (int, np.integer)) and 0 <= delay):
            raise ValueError(f"controller.delay_samples: got {delay!r}, use a whole number >= 0")
        # State: the applied value, then the pending values oldest first.
        super().__init__(period, np.zeros(1 + int(delay)))
        self._d = int(delay)
        self._u = self.DeclareVectorInputPort("u", 1)
        self._enable = self.DeclareVectorInputPort("enable", 1)
        self.declare_sampled_output("wheel_speed_ref", 1, lambda s: s[0:1])

    def _step(self, context, s):
        return delay_step(s, self._u.Eval(context)[0], self._enable.Eval(context)[0])
