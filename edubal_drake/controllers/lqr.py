"""``lqr`` (and the paper's spellings ``lqr4``, ``lqr3_siso``): LQR designed on the paper's model.

* ``states: 4``: u = -K y on y = (phi, phi_dot, theta, theta_dot) minus the reference
  (paper Sec. 3.2).
* ``states: 3``: the 3-state LQR on (phi_dot, theta - theta_cmd, theta_dot) with the P
  position loop theta_cmd = -kp_position r (phi + theta) around it (Sec. 3.1, Fig. 3),
  run as its equivalent 4-state row.

``design: dlqr`` (default) is Drake's ``DiscreteTimeLinearQuadraticRegulator`` on the
ZOH-sampled model at ``rate_hz``, augmented with the ``delay_samples`` delayed inputs
(zero weight on them); Q, R (and N) serve as the discrete weights. ``design: continuous``
is Drake's ``LinearQuadraticRegulator`` (the paper's gains), sampled as it is. ``K``
given: used as it is (no design).
"""

import dataclasses as dc
import typing

import numpy as np

from ..params import Params, ParamsError
from .base import ControllerBase, DesignedController, Matrix, as_matrix, check_choice, check_gains, register
from .state_feedback import static_design

__all__ = ["Lqr", "lqr_gain"]


def _check_riccati_problem(A, B, Q, discrete: bool) -> None:
    """ValueError unless (A, B) is stabilizable and (A, Q^1/2) detectable (the PBH tests at
    every eigenvalue on or outside the stability boundary): otherwise the Riccati equation
    has no stabilizing solution (and Drake's solver stops the process)."""
    n = A.shape[0]
    w, V = np.linalg.eigh(0.5 * (Q + Q.T))
    root = (V * np.sqrt(np.clip(w, 0.0, None))).T
    scale = max(1.0, float(np.max(np.abs(A))))
    for lam in np.linalg.eigvals(A):
        unstable = abs(lam) >= 1.0 - 1e-9 if discrete else lam.real >= -1e-9
        if not unstable:
            continue
        shifted = A - lam * np.eye(n)
        if np.linalg.matrix_rank(np.hstack([shifted, B]), tol=1e-9 * scale) < n:
            raise ValueError(f"the mode at {complex(lam):.4g} cannot be stabilized (the plant with "
                             "this rate and delay is not stabilizable)")
        if np.linalg.matrix_rank(np.vstack([shifted, root]), tol=1e-9 * scale) < n:
            kind = "unstable" if (abs(lam) > 1 + 1e-6 if discrete else lam.real > 1e-6) else "marginal"
            raise ValueError(f"Q leaves the {kind} mode at {complex(lam):.4g} unweighted (not "
                             "detectable); give the states of that mode positive weights")


def lqr_gain(A, B, Q, R, N=None, period: float | None = None, delay_samples: int = 0,
             integral_weight: float = 0.0) -> np.ndarray:
    """LQR row (u = -K z): continuous (``period`` None) or discrete on the ZOH model with delay.

    z = (x, the delayed inputs oldest first[, q]); with ``integral_weight`` (discrete only)
    the model is augmented with q+ = q + h x_0 (the integral of the wheel angle), weighted so.
    """
    from pydrake.systems.controllers import DiscreteTimeLinearQuadraticRegulator, LinearQuadraticRegulator

    from ..design import delay_augment, zoh_discretize

    n = A.shape[0]
    N = np.zeros((n, 1)) if N is None else N
    if period is None:
        _check_riccati_problem(np.asarray(A, float), np.asarray(B, float), np.asarray(Q, float), False)
        try:
            K, _ = LinearQuadraticRegulator(A, B, Q, R, N)
        except (RuntimeError, SystemExit) as err:   # Drake's failed conditions
            raise ValueError(" ".join(str(err).split())[-200:]) from None
        return np.asarray(K).ravel()
    Ad, Bd = zoh_discretize(A, B, period)
    for _ in range(delay_samples):
        Ad, Bd = delay_augment(Ad, Bd)
    if integral_weight:
        k = Ad.shape[0]
        Ad = np.block([[Ad, np.zeros((k, 1))], [period * np.eye(1, k), np.ones((1, 1))]])
        Bd = np.vstack([Bd, np.zeros((1, 1))])
    m = Ad.shape[0]
    Qa = np.zeros((m, m))
    Qa[:n, :n] = Q
    if integral_weight:
        Qa[m - 1, m - 1] = integral_weight
    Na = np.zeros((m, 1))
    Na[:n] = N
    _check_riccati_problem(Ad, Bd, Qa, True)
    try:
        K, _ = DiscreteTimeLinearQuadraticRegulator(Ad, Bd, Qa, R, Na)
    except (RuntimeError, SystemExit) as err:   # Drake's failed conditions
        raise ValueError(" ".join(str(err).split())[-200:]) from None
    return np.asarray(K).ravel()


@register("lqr", "lqr4", "lqr3_siso")
@dc.dataclass
class Lqr(ControllerBase):
    """LQR on the paper's linear model (see the module docstring).

    Attributes
    ----------
    states : int
        4 (full state) or 3 (with the position loop). ``type: lqr4`` means 4,
        ``lqr3_siso`` means 3.
    Q, R, N : matrix
        Weights (a list of rows, or a list meaning the diagonal); empty: the
        paper's (Q = diag(1, 0.01, 1, 0.01), R = 100 for 4 states;
        Q = diag(0, 1, 0), R = 100 for 3). N: cross weight (n x 1), default 0.
    design : str
        ``dlqr`` or ``continuous``.
    K : list of float
        Given gains (no design): states (+ delay_samples with the delayed inputs).
    kp_position : float
        P gain of the position loop [rad/m] (3 states; paper Fig. 5: 0.58).
    """

    type: str = "lqr4"
    states: int = 0
    Q: Matrix = dc.field(default_factory=list)
    R: Matrix = dc.field(default_factory=list)
    N: Matrix = dc.field(default_factory=list)
    design: str = "dlqr"
    K: typing.List[float] = dc.field(default_factory=list)
    kp_position: float = 0.58

    @property
    def n_states(self) -> int:
        """4 or 3: the design's state count."""
        if self.states:
            return self.states
        return 3 if self.type == "lqr3_siso" else 4

    def _validate(self):
        n = self.n_states
        if self.states not in (0, 3, 4):
            raise ParamsError(f"controller.states: got {self.states}, use 4 or 3")
        if self.type == "lqr4" and n != 4 or self.type == "lqr3_siso" and n != 3:
            raise ParamsError(f"controller.states: {self.type} has {4 if self.type == 'lqr4' else 3} "
                              "states; use type: lqr to choose")
        check_choice(self, "design", ("dlqr", "continuous"))
        if not -100.0 <= self.kp_position <= 100.0:
            raise ParamsError(f"controller.kp_position: got {self.kp_position}, use -100 .. 100 rad/m")
        if self.K:
            check_gains(self.K, "controller.K")
            if len(self.K) not in (n, n + self.delay_samples) or \
                    (len(self.K) != n and not self.delay_samples):
                raise ParamsError(f"controller.K: {n} states need {n} gains ({n + self.delay_samples} "
                                  f"with the delayed inputs), got {len(self.K)}")
            if self.Q or self.R or self.N:
                raise ParamsError("controller.K: give either K or the weights Q, R (N), not both")
            return
        Q, R, _N = self.weights()
        if np.any(np.linalg.eigvalsh(0.5 * (Q + Q.T)) < -1e-12):
            raise ParamsError("controller.Q: must be symmetric positive semidefinite")
        if np.any(np.linalg.eigvalsh(R) <= 0):
            raise ParamsError("controller.R: must be positive definite")

    def weights(self):
        """(Q, R, N) as arrays: the given ones or the paper's."""
        from ..design import LQR3_WEIGHTS, LQR4_WEIGHTS

        n = self.n_states
        Q0, R0 = LQR4_WEIGHTS if n == 4 else LQR3_WEIGHTS
        Q = as_matrix(self.Q, n, n, "controller.Q") if self.Q != [] else Q0
        R = as_matrix(self.R, 1, 1, "controller.R") if self.R != [] else R0
        N = as_matrix(self.N, n, 1, "controller.N") if self.N != [] else np.zeros((n, 1))
        return Q, R, N

    def synthesize(self, params: Params) -> DesignedController:
        from ..design import reduced_model
        from ..linearize import linearize_servo_plant

        n = self.n_states
        model = linearize_servo_plant(params)
        if self.K:
            K = np.asarray(self.K, dtype=float)
        else:
            A, B = (model.A, model.B) if n == 4 else reduced_model(model)
            Q, R, N = self.weights()
            K = lqr_gain(A, B, Q, R, N, None if self.design == "continuous" else self.period,
                         self.delay_samples)
        info = {"gains": K.tolist()}
        if n == 3:
            # theta_cmd = -kp r (phi + theta): the row on (phi, phi_dot, theta, theta_dot).
            kp, r = self.kp_position, params.robot.r
            K = np.concatenate([[K[1] * kp * r, K[0], K[1] * (1 + kp * r), K[2]], K[3:]])
        return static_design(self, params, K, self.type, info)
