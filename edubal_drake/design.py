"""Controller design for EduBal (paper Sections 2.2 and 3).

* :func:`lqr` — continuous LQR with Drake's ``LinearQuadraticRegulator``;
  the paper's sign convention u = -K x.
* :func:`design_lqr4`, :func:`design_lqr3` — the paper's MIMO and SISO-stage
  regulators with its weights.
* :func:`siso_plant` — G(s) from theta_ref to p with the 3-state LQR closed.
* :func:`critical_gain` — the largest stabilizing P gain of the position loop.
* :func:`design_motor_pi` — pole placement of the motor speed PI loop and the
  first-order fit of the resulting closed loop.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .identify import identify_first_order
from .linearize import LinearModel
from .params import MotorParams, Params, PiDesignSpec

__all__ = [
    "LQR4_WEIGHTS",
    "LQR3_WEIGHTS",
    "lqr",
    "design_lqr4",
    "design_lqr3",
    "siso_plant",
    "siso_plant_ss",
    "tf_coefficients",
    "reduced_model",
    "motor_pi_for",
    "zoh_discretize",
    "delay_augment",
    "dlqr",
    "critical_gain",
    "MotorPiDesign",
    "design_motor_pi",
]

#: The paper's weights for the 4-state LQR (Section 3.2): Q, R.
LQR4_WEIGHTS = (np.diag([1.0, 1e-2, 1.0, 1e-2]), np.array([[1e2]]))
#: The paper's weights for the 3-state LQR on (phi_d, theta - theta_ref, theta_d) (Section 3.1).
LQR3_WEIGHTS = (np.diag([0.0, 1.0, 0.0]), np.array([[1e2]]))


def lqr(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray) -> np.ndarray:
    """Continuous-time LQR gain K (u = -K x) from Drake's ``LinearQuadraticRegulator``."""
    from pydrake.systems.controllers import LinearQuadraticRegulator

    K, _S = LinearQuadraticRegulator(np.asarray(A), np.asarray(B), np.asarray(Q), np.asarray(R))
    return np.asarray(K)


def design_lqr4(model: LinearModel) -> np.ndarray:
    """The paper's full-state LQR K_LQR,4x4 (1x4) for the state (phi, phi_d, theta, theta_d)."""
    return lqr(model.A, model.B, *LQR4_WEIGHTS)


def reduced_model(model: LinearModel) -> tuple[np.ndarray, np.ndarray]:
    """(A, B) of the 3-state model (phi_d, theta, theta_d): phi drops out, it drives nothing."""
    if np.any(model.A[:, 0] != 0):
        raise ValueError("model.A: phi feeds back into the dynamics; the 3-state reduction is invalid")
    return model.A[1:, 1:], model.B[1:]


def design_lqr3(model: LinearModel) -> np.ndarray:
    """The paper's 3-state LQR K_LQR,3x3 (1x3) for (phi_d, theta - theta_ref, theta_d)."""
    A3, B3 = reduced_model(model)
    return lqr(A3, B3, *LQR3_WEIGHTS)


def siso_plant(model: LinearModel, K3: np.ndarray):
    """Transfer function G(s) = P(s) / theta_ref(s) with the 3-state LQR closed (Fig. 3).

    u = -K3 (phi_d, theta - theta_ref, theta_d), so theta_ref enters through
    B K3[1]; the output is p = r (phi + theta). Returns a python-control
    ``TransferFunction`` with cancelled modes removed (``minreal``) and the
    round-off of structurally zero coefficients cleaned (:func:`tf_coefficients`).
    """
    import control

    G = control.minreal(control.ss2tf(siso_plant_ss(model, K3)), tol=1e-9, verbose=False)
    return control.tf(*tf_coefficients(G))


def siso_plant_ss(model: LinearModel, K3: np.ndarray):
    """G(s) of :func:`siso_plant` as a python-control ``StateSpace`` on the model's states
    (phi, phi_dot, theta, theta_dot): the inner LQR closed, input theta_ref, output p."""
    import control

    K3 = np.asarray(K3, dtype=float).reshape(1, 3)
    A_cl = model.A - model.B @ np.hstack([np.zeros((1, 1)), K3])
    return control.ss(A_cl, model.B * K3[0, 1], model.C[:1], np.zeros((1, 1)))


def tf_coefficients(G, rel_tol: float = 1e-9) -> tuple[np.ndarray, np.ndarray]:
    """(num, den) of a SISO transfer function: descending powers, den monic.

    Coefficients smaller than ``rel_tol`` times the largest one are round-off
    of structurally zero terms (``ss2tf`` leaves them): they are set to zero
    and leading zeros are dropped.
    """
    num = np.atleast_1d(np.squeeze(G.num[0][0])).astype(float)
    den = np.atleast_1d(np.squeeze(G.den[0][0])).astype(float)
    num, den = num / den[0], den / den[0]
    scale = max(np.max(np.abs(num)), np.max(np.abs(den)))
    num[np.abs(num) < rel_tol * scale] = 0.0
    den[np.abs(den) < rel_tol * scale] = 0.0
    return np.trim_zeros(num, "f"), np.trim_zeros(den, "f")


def critical_gain(G) -> float:
    """Largest P gain Kp for which the loop Kp * G(s) (negative feedback) is stable.

    From python-control's gain margin of G (``stability_margins``); the loop
    must be stable for small Kp > 0, which is checked.
    """
    import control

    gm, _pm, _sm, _wpc, _wgc, _wms = control.stability_margins(G)
    small = control.feedback(1e-3 * G, 1)
    if np.any(np.real(control.poles(small)) >= 0):
        raise ValueError("G: the loop is not stable for small positive gains; no critical gain")
    return float(gm)


@dataclass
class MotorPiDesign:
    """Pole-placement design of the motor speed PI loop C(s) = kp + ki / s.

    Attributes
    ----------
    kp : float
        Proportional gain [V s/rad].
    ki : float
        Integral gain [V/rad].
    poles : tuple of float
        Closed-loop poles [1/s] (dominant first).
    zero : float
        Closed-loop zero -ki/kp [1/s].
    natural_frequency : float
        sqrt(p1 p2) [rad/s].
    dc_gain : float
        Static gain of the closed loop (1 by integral action).
    fitted_gain, fitted_t_em : float
        Least-squares first-order fit K / (t_EM s + 1) of the closed-loop
        step response over the fit window (the paper's approximation, Eq. 6).
    dominant_time_constant : float
        1 / |p1|, the time constant of the dominant pole alone [s].
    """

    kp: float
    ki: float
    poles: tuple[float, float]
    zero: float
    natural_frequency: float
    dc_gain: float
    fitted_gain: float
    fitted_t_em: float
    dominant_time_constant: float


def design_motor_pi(motor: MotorParams, spec: PiDesignSpec,
                    fit_duration: float = 1.0, fit_samples: int = 2001) -> MotorPiDesign:
    """Place the two closed-loop poles of the PI speed loop on G_EM = k / (tau s + 1).

    The closed loop has characteristic polynomial
    tau s^2 + (1 + k kp) s + k ki and one zero at -ki/kp. The dominant pole
    is placed at -ln(settling_band) / settling_time, the other so that the
    natural frequency sqrt(p1 p2) equals the allowed maximum.
    """
    import control

    k, tau = motor.gain, motor.tau
    kp, ki, sigma1, sigma2 = _placed_pi(motor, spec)
    wn = spec.natural_frequency_max
    C = control.ss(control.tf([kp, ki], [1, 0]))
    G = control.ss(control.tf([k], [tau, 1]))
    T_cl = control.feedback(C * G, 1)
    t = np.linspace(0.0, fit_duration, fit_samples)
    resp = control.step_response(T_cl, T=t)
    fit = identify_first_order(t, np.ones_like(t), np.squeeze(resp.outputs))
    return MotorPiDesign(kp=float(kp), ki=float(ki), poles=(-float(sigma1), -float(sigma2)),
                         zero=-float(ki / kp),
                         natural_frequency=float(wn),
                         dc_gain=float(control.dcgain(T_cl)), fitted_gain=fit.gain, fitted_t_em=fit.tau,
                         dominant_time_constant=1.0 / sigma1)


def _placed_pi(motor: MotorParams, spec: PiDesignSpec) -> tuple[float, float, float, float]:
    """(kp, ki, sigma1, sigma2) of the pole placement of :func:`design_motor_pi`."""
    k, tau = motor.gain, motor.tau
    sigma1 = -np.log(spec.settling_band) / spec.settling_time
    wn = spec.natural_frequency_max
    sigma2 = wn**2 / sigma1
    if sigma2 <= sigma1:
        raise ValueError("pi_design: the natural-frequency bound is below the dominant pole; "
                         "raise natural_frequency_max or the settling time")
    kp = ((sigma1 + sigma2) * tau - 1.0) / k
    ki = sigma1 * sigma2 * tau / k
    if kp <= 0:
        raise ValueError("pi_design: the placed poles need a negative proportional gain")
    return float(kp), float(ki), float(sigma1), float(sigma2)


def motor_pi_gains(params: Params) -> tuple[float, float]:
    """(kp, ki) of :func:`design_motor_pi` for ``params`` (the gains only, without the
    first-order fit of the closed loop that the full design reports)."""
    kp, ki, _, _ = _placed_pi(params.motor, params.pi_design)
    return kp, ki


def motor_pi_for(params: Params) -> MotorPiDesign:
    """:func:`design_motor_pi` for the motor and specification in ``params``."""
    return design_motor_pi(params.motor, params.pi_design)


def zoh_discretize(A: np.ndarray, B: np.ndarray, period: float) -> tuple[np.ndarray, np.ndarray]:
    """Zero-order-hold sampling of (A, B) with Drake's ``DiscreteTimeApproximation``."""
    from pydrake.systems.analysis import DiscreteTimeApproximation
    from pydrake.systems.primitives import LinearSystem

    n, m = B.shape
    sampled = DiscreteTimeApproximation(
        LinearSystem(A, B, np.zeros((0, n)), np.zeros((0, m))), period)
    return np.asarray(sampled.A()), np.asarray(sampled.B())


def delay_augment(Ad: np.ndarray, Bd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Model of a one-sample input delay: z = (x, u_applied), z+ = [[Ad, Bd], [0, 0]] z + [0; 1] u."""
    n, m = Bd.shape
    A = np.block([[Ad, Bd], [np.zeros((m, n)), np.zeros((m, m))]])
    B = np.vstack([np.zeros((n, m)), np.eye(m)])
    return A, B


def dlqr(Ad: np.ndarray, Bd: np.ndarray, Q: np.ndarray, R: np.ndarray) -> np.ndarray:
    """Discrete LQR gain K (u = -K x) from Drake's ``DiscreteTimeLinearQuadraticRegulator``."""
    from pydrake.systems.controllers import DiscreteTimeLinearQuadraticRegulator

    K, _S = DiscreteTimeLinearQuadraticRegulator(Ad, Bd, Q, R)
    return np.asarray(K)
