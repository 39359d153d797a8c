"""``pid``: PID on the tilt with a derivative filter, anti-windup and an optional position loop.

The law is :class:`edubal_drake.systems.controllers.PidController`::

    e = y_theta - theta_cmd,  theta_cmd = -kp_position r (y_phi + y_theta)
    u = kp e + ki integral(e) + kd de/dt + speed_gain y_phi_dot,  |u| <= u_limit

(y: measured state minus reference). With ``ki = kd = 0`` and
``derivative: rate`` it is the paper's SISO structure (3-state LQR inside the
P position loop): ``kp = -K3[1]``, ``kd = -K3[2]``, ``speed_gain = -K3[0]``
(:meth:`Pid.from_lqr3`). The linear model (no saturation) is written here
and tested against the linearized block.
"""

import dataclasses as dc
import math
import typing

import numpy as np

from ..params import Params, ParamsError
from .base import ControllerBase, DesignedController, LinearController, check_choice, register

__all__ = ["Pid"]


@register("pid")
@dc.dataclass
class Pid(ControllerBase):
    """PID controller (see the module docstring).

    Attributes
    ----------
    kp : float
        Proportional gain [rad/s per rad].
    ki : float
        Integral gain [rad/s per rad s].
    kd : float
        Derivative gain [rad/s per rad/s].
    speed_gain : float
        Gain on the wheel-speed error [-].
    kp_position : float
        P gain of the outer position loop [rad/m]; 0: no position loop.
    derivative : str
        ``rate`` (the measured tilt rate) or ``filtered`` (filtered difference of e).
    filter_hz : float
        Derivative filter cutoff [Hz] (``filtered``).
    u_limit : float or None
        Output limit [rad/s]; None: the no-load wheel speed at full voltage.
    """

    type: str = "pid"
    kp: float = 0.0
    ki: float = 0.0
    kd: float = 0.0
    speed_gain: float = 0.0
    kp_position: float = 0.0
    derivative: str = "rate"
    filter_hz: float = 20.0
    u_limit: typing.Optional[float] = None

    def _validate(self):
        for name in ("kp", "ki", "kd", "speed_gain"):
            if not -1e4 <= getattr(self, name) <= 1e4:
                raise ParamsError(f"controller.{name}: got {getattr(self, name)}, use -1e4 .. 1e4")
        if not -100.0 <= self.kp_position <= 100.0:
            raise ParamsError(f"controller.kp_position: got {self.kp_position}, use -100 .. 100 rad/m")
        check_choice(self, "derivative", ("rate", "filtered"))
        nyquist = 0.5 * self.rate_hz
        if not 0.01 <= self.filter_hz <= nyquist:
            raise ParamsError(f"controller.filter_hz: got {self.filter_hz}, use 0.01 .. {nyquist:g} Hz "
                              "(half the rate)")
        if self.u_limit is not None and not 0.1 <= self.u_limit <= 1e4:
            raise ParamsError(f"controller.u_limit: got {self.u_limit}, use 0.1 .. 1e4 rad/s")

    @staticmethod
    def from_lqr3(K3, kp_position: float, **common) -> "Pid":
        """The paper's SISO structure: u = -K3 (phi_dot, theta - theta_cmd, theta_dot)."""
        return Pid(kp=-K3[1], kd=-K3[2], speed_gain=-K3[0], kp_position=kp_position, **common)

    def linear_law(self, wheel_radius: float) -> LinearController:
        """The unsaturated law as an LTI system at rate_hz (states z, and e_d, e_prev if filtered).

        Without integral action (ki = 0) the integrator is left out.
        """
        law = self._linear_law(wheel_radius)
        if self.ki == 0.0:
            keep = np.arange(1, law.states)
            law = LinearController(law.A[np.ix_(keep, keep)], law.B[keep], law.C[:, keep], law.D,
                                   law.dt)
        return law

    def _linear_law(self, wheel_radius: float) -> LinearController:
        h = self.period
        c = self.kp_position * wheel_radius
        e_row = np.array([c, 0.0, 1.0 + c, 0.0])          # e = c y_phi + (1 + c) y_theta
        if self.derivative == "rate":
            # State z: z+ = z + h e; u = ki z + kp e + kd y_theta_dot + speed_gain y_phi_dot.
            A = np.array([[1.0]])
            B = h * e_row.reshape(1, 4)
            C = np.array([[self.ki]])
            D = self.kp * e_row + np.array([0.0, self.speed_gain, 0.0, self.kd])
            return LinearController(A, B, C, D, h)
        a = math.exp(-2 * math.pi * self.filter_hz * h)
        # States (z, e_d, e_prev): e_d_new = a e_d + (1 - a)(e - e_prev)/h.
        g = (1 - a) / h
        A = np.array([[1.0, 0.0, 0.0], [0.0, a, -g], [0.0, 0.0, 0.0]])
        B = np.vstack([h * e_row, g * e_row, e_row])
        C = np.array([[self.ki, self.kd * a, -self.kd * g]])
        D = (self.kp + self.kd * g) * e_row + np.array([0.0, self.speed_gain, 0.0, 0.0])
        return LinearController(A, B, C, D, h)

    def synthesize(self, params: Params) -> DesignedController:
        from ..systems.controllers import PidController

        limit = self.u_limit if self.u_limit is not None else params.motor.gain * params.motor.voltage_limit
        r = params.robot.r

        def make():
            return PidController(self.kp, self.ki, self.kd, self.speed_gain, self.kp_position, r,
                                 limit, self.derivative, self.filter_hz, self.period)

        return DesignedController(self.type, self.period, self.delay_samples, make,
                                  self.linear_law(r), None, self, {"u_limit": limit})
