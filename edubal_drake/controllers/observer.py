"""``observer``: output feedback from what a robot measures (LQG).

Only the wheel angle phi and the tilt filter's theta enter (z = (y_phi, y_theta));
the rates are estimated by a current-estimator Kalman filter on the paper's
linear model sampled at rate_hz (ZOH, the compute delay known exactly)::

    x_hat(k|k)   = x_hat(k|k-1) + L (z - Cm x_hat(k|k-1))
    u            = -Kx x_hat(k|k) - Kmu mu              (mu: own last outputs, oldest first)
    x_hat(k+1|k) = Ad x_hat(k|k) + Bd v,  v = mu_1 (or u without delay)

x_hat estimates the error state y = x - x_ref; the law also reads the command, and when
the reference of the command jumps (a position step) the prior estimate moves with it.

``K``: the discrete LQR of the delay-augmented model (weights ``Q``, ``R``; by
default the paper's) or given. ``L``: the Kalman gain of the process noise
covariance ``process_noise`` (per sample, on the 4 states) and the
measurement noise ``measurement_noise`` (on phi [rad^2] and theta [rad^2]),
from the discrete Riccati equation (scipy), or given (4 x 2).
"""

import dataclasses as dc
import typing

import numpy as np

from ..params import Params, ParamsError
from .base import (
    ControllerBase,
    DesignedController,
    LinearController,
    Matrix,
    as_matrix,
    check_gains,
    register,
)
from .state_space import lti_design

__all__ = ["Observer", "kalman_current_gain", "observer_law"]

_MEASURED = (0, 2)


def kalman_current_gain(Ad, Cm, Qn, Rn) -> np.ndarray:
    """Current-estimator Kalman gain L = P Cm' (Cm P Cm' + Rn)^-1, P the prior covariance (DARE)."""
    from scipy.linalg import solve_discrete_are

    P = solve_discrete_are(Ad.T, Cm.T, Qn, Rn)
    return P @ Cm.T @ np.linalg.inv(Cm @ P @ Cm.T + Rn)


def observer_law(Ad, Bd, K, L, delay: int, period: float, wheel_radius: float,
                 integral_gain: float = 0.0) -> LinearController:
    """The LQG law of the module docstring as an LTI system on (y, command), state (x_hat, mu, r).

    The estimate is of the error state y = x - x_ref; when the reference x_ref of the
    command jumps (a position step), the prior estimate is shifted by the jump
    (r holds the last sample's x_ref), so the observer does not mistake it for motion.
    With ``integral_gain`` Kq the law also integrates the measured wheel angle error,
    q+ = q + h y_phi, and adds -Kq q to u (integral action against offsets).
    """
    n = 4
    K = np.asarray(K, dtype=float).ravel()
    Kx, Kmu = K[:n].reshape(1, n), K[n:].reshape(1, -1)
    d = delay
    E = np.zeros((2, 4))
    E[0, 0] = E[1, 2] = 1.0
    # x_ref = Rc command, command = (theta_ref, position_ref, velocity_ref, yaw_rate).
    Rc = np.zeros((4, 4))
    Rc[0, 1] = Rc[1, 2] = 1.0 / wheel_radius
    Rc[2, 0] = 1.0
    M = np.eye(n) - L @ E
    N = n + d + n
    r0 = n + d                                  # first index of r
    # x_hat(k|k) = M (x_hat + r - Rc cmd) + L E y  =  Sx X + Sy y + Sc cmd
    Sx = np.zeros((n, N))
    Sx[:, :n] = M
    Sx[:, r0:] = M
    Sy, Sc = L @ E, -M @ Rc
    # u = -Kx x_hat(k|k) - Kmu mu
    Cu = -Kx @ Sx
    if d:
        Cu[:, n:n + d] -= Kmu
    Dy, Dc = -Kx @ Sy, -Kx @ Sc
    A = np.zeros((N, N))
    B = np.zeros((N, 8))
    if d == 0:  # the plant receives u now
        A[:n] = Ad @ Sx + Bd @ Cu
        B[:n, :4], B[:n, 4:] = Ad @ Sy + Bd @ Dy, Ad @ Sc + Bd @ Dc
    else:       # the plant receives mu_1; u enters the end of mu
        A[:n] = Ad @ Sx
        A[:n, n:n + 1] += Bd
        B[:n, :4], B[:n, 4:] = Ad @ Sy, Ad @ Sc
        for j in range(d - 1):
            A[n + j, n + j + 1] = 1.0
        A[n + d - 1] = Cu[0]
        B[n + d - 1, :4], B[n + d - 1, 4:] = Dy[0], Dc[0]
    B[r0:, 4:] = Rc
    D = np.hstack([Dy, Dc])
    if integral_gain:
        # q (last state): q+ = q + h y_phi; u gets -Kq q, which reaches x_hat+ (no delay) or mu_d.
        A = np.pad(A, ((0, 1), (0, 1)))
        B = np.vstack([B, np.zeros((1, 8))])
        Cu = np.hstack([Cu, [[-integral_gain]]])
        A[N, N] = 1.0
        B[N, 0] = period
        if d == 0:
            A[:n, N] = (Bd * -integral_gain)[:, 0]
        else:
            A[n + d - 1, N] = -integral_gain
    return LinearController(A, B, Cu, D, period)


@register("observer")
@dc.dataclass
class Observer(ControllerBase):
    """LQG output feedback on phi and theta (see the module docstring).

    Attributes
    ----------
    Q, R : matrix
        LQR weights (empty: the paper's 4-state weights).
    K : list of float
        Given feedback gains (4, or 4 + delay_samples); empty: designed.
    process_noise : matrix
        4 x 4 process noise covariance per sample (or its diagonal).
    measurement_noise : matrix
        2 x 2 covariance of (phi, theta) [rad^2] (or its diagonal).
    L : matrix
        Given 4 x 2 observer gain; empty: the Kalman gain.
    integral_weight : float
        Weight on the integral of the wheel angle in the LQR (0: no integral action); the
        LQR is then designed on the model augmented with q+ = q + h phi.
    """

    type: str = "observer"
    Q: Matrix = dc.field(default_factory=list)
    R: Matrix = dc.field(default_factory=list)
    K: typing.List[float] = dc.field(default_factory=list)
    process_noise: Matrix = dc.field(default_factory=lambda: [1e-6, 1.0, 1e-6, 10.0])
    measurement_noise: Matrix = dc.field(default_factory=lambda: [1e-6, 1e-5])
    L: Matrix = dc.field(default_factory=list)
    integral_weight: float = 0.0

    def _validate(self):
        if not 0.0 <= self.integral_weight <= 1e6:
            raise ParamsError(f"controller.integral_weight: got {self.integral_weight}, use 0 .. 1e6")
        if self.integral_weight and self.K:
            raise ParamsError("controller.integral_weight: designs the gains; leave K empty")
        check_gains(self.K, "controller.K")
        if self.K and (len(self.K) not in (4, 4 + self.delay_samples) or
                       (len(self.K) != 4 and not self.delay_samples)):
            raise ParamsError(f"controller.K: give 4 gains (or {4 + self.delay_samples} with the "
                              f"delayed inputs), got {len(self.K)}")
        if self.Q != []:
            Q = as_matrix(self.Q, 4, 4, "controller.Q")
            if np.any(np.linalg.eigvalsh(0.5 * (Q + Q.T)) < -1e-12):
                raise ParamsError("controller.Q: must be symmetric positive semidefinite")
        if self.R != [] and np.any(np.linalg.eigvalsh(as_matrix(self.R, 1, 1, "controller.R")) <= 0):
            raise ParamsError("controller.R: must be positive definite")
        if self.L != []:
            as_matrix(self.L, 4, 2, "controller.L")
            return
        Qn = as_matrix(self.process_noise, 4, 4, "controller.process_noise")
        Rn = as_matrix(self.measurement_noise, 2, 2, "controller.measurement_noise")
        if np.any(np.linalg.eigvalsh(0.5 * (Qn + Qn.T)) < 0):
            raise ParamsError("controller.process_noise: must be positive semidefinite")
        if np.any(np.linalg.eigvalsh(0.5 * (Rn + Rn.T)) <= 0):
            raise ParamsError("controller.measurement_noise: must be positive definite")

    def synthesize(self, params: Params) -> DesignedController:
        from ..design import LQR4_WEIGHTS, zoh_discretize
        from ..linearize import linearize_servo_plant
        from .lqr import lqr_gain

        model = linearize_servo_plant(params)
        Ad, Bd = zoh_discretize(model.A, model.B, self.period)
        if self.K:
            K = np.asarray(self.K, dtype=float)
        else:
            Q = as_matrix(self.Q, 4, 4, "controller.Q") if self.Q != [] else LQR4_WEIGHTS[0]
            R = as_matrix(self.R, 1, 1, "controller.R") if self.R != [] else LQR4_WEIGHTS[1]
            K = lqr_gain(model.A, model.B, Q, R, None, self.period, self.delay_samples,
                         self.integral_weight)
        Kq = float(K[4 + self.delay_samples]) if self.integral_weight else 0.0
        K = K[:4 + self.delay_samples]
        Cm = np.zeros((2, 4))
        Cm[0, 0] = Cm[1, 2] = 1.0
        if self.L != []:
            L = as_matrix(self.L, 4, 2, "controller.L")
        else:
            L = kalman_current_gain(Ad, Cm, as_matrix(self.process_noise, 4, 4, "controller.process_noise"),
                                    as_matrix(self.measurement_noise, 2, 2, "controller.measurement_noise"))
        if len(K) == 4 and self.delay_samples:
            K = np.concatenate([K, np.zeros(self.delay_samples)])
        law = observer_law(Ad, Bd, K, L, self.delay_samples, self.period, params.robot.r, Kq)
        return lti_design(self, law, {"K": K.tolist(), "L": L.tolist(), "integral_gain": Kq})
