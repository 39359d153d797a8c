"""Region of attraction of the balancing loop: a sums-of-squares certificate, checked by simulation.

The closed loop is the paper's nonlinear model (``analysis.models.nonlinear``: Eqs.
3-4 with the first-order servo, Eq. 6) under state feedback
u = sat(-K x), x = (phi, phi_d, theta, theta_d), u the wheel-speed
reference, optionally saturated at the no-load wheel speed
``motor.gain * motor.voltage_limit`` (the fastest reference the servo can
follow). The certificate is a quadratic V(x) = x' P x and a level rho with

    V_dot(x) < 0  for all x != 0 with V(x) <= rho,

proved for the true trigonometric dynamics, not a Taylor truncation:

* sin(theta) and cos(theta) are indeterminates s, c tied to theta by the
  unit circle s^2 + c^2 = 1 and by four polynomial inequalities that hold for
  every real theta: theta (theta - s) >= 0, theta (s - theta + theta^3/6) >= 0,
  c >= 1 - theta^2/2 and c <= 1 - theta^2/2 + theta^4/24. The true graph
  (theta, sin theta, cos theta) lies in this semialgebraic set, so a
  certificate on the set holds for the true model.
* theta_dd has the denominator D(c) = m (2 l^2 + 2 r l c + r^2) > 0 for
  |c| <= 1; the condition is multiplied by D (same sign), which keeps it
  polynomial (degree 4).
* The saturation splits the state space into the linear region
  (K x)^2 <= u_max^2 and the saturated region -K x >= u_max (u = u_max); the
  other saturated region follows by the odd symmetry of the closed loop
  (f(-x) = -f(x), V even). Each region is a separate S-procedure condition
  sharing V and rho.

The S-procedure: for each region j,

    -D V_dot_j - eps |z|^2 - lambda_j (rho - V) - sum_i sigma_ij g_i - mu_j h - tau_j r_j   is SOS,

with SOS multipliers lambda, sigma, tau (degree 2, or constants for the
degree-4 constraints) and a free multiplier mu of the circle equality h.
Everything is written in scaled coordinates z = x / scale (``DEFAULT_SCALE``,
a physical box), where the SDPs are well conditioned.

Search (``certify_roa``): start from the best-conditioned quadratic
Lyapunov function of the linearized closed loop (min cond(P) subject to
A' P + P A <= -2 alpha P, an SDP); then alternate (a) bisection on rho with
V fixed and (b) with the multipliers lambda_j of the last feasible rho
fixed, a search over P that minimizes V at a unit tilt from rest (so that
the certified set reaches furthest along the theta axis), until the certified
tilt stops growing. Clarabel solves every SDP (license free, in Drake).

Confirmation (``check_roa``): initial states sampled uniformly in the
certified ellipsoid are simulated with the nonlinear Drake model
(``SymbolicVectorSystem`` plus a ``Saturation``); the true boundary is
estimated along rays by bisection on the initial condition, in particular
the largest recoverable tilt from rest, against which the certified tilt is
reported.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from ...params import Params
from ..models.nonlinear import paper_dynamics, paper_dynamics_rational

__all__ = ["DEFAULT_SCALE", "RoaCertificate", "RoaCheck", "certify_roa", "check_roa",
           "wheel_speed_limit", "continuous_equivalent_gain", "ClosedLoopSimulator",
           "plot_roa_slice", "sector_box", "VOLUME_BOX", "VolumeFraction",
           "simulated_volume_fraction", "continuous_law", "closed_loop_field"]

#: Scale of each state for the SOS programs: (phi [rad], phi_d [rad/s], theta [rad], theta_d [rad/s]).
DEFAULT_SCALE = (5.0, 30.0, 0.5, 5.0)


def wheel_speed_limit(params: Params) -> float:
    """Largest wheel-speed reference the servo can follow: the no-load speed at full voltage [rad/s]."""
    return params.motor.gain * params.motor.voltage_limit


def continuous_equivalent_gain(K: np.ndarray) -> np.ndarray:
    """The 4-state continuous-time gain equivalent to a firmware gain.

    A delay-augmented gain (5 entries: u_k = -K4 x_k - k5 u_(k-1)) becomes
    K4 / (1 + k5), its steady-state equivalent; a 4-entry gain is returned as is.
    """
    K = np.asarray(K, dtype=float).ravel()
    if K.size == 5:
        return K[:4] / (1.0 + K[4])
    if K.size != 4:
        raise ValueError(f"state-feedback gain: expected 4 or 5 entries, got {K.size}")
    return K


@dataclass
class RoaCertificate:
    """A certified region of attraction {x : x' P x <= rho}.

    Attributes
    ----------
    P : ndarray, shape (n, n)
        The quadratic Lyapunov function in physical units, z = (phi, phi_d, theta, theta_d)
        and, for a dynamic law, its n - 4 states after them.
    rho : float
        The certified level.
    K : ndarray, shape (n,)
        The row it certifies: u = sat(-K z) (a static gain; for a dynamic law -(D, C)).
    u_max : float or None
        Wheel-speed reference saturation [rad/s]; None without saturation.
    certified_tilt : float
        Largest |theta_0| [rad] with (0, 0, theta_0, 0) in the set.
    tilt_history : list of float
        Certified tilt after each alternation step [rad].
    solves : int
        SDPs solved.
    seconds : float
        Wall time of the search.
    """

    P: np.ndarray
    rho: float
    K: np.ndarray
    u_max: float | None
    certified_tilt: float
    tilt_history: list[float] = field(default_factory=list)
    solves: int = 0
    seconds: float = 0.0
    #: A dynamic law's continuous-time matrices (A, B, C, D) on x, or None for a static gain.
    law: tuple | None = None
    #: The decrease margin eps proved: V_dot <= -eps |z / scale|^2 on the set (scaled
    #: coordinates, as the sampled certificate's ``margin``); nan where not recorded.
    margin: float = math.nan

    @property
    def states(self) -> int:
        """n: 4 plant states plus the law's."""
        return self.P.shape[0]

    @property
    def largest_input(self) -> float:
        """max |K x| over the certified set [rad/s]: beyond ``u_max``, the set reaches saturation."""
        return math.sqrt(self.rho * float(self.K @ np.linalg.solve(self.P, self.K)))

    def value(self, x: np.ndarray) -> np.ndarray:
        """V(z) for one state (n,) or a batch (N, n)."""
        x = np.atleast_2d(x)
        return np.einsum("ni,ij,nj->n", x, self.P, x)

    def contains(self, x: np.ndarray) -> np.ndarray:
        """Whether states lie in the certified set."""
        return self.value(x) <= self.rho

    def sample(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """n states uniformly distributed in the certified ellipsoid, shape (n, states)."""
        d = rng.standard_normal((n, self.states))
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        radius = rng.random(n) ** (1.0 / self.states)
        L = np.linalg.cholesky(self.P / self.rho)
        return np.linalg.solve(L.T, (d * radius[:, None]).T).T


def sector_box(theta_max: float) -> tuple[tuple[float, float], tuple[float, float]]:
    """Ranges of sin(theta)/theta and (1 - cos(theta))/theta^2 over |theta| <= theta_max.

    Both are even and decrease on [0, pi] (so their extremes are at 0 and
    theta_max); limits 1 and 1/2 at theta = 0.
    """
    t = min(float(theta_max), math.pi)
    if t < 1e-6:
        return (1.0, 1.0), (0.5, 0.5)
    return (math.sin(t) / t, 1.0), ((1 - math.cos(t)) / t**2, 0.5)


def law_scale(law: tuple, plant_scale) -> np.ndarray:
    """Scales of a law's states for the SOS programs: what each reaches when the plant states
    sit at their scales (|B| s / max(|A_ii|, 1 1/s)), at least 1e-3."""
    A, B = law[0], law[1]
    reach = np.abs(B) @ np.asarray(plant_scale, dtype=float)[:4]
    return np.maximum(reach / np.maximum(np.abs(np.diag(A)), 1.0), 1e-3)


def continuous_law(designed) -> tuple:
    """A designed dynamic controller's law as continuous-time (A, B, C, D) on x: a discrete law
    by the inverse of its zero-order hold (matrix logarithm), its compute delay left out.
    ValueError when the law has no real continuous equivalent (a pole on the negative real
    axis or at 0 of the discrete law)."""
    from scipy.linalg import expm, logm

    lin = designed.linear_law().on_y()
    A, B, C, D = lin.A, lin.B, lin.C, lin.D
    n = A.shape[0]
    if not lin.dt or n == 0:
        return A, B, C, D
    poles = np.linalg.eigvals(A)
    if np.any(np.abs(poles) < 1e-6) or np.any((np.abs(poles.imag) < 1e-12) & (poles.real < 0)):
        raise ValueError("the discrete law has no real continuous equivalent (a pole on the "
                         "negative real axis or at 0)")
    M = np.block([[A, B], [np.zeros((B.shape[1], n)), np.eye(B.shape[1])]])
    import warnings

    with np.errstate(all="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore")  # logm's "may be inaccurate": checked below
        L = logm(M) / lin.dt
    scale = max(1.0, float(np.max(np.abs(L))) if np.all(np.isfinite(L)) else 1.0)
    if not np.all(np.isfinite(L)) or np.max(np.abs(np.imag(L))) > 1e-9 * scale:
        raise ValueError("the discrete law has no real continuous equivalent (a pole on the "
                         "negative real axis or at 0)")
    L = np.real(L)
    if np.max(np.abs(expm(L * lin.dt) - M)) > 1e-8 * max(1.0, float(np.max(np.abs(M)))):
        raise ValueError("the discrete law's continuous equivalent is not accurate (matrix "
                         "logarithm); its region of attraction is not checked")
    return L[:n, :n], L[:n, n:], C, D


class _Problem:
    """The closed-loop polynomial data in scaled coordinates, shared by all SDPs.

    With s = theta sigma and 1 - c = theta^2 kappa, D x_dot (x_dot with
    theta_dd multiplied by the denominator D > 0) is affine in (sigma, kappa)
    without a sigma kappa product, so -D V_dot >= 0 holds for every
    (sigma, kappa) in a box iff it holds at the four corners.
    """

    def __init__(self, params: Params, K: np.ndarray, u_max: float | None, scale, law=None,
                 margin: float = 1e-4):
        from pydrake.symbolic import Polynomial, Variable, Variables

        self.margin = margin  # -D V_dot >= margin |z|^2: robust to the solver's tolerance

        self.scale = np.asarray(scale, dtype=float)
        self.K = np.asarray(K, dtype=float)
        self.u_max = u_max
        sc = self.scale
        n = len(sc)
        names = ("z_phi", "z_phi_d", "z_theta", "z_theta_d") + tuple(f"z_c{i}" for i in range(n - 4))
        self.z = np.array([Variable(name) for name in names])
        self.vars = Variables(self.z)
        self._sigma, self._kappa = Variable("sigma"), Variable("kappa")
        x = [sc[i] * self.z[i] for i in range(n)]  # the plant's 4 states, then the law's
        theta = x[2]
        s = theta * self._sigma
        c = 1 - theta**2 * self._kappa

        def scaled_field(u):
            """D z_dot as polynomials in z (coefficients in sigma, kappa), for reference u."""
            f, D = paper_dynamics_rational(params, x[:4], u, s, c)
            Dxdot = [D * f[0], D * f[1], D * f[2], f[3]]
            if law is not None:  # the law's states: xc_dot = A xc + B x (times D, as the rest)
                A, B = law[0], law[1]
                Dxdot += [D * (sum(A[i, j] * x[4 + j] for j in range(n - 4))
                               + sum(B[i, j] * x[j] for j in range(4))) for i in range(n - 4)]
            return [Polynomial((Dxdot[i] / sc[i]).Expand(), self.vars) for i in range(n)]

        u_lin = -sum(self.K[i] * x[i] for i in range(n))
        self.regions = []  # (D z_dot, region constraint >= 0 or None)
        if u_max is None:
            self.regions.append((scaled_field(u_lin), None))
        else:
            self.regions.append((scaled_field(u_lin),
                                 Polynomial((1 - (u_lin / u_max) ** 2).Expand(), self.vars)))
            # u_lin >= u_max: u = u_max (the region u_lin <= -u_max is its mirror image)
            self.regions.append((scaled_field(u_max + 0 * theta),
                                 Polynomial(((u_lin - u_max) / u_max).Expand(), self.vars)))
        self.zz = Polynomial(sum(zi * zi for zi in self.z), self.vars)

    def corners(self, theta_max: float):
        """The region fields at the four corners of the sector box, as polynomials in z."""
        (s_lo, s_hi), (k_lo, k_hi) = sector_box(theta_max)
        out = []
        for Dzdot, region in self.regions:
            for sv in (s_lo, s_hi):
                for kv in (k_lo, k_hi):
                    env = {self._sigma: sv, self._kappa: kv}
                    out.append(([p.EvaluatePartial(env) for p in Dzdot], region))
        return out

    def quadratic(self, P):
        from pydrake.symbolic import Polynomial

        z, n = self.z, len(self.z)
        return Polynomial(sum(P[i, j] * z[i] * z[j] for i in range(n) for j in range(n)), self.vars)

    def add_conditions(self, prog, V, rho, theta_max, lambdas=None, eps=None):
        """Add the S-procedure SOS condition of every region and corner; return the lambdas."""
        from pydrake.symbolic import Polynomial

        eps = self.margin if eps is None else eps
        prog.AddIndeterminates(self.z)
        grad = [V.Differentiate(zi) for zi in self.z]
        out = []
        for j, (Dzdot, region) in enumerate(self.corners(theta_max)):
            DVdot = sum(grad[i] * Dzdot[i] for i in range(len(self.z)))
            lam = prog.NewSosPolynomial(self.vars, 2)[0] if lambdas is None else lambdas[j]
            expr = -DVdot - eps * self.zz - lam * (Polynomial(rho) - V)
            if region is not None:
                expr -= prog.NewSosPolynomial(self.vars, 2)[0] * region
            prog.AddSosConstraint(expr)
            out.append(lam)
        return out


def _solve(prog, options=None):
    """Clarabel; its INFO lines on infeasible levels (expected in a bisection) are muted."""
    import logging

    from pydrake.solvers import ClarabelSolver

    log = logging.getLogger("drake")
    level = log.level
    log.setLevel(max(level, logging.WARNING))
    try:
        return ClarabelSolver().Solve(prog, None, options)
    finally:
        log.setLevel(level)


def _initial_lyapunov(A: np.ndarray, alpha: float) -> np.ndarray:
    """min cond(P) s.t. P >= I, A' P + P A <= -2 alpha P (scaled coordinates), normalized P_33 = 1."""
    from pydrake.solvers import MathematicalProgram

    n = A.shape[0]
    prog = MathematicalProgram()
    P = prog.NewSymmetricContinuousVariables(n, "P")
    t = prog.NewContinuousVariables(1, "t")[0]
    with np.errstate(invalid="ignore"):  # numpy flags object (symbolic) arithmetic spuriously
        prog.AddPositiveSemidefiniteConstraint(P - np.eye(n))
        prog.AddPositiveSemidefiniteConstraint(t * np.eye(n) - P)
        prog.AddPositiveSemidefiniteConstraint(-(A.T @ P + P @ A + 2 * alpha * P))
    prog.AddLinearCost(t)
    res = _solve(prog)
    if not res.is_success():
        raise RuntimeError("no quadratic Lyapunov function for the linearized closed loop: "
                           "is the controller stabilizing?")
    P = res.GetSolution(P)
    return P / P[2, 2]


def _theta_extent(P: np.ndarray, rho: float) -> float:
    """max |z_theta| over {z' P z <= rho} (scaled units)."""
    return math.sqrt(rho * np.linalg.inv(P)[2, 2])


def _feasible(problem: _Problem, P: np.ndarray, rho: float):
    """Multipliers certifying {z' P z <= rho}, or None."""
    from pydrake.solvers import MathematicalProgram

    prog = MathematicalProgram()
    theta_max = problem.scale[2] * _theta_extent(P, rho)
    lams = problem.add_conditions(prog, problem.quadratic(P), rho, theta_max)
    res = _solve(prog)
    if not res.is_success():
        return None
    return [res.GetSolution(lam) for lam in lams]


def _improve_lyapunov(problem: _Problem, lambdas, rho: float, P_now: np.ndarray,
                      growth: float):
    """With the multipliers fixed, the P (scaled) minimizing V at unit tilt; None if infeasible.

    The new set may reach ``growth`` times further in theta than the current
    one (a linear matrix inequality in P, by Schur complement); the sector box
    is that of the larger reach.
    """
    from pydrake.solvers import MathematicalProgram
    from pydrake.symbolic import Polynomial

    n = P_now.shape[0]
    prog = MathematicalProgram()
    P = prog.NewSymmetricContinuousVariables(n, "P")
    extent = growth * _theta_extent(P_now, rho)
    e3 = np.zeros((n, 1))
    e3[2] = 1.0
    with np.errstate(invalid="ignore"):  # numpy flags object (symbolic) arithmetic spuriously
        prog.AddPositiveSemidefiniteConstraint(
            P - 1e-3 * np.min(np.linalg.eigvalsh(P_now)) * np.eye(n))
        prog.AddPositiveSemidefiniteConstraint(
            np.block([[P, e3], [e3.T, np.array([[extent**2 / rho]])]]))
    z = problem.z
    V = Polynomial(sum(z[i] * P[i, j] * z[j] for i in range(n) for j in range(n)), problem.vars)
    problem.add_conditions(prog, V, rho, problem.scale[2] * extent, lambdas=lambdas)
    prog.AddLinearCost(P[2, 2])
    res = _solve(prog)
    if not res.is_success():
        return None
    return res.GetSolution(P)


def _largest_level(problem: _Problem, P: np.ndarray, lo: float, hi: float, steps: int,
                   lam_lo=None):
    """Geometric bisection for the largest feasible rho in [lo, hi].

    ``lam_lo``: multipliers certifying ``lo`` (lo = 0: search a feasible start).
    Returns (rho, multipliers, solves); rho = 0 and None when nothing is feasible.
    """
    solves = 0
    if lo <= 0:  # find a feasible start by shrinking
        lo = hi
        while lo > hi * 1e-6:
            lam_lo = _feasible(problem, P, lo)
            solves += 1
            if lam_lo is not None:
                break
            lo /= 8
        else:
            return 0.0, None, solves
        hi = 8 * lo
    while True:  # make sure hi is infeasible
        lam = _feasible(problem, P, hi)
        solves += 1
        if lam is None:
            break
        lo, lam_lo, hi = hi, lam, 4 * hi
    for _ in range(steps):
        mid = math.sqrt(lo * hi)
        lam = _feasible(problem, P, mid)
        solves += 1
        if lam is None:
            hi = mid
        else:
            lo, lam_lo = mid, lam
    return lo, lam_lo, solves


def linear_closed_loop(params: Params, K: np.ndarray | None, law: tuple | None, scale):
    """The linearized closed loop the certificates start from: (K, law, Acl, scale, decay).

    A static gain by its continuous equivalent (:func:`continuous_equivalent_gain`); a
    dynamic law (A, B, C, D) on the augmented state (x, xc) with u = -K (x, xc), its states
    scaled by :func:`law_scale` after the plant's 4. ``decay`` is the slowest pole's decay
    rate [1/s]; ValueError when the linearized loop is unstable.
    """
    from ...linearize import closed_form_model

    sc = np.asarray(scale, dtype=float)[:4]
    model = closed_form_model(params)
    if law is None:
        K = continuous_equivalent_gain(K)
        Acl = model.A - model.B @ K.reshape(1, -1)
    else:
        A_c, B_c, C_c, D_c = (np.atleast_2d(np.asarray(m, dtype=float)) for m in law)
        law = (A_c, B_c, C_c, D_c)
        K = -np.concatenate([D_c.ravel(), C_c.ravel()])  # u = -K (x, xc)
        Acl = np.block([[model.A + model.B @ D_c, model.B @ C_c], [B_c, A_c]])
        sc = np.concatenate([sc, law_scale(law, sc)])
    poles = np.linalg.eigvals(Acl)
    if np.max(poles.real) >= 0:
        raise ValueError("the linearized closed loop is unstable: no region of attraction")
    return K, law, Acl, sc, float(np.min(-poles.real))


def certify_roa(params: Params, K: np.ndarray | None, saturation: bool = True,
                scale=DEFAULT_SCALE, iterations: int = 6, bisection_steps: int = 4,
                growth: float = 1.0, alpha: float | None = None,
                law: tuple | None = None) -> RoaCertificate:
    """Certify a region of attraction of the nonlinear closed loop (see the module docstring).

    Parameters
    ----------
    params : Params
        Robot and servo parameters (and motor ones for the saturation).
    K : array_like, shape (4,) or (5,), or None
        State feedback u = -K x (a delay-augmented gain is replaced by its
        continuous equivalent, :func:`continuous_equivalent_gain`); None with ``law``.
    law : tuple (A, B, C, D), optional
        A dynamic law instead, continuous in time, on x: xc_dot = A xc + B x, u = C xc + D x
        (:func:`continuous_law` of a designed controller); the certificate is on the
        augmented state (x, xc), its tilt from rest with the law at rest.
    saturation : bool
        Saturate u at :func:`wheel_speed_limit`.
    scale : sequence of 4 float
        State scaling of the SOS programs.
    iterations : int
        Largest number of alternations between the level bisection and the
        Lyapunov search (it stops earlier when the tilt grows by under 1 %).
    bisection_steps : int
        Geometric bisection steps on rho per alternation.
    growth : float
        How much further in theta the Lyapunov search may reach per alternation.
    alpha : float, optional
        Decay rate of the initial Lyapunov function [1/s]; default a fifth of
        the slowest closed-loop pole.

    Returns
    -------
    RoaCertificate
    """
    start = time.perf_counter()
    u_max = wheel_speed_limit(params) if saturation else None
    K, law, Acl, sc, decay = linear_closed_loop(params, K, law, scale)
    if alpha is None:
        alpha = 0.2 * decay
    P = _initial_lyapunov(np.diag(1 / sc) @ Acl @ np.diag(sc), alpha)
    # a law's slow states (an integrator) decrease V slowly: a larger margin keeps the
    # certificate clear of the SDP solver's tolerance
    problem = _Problem(params, K, u_max, sc, law, margin=1e-4 if law is None else 1e-3)
    solves = 1
    history: list[float] = []
    best = (P, 0.0, 0.0)  # (P, rho, tilt)
    rho, hi, lambdas = 0.0, 1.0, None

    for _ in range(iterations):
        rho, lambdas, n = _largest_level(problem, P, rho, hi, bisection_steps, lambdas)
        solves += n
        if lambdas is None:
            break
        tilt = sc[2] * math.sqrt(rho / P[2, 2])
        history.append(tilt)
        if tilt > best[2]:
            best = (P.copy(), rho, tilt)
        if len(history) > 1 and history[-1] < history[-2] * 1.01:
            break
        P_new = _improve_lyapunov(problem, lambdas, rho, P, growth)
        solves += 1
        if P_new is None:
            break
        P, hi = P_new, growth**2 * rho

    P, rho, _ = best
    if rho <= 0:
        raise RuntimeError("no certified level: the SOS program is infeasible even near the origin")
    P_phys = np.diag(1 / sc) @ P @ np.diag(1 / sc)
    return RoaCertificate(P=P_phys, rho=rho, K=K, u_max=u_max,
                          certified_tilt=math.sqrt(rho / P_phys[2, 2]), tilt_history=history,
                          solves=solves, seconds=time.perf_counter() - start, law=law)


class LinearTail:
    """Whether what is left of a run is the linear loop's: from states Z, the linearized loop
    z+ = M z (one sample: a sampled loop's period, or a continuous loop's transition over a
    short step), unsaturated, keeps |theta| = |z_2| <= ``linear_tilt`` and the input H z
    within half the saturation ``u_max`` until it has decayed by 1e-6. A run that gets there
    need not be simulated out (the wheel angle's slow return takes tens of seconds at the
    paper's gains): within 2 degrees of tilt and half the input the nonlinear loop is the
    linear one, as a run's end within a small neighbourhood assumes too."""

    def __init__(self, M: np.ndarray, H: np.ndarray, u_max: float | None,
                 linear_tilt: float = math.radians(2.0)):
        self.H = np.asarray(H, dtype=float).ravel()
        self.u_limit = 0.5 * u_max if u_max is not None else math.inf
        self.linear_tilt = linear_tilt
        rate = float(np.max(np.abs(np.linalg.eigvals(M))))
        # samples until the linear loop is down to 1e-6 of where it starts (at most 2 x 10^5):
        # the tilt and input rows of M^k for all of them, once (a run's check is one product)
        self.samples = int(min(2e5, math.ceil(math.log(1e-6) / math.log(rate)))) if rate < 1 \
            else 0
        n = M.shape[0]
        rows = np.empty((max(self.samples, 1), 2, n))
        rows[0] = np.vstack([np.eye(n)[2], self.H])
        for k in range(1, self.samples):
            rows[k] = rows[k - 1] @ M
        self._rows = rows

    def safe(self, Z: np.ndarray) -> np.ndarray:
        """For each row of Z (N, n): whether the linear tail from it is safe (bool, (N,))."""
        Z = np.atleast_2d(np.asarray(Z, dtype=float))
        if not self.samples or not len(Z):
            return np.zeros(len(Z), dtype=bool)
        ok = np.ones(len(Z), dtype=bool)
        for k in range(0, self.samples, 512):  # in blocks: most runs that fail, fail early
            Y = np.abs(self._rows[k:k + 512] @ Z[ok].T)  # (512, 2, N left)
            ok[ok] = (Y[:, 0].max(axis=0) <= self.linear_tilt) & (Y[:, 1].max(axis=0)
                                                                 <= self.u_limit)
            if not ok.any():
                break
        return ok


class ClosedLoopSimulator:
    """The nonlinear closed loop in Drake: the paper model (SymbolicVectorSystem), u = sat(-K x).

    ``converges(x0)`` simulates from x0 and reports whether the trajectory
    reaches a small neighbourhood of the upright equilibrium (every scaled
    state within ``tolerance``) within ``horizon`` seconds without falling
    over (|theta| < ``fall_angle``). The simulation stops when it gets there:
    the neighbourhood is small enough for the linearization's exponential
    stability to hold it (the closed loop is asymptotically stable there);
    or, looked at every half second, when what is left is the linear loop's
    (:class:`LinearTail`, sampled every 10 ms; ``linear_tilt`` 0 turns it
    off). Fall and convergence are looked at every ``check_period`` seconds
    of simulated time (a monitor called at every integrator step took two
    thirds of the run time; a robot past 90 degrees does not come back within
    a tenth of a second).
    """

    def __init__(self, params: Params, K: np.ndarray | None, u_max: float | None,
                 horizon: float = 200.0, tolerance: float = 1e-2, fall_angle: float = math.pi / 2,
                 scale=DEFAULT_SCALE, law: tuple | None = None, check_period: float = 0.1,
                 linear_tilt: float = math.radians(2.0)):
        from pydrake.systems.analysis import Simulator
        from pydrake.systems.framework import DiagramBuilder
        from pydrake.systems.primitives import LinearSystem, MatrixGain, Saturation
        from scipy.linalg import expm

        from ..models.nonlinear import paper_symbolic_system

        builder = DiagramBuilder()
        plant = builder.AddSystem(paper_symbolic_system(params))  # first: its states come first
        if law is None:
            gain = builder.AddSystem(MatrixGain(-continuous_equivalent_gain(K).reshape(1, 4)))
        else:  # the continuous law on x: its states after the plant's
            gain = builder.AddSystem(LinearSystem(*law))
            scale = np.concatenate([np.asarray(scale, dtype=float)[:4],
                                    law_scale(law, scale)])
        builder.Connect(plant.get_output_port(0), gain.get_input_port(0))
        if u_max is None:
            builder.Connect(gain.get_output_port(0), plant.get_input_port(0))
        else:
            sat = builder.AddSystem(Saturation([-u_max], [u_max]))
            builder.Connect(gain.get_output_port(0), sat.get_input_port(0))
            builder.Connect(sat.get_output_port(0), plant.get_input_port(0))
        self._diagram = builder.Build()
        self._simulator = Simulator(self._diagram)
        self._context = self._simulator.get_mutable_context()
        self._plant = plant
        self._scale = np.asarray(scale, dtype=float)
        self.horizon, self.tolerance, self.fall_angle = horizon, tolerance, fall_angle
        self.check_period = check_period
        self._simulator.get_mutable_integrator().set_target_accuracy(1e-6)
        K_lin, _, Acl, _, _ = linear_closed_loop(params, K, law, DEFAULT_SCALE)
        self._tail = LinearTail(expm(Acl * 0.01), -K_lin, u_max, linear_tilt)

    def converges(self, x0) -> bool:
        """Whether the closed loop from x0 = (phi, phi_d, theta, theta_d) (a dynamic law at rest)
        or from a whole augmented state reaches the equilibrium."""
        self._context.SetTime(0.0)
        x0 = np.asarray(x0, dtype=float)
        n = self._context.num_continuous_states()
        self._context.SetContinuousState(np.concatenate([x0, np.zeros(n - len(x0))]))
        self._simulator.Initialize()
        state = self._context.get_continuous_state_vector()
        t, tail_at = 0.0, 0.0
        while True:
            x = state.CopyToVector()
            if abs(x[2]) > self.fall_angle or not np.all(np.isfinite(x)):
                return False
            if np.max(np.abs(x / self._scale)) < self.tolerance:
                return True
            if t >= tail_at and abs(x[2]) < self._tail.linear_tilt:
                if self._tail.safe(x)[0]:
                    return True
                tail_at = t + 0.5
            if t >= self.horizon:
                return False
            t = min(t + self.check_period, self.horizon)
            try:
                self._simulator.AdvanceTo(t)
            except RuntimeError:
                return False

    def boundary_along(self, direction, limit: float, steps: int = 12) -> float:
        """Largest a in [0, limit] (bisection) with converges(a * direction), assuming one crossing."""
        direction = np.asarray(direction, dtype=float)
        if self.converges(limit * direction):
            return limit
        lo, hi = 0.0, limit
        for _ in range(steps):
            mid = 0.5 * (lo + hi)
            if self.converges(mid * direction):
                lo = mid
            else:
                hi = mid
        return lo


@dataclass
class RoaCheck:
    """A certificate against simulation.

    Attributes
    ----------
    certificate : RoaCertificate
    samples : ndarray, shape (N, n)
        Initial states sampled uniformly in the certified set (n: the certificate's states).
    converged : ndarray of bool, shape (N,)
        Whether each sample converged in the Drake simulation.
    simulated_tilt : float
        Largest recoverable tilt from rest found by bisection [rad] (one sign:
        the closed loop is odd, f(-x) = -f(x)).
    ray_angles : ndarray
        Directions in the (theta, theta_d) plane (phi = phi_d = 0), angle of
        (theta / scale, theta_d / scale) [rad].
    ray_radii_certified, ray_radii_simulated : ndarray
        Distance along each ray (scaled units) to the certified and the
        simulated boundary.
    scale : ndarray
        The state scaling of the rays (:data:`DEFAULT_SCALE`).
    seconds : float
        Wall time of the simulations.
    """

    certificate: RoaCertificate
    samples: np.ndarray
    converged: np.ndarray
    simulated_tilt: float
    ray_angles: np.ndarray
    ray_radii_certified: np.ndarray
    ray_radii_simulated: np.ndarray
    scale: np.ndarray
    seconds: float = 0.0

    @property
    def all_samples_converged(self) -> bool:
        return bool(np.all(self.converged))

    @property
    def ratio(self) -> float:
        """Certified tilt / simulated tilt (1 would be a tight certificate; 0 when the loop
        recovers from no tilt at all in simulation)."""
        return self.certificate.certified_tilt / self.simulated_tilt if self.simulated_tilt else 0.0

    def to_dict(self) -> dict:
        c = self.certificate
        return {"certified_tilt_deg": math.degrees(c.certified_tilt),
                "simulated_tilt_deg": math.degrees(self.simulated_tilt),
                "ratio": self.ratio, "rho": c.rho, "P": c.P.tolist(),
                "saturation_rad_s": c.u_max, "largest_input_rad_s": c.largest_input,
                "samples": int(len(self.samples)),
                "samples_converged": int(np.sum(self.converged)),
                "certificate_seconds": c.seconds, "sdp_solves": c.solves,
                "decrease_margin": c.margin if math.isfinite(c.margin) else None,
                "simulation_seconds": self.seconds,
                "tilt_history_deg": [math.degrees(t) for t in c.tilt_history]}


def check_roa(params: Params, certificate: RoaCertificate, samples: int = 200, rays: int = 16,
              seed: int = 0, scale=DEFAULT_SCALE) -> RoaCheck:
    """Simulate samples of the certified set and estimate the true boundary along rays."""
    start = time.perf_counter()
    sim = ClosedLoopSimulator(params, certificate.K, certificate.u_max, scale=scale,
                              law=certificate.law)
    rng = np.random.default_rng(seed)
    from ...progress import bar

    X0 = certificate.sample(samples, rng)
    converged = np.array([sim.converges(x0) for x0 in bar(X0, desc="ROA: simulating samples",
                                                          unit="run")], dtype=bool)
    # the closed loop is odd (f(-x) = -f(x)): one sign per ray suffices
    tilt = sim.boundary_along([0, 0, 1, 0], limit=math.pi / 2 - 1e-3)
    sc = np.asarray(scale, dtype=float)
    angles = np.linspace(0, np.pi, rays, endpoint=False)
    r_cert, r_sim = [], []
    for a in angles:
        d_scaled = np.array([0.0, 0.0, math.cos(a), math.sin(a)])
        d = d_scaled * sc
        d_all = np.concatenate([d, np.zeros(certificate.states - 4)])  # the law at rest
        r_cert.append(math.sqrt(certificate.rho / float(d_all @ certificate.P @ d_all)))
        limit = (math.pi / 2 - 1e-3) / max(abs(d[2]), 1e-9)
        r_sim.append(sim.boundary_along(d, limit=min(limit, 20.0)))
    return RoaCheck(certificate, X0, converged, tilt, angles, np.array(r_cert), np.array(r_sim),
                    sc, time.perf_counter() - start)


def closed_loop_field(params: Params, certificate: RoaCertificate, Z: np.ndarray) -> np.ndarray:
    """z_dot of the certified closed loop for states Z (N, n): the paper's nonlinear model under
    u = sat(-K z), and a dynamic law's xc_dot = A xc + B x (numpy)."""
    Z = np.atleast_2d(Z)
    u = -Z @ certificate.K
    if certificate.u_max is not None:
        u = np.clip(u, -certificate.u_max, certificate.u_max)
    f = np.array(paper_dynamics(params, Z[:, :4].T, u)).T
    if certificate.law is None:
        return f
    A, B = certificate.law[0], certificate.law[1]
    return np.hstack([f, Z[:, 4:] @ A.T + Z[:, :4] @ B.T])


#: The box of the volume measure: |phi| <= 1 rad, |phi_d| <= 20 rad/s, |theta| <= 90 deg,
#: |theta_d| <= 5 rad/s (the states a push or a hand gives the robot; the loop falls beyond
#: 90 deg of tilt).
VOLUME_BOX = (1.0, 20.0, math.pi / 2, 5.0)


@dataclass
class VolumeFraction:
    """How much of the simulated region of attraction (inside a box) a certificate covers.

    Attributes
    ----------
    fraction : float
        Of the Sobol samples of ``box`` that converge in simulation, the share inside the
        certified set (1: the certificate covers all the simulation shows).
    fraction_half : float
        The same from the first half of the samples (a Sobol prefix): the estimate has
        converged when the two agree and at least 10 certified samples stand behind it
        (``converged``).
    box : tuple of 4 float
        Half-widths of the box around the equilibrium, (phi [rad], phi_d [rad/s],
        theta [rad], theta_d [rad/s]).
    samples : int
        Sobol points (a power of two).
    converging : int
        How many converged in simulation (the simulated region's share of the box is
        ``converging / samples``).
    certified_converging, certified_diverging : int
        Converging samples inside the certified set; diverging ones inside it (a
        counterexample: must be 0).
    seconds : float
    """

    fraction: float
    fraction_half: float
    box: tuple
    samples: int
    converging: int
    certified_converging: int
    certified_diverging: int
    seconds: float = 0.0

    @classmethod
    def of(cls, converges: np.ndarray, inside: np.ndarray, box, seconds: float) -> "VolumeFraction":
        """From which samples (a Sobol sequence, in order) converged and which lie in the set."""
        def share(n: int) -> float:
            c = converges[:n]
            return float(np.sum(c & inside[:n]) / max(1, np.sum(c)))

        n = len(converges)
        return cls(share(n), share(n // 2), tuple(box), n, int(converges.sum()),
                   int(np.sum(converges & inside)), int(np.sum(~converges & inside)), seconds)

    @property
    def converged(self) -> bool:
        """The estimate from half the samples agrees within 0.05, with at least 10 certified
        samples behind it."""
        return abs(self.fraction - self.fraction_half) <= 0.05 and self.certified_converging >= 10

    def to_dict(self) -> dict:
        return {"fraction": self.fraction, "fraction_from_half_the_samples": self.fraction_half,
                "converged": self.converged, "box_half_widths": list(self.box),
                "samples": self.samples, "converging": self.converging,
                "certified_converging": self.certified_converging,
                "certified_diverging": self.certified_diverging, "seconds": self.seconds}


def simulated_volume_fraction(params: Params, certificate: RoaCertificate, samples: int = 512,
                              box=VOLUME_BOX, seed: int = 0) -> VolumeFraction:
    """The share of the simulated region of attraction in ``box`` that ``certificate`` covers,
    from a scrambled Sobol sample (``samples``, rounded up to a power of two) simulated with
    :class:`ClosedLoopSimulator`."""
    from scipy.stats import qmc

    from ...progress import bar

    start = time.perf_counter()
    m = max(2, math.ceil(math.log2(max(samples, 4))))
    box = tuple(float(b) for b in box)
    X = (2 * qmc.Sobol(4, scramble=True, seed=seed).random_base2(m) - 1) * np.array(box)
    sim = ClosedLoopSimulator(params, certificate.K, certificate.u_max, law=certificate.law)
    converges = np.array([sim.converges(x) for x in bar(X, desc="ROA volume: simulating",
                                                         unit="run")], dtype=bool)
    # a dynamic law starts at rest: the slice xc = 0 of the augmented set
    inside = certificate.contains(np.hstack([X, np.zeros((len(X), certificate.states - 4))]))
    return VolumeFraction.of(converges, inside, box, time.perf_counter() - start)


def plot_roa_slice(check: RoaCheck, ax) -> None:
    """The (theta, theta_d) slice at phi = phi_d = 0: certified set, simulated boundary, samples.

    Samples are drawn from the whole 4-D certified set and shown projected.
    """
    sc = check.scale
    c = check.certificate
    t = np.linspace(0, 2 * np.pi, 400)
    P2 = c.P[2:4, 2:4]  # the slice: phi = phi_d = 0 (and a dynamic law at rest)
    L = np.linalg.cholesky(P2 / c.rho)
    ell = np.linalg.solve(L.T, np.vstack([np.cos(t), np.sin(t)]))
    ax.fill(np.degrees(ell[0]), np.degrees(ell[1]), color="tab:green", alpha=0.25,
            label=f"certified, tilt {math.degrees(c.certified_tilt):.1f} deg")
    shadow = np.linalg.cholesky(np.linalg.inv(np.linalg.inv(c.P)[2:4, 2:4]) / c.rho)
    proj = np.linalg.solve(shadow.T, np.vstack([np.cos(t), np.sin(t)]))
    ax.plot(np.degrees(proj[0]), np.degrees(proj[1]), "--", color="tab:green", lw=1,
            label=f"certified set, projection of {c.states}-D")
    ang = np.concatenate([check.ray_angles, check.ray_angles + np.pi, check.ray_angles[:1]])
    rad = np.concatenate([check.ray_radii_simulated, check.ray_radii_simulated,
                          check.ray_radii_simulated[:1]])
    # the boundary is symmetric (odd closed loop): the rays' radii serve both halves
    th = rad * np.cos(ang) * sc[2]
    thd = rad * np.sin(ang) * sc[3]
    ax.plot(np.degrees(th), np.degrees(thd), "k.-", lw=1,
            label=f"simulated boundary, tilt {math.degrees(check.simulated_tilt):.1f} deg")
    ok = check.converged
    ax.plot(np.degrees(check.samples[ok, 2]), np.degrees(check.samples[ok, 3]), ".",
            color="tab:blue", ms=3, alpha=0.6, label=f"samples (projected), converged ({ok.sum()})")
    if (~ok).any():
        ax.plot(np.degrees(check.samples[~ok, 2]), np.degrees(check.samples[~ok, 3]), "rx",
                label=f"samples (projected), not converged ({(~ok).sum()})")
    ax.set_xlabel("theta [deg]")
    ax.set_ylabel("theta_d [deg/s]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="upper right")
