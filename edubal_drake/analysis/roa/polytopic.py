"""Region of attraction of the continuous loop by a polytopic LMI: exact, small and fast.

The same claim as the sums-of-squares certificate (:mod:`.continuous`): a quadratic
V(z) = z' P z and a level rho with V_dot(z) <= -eps |z / scale|^2 on {V <= rho} for the
paper's nonlinear model under u = sat(-K z) (and a dynamic law's states, continuous). The
proof is different:

* The model is its linearization plus one scalar, written exactly (no Taylor truncation, no
  mean-value theorem): theta_dd = A[3] x + B[3] u + q with

      q = c_theta theta + c_p phi_dd,
      c_theta = (g l m + r l m theta_d^2) sinc(theta) / D(cos theta) - A[3, 2],
      c_p = h(cos theta) - h(1),   h(c) = -r m (l c + r) / D(c),

  (``sampled.q_coefficients``). Over the box of (theta, theta_d) that contains the set,
  interval arithmetic with outward rounding encloses (c_theta, c_p) in a rectangle. At every
  state the field is the linear one of some (c_theta, c_p) in it, and V_dot is linear in
  (c_theta, c_p) for a fixed state, so V_dot <= -eps |z|^2 at the rectangle's four corners is
  enough.
* The saturation by the generalized sector condition: psi = v - sat(v), v = -K z, satisfies
  psi (psi - G z) <= 0 wherever |(-K - G) z| <= u_max, for a free row G; the set must lie
  there (a Schur complement).
* Each corner is one linear matrix inequality in the multipliers (S-procedure); after every
  solve the matrices are checked again by their eigenvalues in floating point, so the
  solver's tolerance never does the proving.

The level is the largest (bisection) for which the box of its own set makes the corners hold;
then V's shape is improved (the largest box, scaled by up to 1.5, in which some shape holds
with the saturation multiplier fixed; V at a unit tilt minimized), and again.
"""

from __future__ import annotations

import math
import time

import numpy as np

from ...params import Params
from .continuous import (
    DEFAULT_SCALE,
    RoaCertificate,
    linear_closed_loop,
    wheel_speed_limit,
)
from .lmi import (
    MULTIPLIER_BOUND,
    Interval,
    largest_level,
    linearization,
    negative_definite,
    q_coefficients,
    sector_inclusion,
    sector_multipliers,
    sector_solution,
    solve,
    symmetric,
)

__all__ = ["certify_roa_polytopic", "certify_roa_box", "coefficient_corners"]


def coefficient_corners(params: Params, A: np.ndarray, theta_max: float, theta_d_max: float,
                        cells=(64, 24)) -> np.ndarray | None:
    """The corners (c_theta, c_p) of the rectangle enclosing the coefficients of q over
    |theta| <= theta_max, |theta_d| <= theta_d_max (interval arithmetic over a grid); None
    beyond 90 deg of tilt."""
    if not theta_max < math.pi / 2:
        return None
    t = np.linspace(-theta_max, theta_max, cells[0] + 1)
    w = np.linspace(-theta_d_max, theta_d_max, cells[1] + 1)
    T0, W0 = np.meshgrid(t[:-1], w[:-1], indexing="ij")
    T1, W1 = np.meshgrid(t[1:], w[1:], indexing="ij")
    c_theta, c_p = q_coefficients(params, A, Interval(T0.ravel(), T1.ravel()),
                                   Interval(W0.ravel(), W1.ravel()))
    return np.array([(ct, cp) for ct in (c_theta.lo.min(), c_theta.hi.max())
                     for cp in (c_p.lo.min(), c_p.hi.max())])


class _Loop:
    """z_dot = (A_z + E (c_theta e_theta + c_p p_z)) z + (B_z + E c_p p_a) a, a = v - psi,
    v = -K z; in scaled coordinates."""

    def __init__(self, params: Params, K: np.ndarray, law, u_max, scale):
        A, B = linearization(params)
        sp = params.servo
        if law is None:
            n = 4
            Az, Bz = A, B[:, 0]
        else:
            Ac, Bc, Cc, Dc = law
            k = Ac.shape[0]
            n = 4 + k
            Az = np.block([[A, np.zeros((4, k))], [Bc, Ac]])  # the law's states; u enters below
            Bz = np.concatenate([B[:, 0], np.zeros(k)])
        self.n, self.u_max = n, u_max
        S, Si = np.diag(scale), np.diag(1 / scale)
        self.scale = scale
        E = np.zeros(n)
        E[3] = 1.0
        e_theta = np.zeros(n)
        e_theta[2] = 1.0
        e_phid = np.zeros(n)
        e_phid[1] = 1.0
        v = -np.asarray(K, dtype=float)  # v = -K z (z = (x, law states))
        self.A_lin = A
        self._parts = (Az, Bz, E, e_theta, e_phid, v, sp.K / sp.t_em, 1.0 / sp.t_em, S, Si)
        self.H = v @ S  # v in scaled coordinates

    def corner(self, c_theta: float, c_p: float) -> tuple[np.ndarray, np.ndarray]:
        """(M, N) at a corner: z~_dot = M z~ + N psi."""
        Az, Bz, E, e_theta, e_phid, v, ka, kd, S, Si = self._parts
        # phi_dd = (K a - phi_d) / t_em, a = v z - psi
        row = c_theta * e_theta + c_p * (ka * v - kd * e_phid)
        M = Az + np.outer(Bz, v) + np.outer(E, row)
        N = -(Bz + E * c_p * ka)
        return Si @ M @ S, Si @ N


def _decrease(loop: _Loop, P, t, G, corner, eps):
    """The matrix of V_dot + eps |z~|^2 + psi G z~ - t psi^2 in (z~, psi) (<= 0 wanted; G is
    t times the sector row)."""
    M, N = loop.corner(*corner)
    n = loop.n
    top = M.T @ P + P @ M + eps * np.eye(n)
    if loop.u_max is None:
        return top
    side = (P @ N).reshape(-1, 1) + 0.5 * np.asarray(G).reshape(-1, 1)
    return np.block([[top, side], [side.T, np.array([[-t]])]])


def _box(P: np.ndarray, rho: float, scale: np.ndarray) -> np.ndarray:
    return np.sqrt(rho * np.diag(np.linalg.inv(P))) * scale


def _feasible(loop: _Loop, params: Params, P: np.ndarray, rho: float, eps: float):
    """(t, G) certifying level rho of V = z~' P z~, or None."""
    from pydrake.solvers import MathematicalProgram

    box = _box(P, rho, loop.scale)
    corners = coefficient_corners(params, loop.A_lin, box[2], box[3])
    if corners is None:
        return None
    n = loop.n
    if loop.u_max is None:  # nothing to choose: the corners' matrices themselves
        ok = all(negative_definite(_decrease(loop, P, 0.0, None, c, eps)) for c in corners)
        return (0.0, np.zeros(n)) if ok else None
    prog = MathematicalProgram()
    t, G = sector_multipliers(prog, loop.H, loop.u_max, P, rho)
    with np.errstate(invalid="ignore"):
        for c in corners:  # slack eps in every direction: for the check below
            prog.AddPositiveSemidefiniteConstraint(-_decrease(loop, P, t, G, c, eps)
                                                   - eps * np.eye(n + 1))
    res = solve(prog)
    if not res.is_success():
        return None
    # a posteriori in floating point (else the solver's tolerance did the proving)
    solved = sector_solution(res, t, G, loop.H, loop.u_max, P, rho)
    if solved is None or not all(negative_definite(_decrease(loop, P, *solved, c, eps))
                                 for c in corners):
        return None
    return solved


def _shape(loop: _Loop, params: Params, P_now, rho, t_fixed, eps, box):
    """With t fixed: P minimizing V at a unit tilt, {V <= rho} inside ``box`` (theta,
    theta_d), the corners of that box holding; None if none."""
    from pydrake.solvers import MathematicalProgram

    corners = coefficient_corners(params, loop.A_lin, box[2], box[3])
    if corners is None:
        return None
    n = loop.n
    prog = MathematicalProgram()
    P = prog.NewSymmetricContinuousVariables(n, "P")
    G = prog.NewContinuousVariables(n, "G") if loop.u_max is not None else np.zeros(n)
    if loop.u_max is not None:
        prog.AddBoundingBoxConstraint(-MULTIPLIER_BOUND, MULTIPLIER_BOUND, G)
    m = n + (1 if loop.u_max is not None else 0)
    with np.errstate(invalid="ignore"):
        prog.AddPositiveSemidefiniteConstraint(
            P - 1e-3 * np.min(np.linalg.eigvalsh(P_now)) * np.eye(n))
        for k in (2, 3):
            e = np.eye(n)[k]
            prog.AddPositiveSemidefiniteConstraint(np.block(
                [[np.array([[(box[k] / loop.scale[k]) ** 2 / rho]]), e.reshape(1, -1)],
                 [e.reshape(-1, 1), P]]))
        if loop.u_max is not None:
            prog.AddPositiveSemidefiniteConstraint(
                sector_inclusion(loop.H, loop.u_max, P, t_fixed, G, rho))
        for c in corners:
            prog.AddPositiveSemidefiniteConstraint(-_decrease(loop, P, t_fixed, G, c, eps)
                                                   - eps * np.eye(m))
    prog.AddLinearCost(P[2, 2])
    res = solve(prog)
    if not res.is_success():
        return None
    P = symmetric(res.GetSolution(P))
    return P if np.all(np.isfinite(P)) else None


def certify_roa_polytopic(params: Params, K: np.ndarray | None, saturation: bool = True,
                          scale=DEFAULT_SCALE, iterations: int = 20, bisection_steps: int = 6,
                          largest_box: float = 1.5, law: tuple | None = None,
                          patience: int = 4) -> RoaCertificate:
    """Certify a region of attraction of the continuous nonlinear loop (module docstring).

    Parameters are those of :func:`.continuous.certify_roa`; ``largest_box`` bounds how much the box
    may grow in one shape improvement, ``patience`` how many alternations without a gain of
    1 % end the search. Returns a :class:`.continuous.RoaCertificate` (its checks, falsification and
    volume measure apply unchanged); ``solves`` counts the SDPs.
    """
    from .continuous import _initial_lyapunov

    start = time.perf_counter()
    u_max = wheel_speed_limit(params) if saturation else None
    K, law, Acl, sc, decay = linear_closed_loop(params, K, law, scale)
    alpha = 0.2 * decay
    P = _initial_lyapunov(np.diag(1 / sc) @ Acl @ np.diag(sc), alpha)
    loop = _Loop(params, K, law, u_max, sc)
    # the decrease margin: a hundredth of the linear loop's decay
    eps = 1e-2 * alpha * float(np.min(np.linalg.eigvalsh(P)))
    solves, history, best = 1, [], None
    known = None
    for _ in range(iterations):
        # the level: geometric bisection, from a level known to hold when there is one
        rho, mult, k = largest_level(lambda r: _feasible(loop, params, P, r, eps), 1.0,
                                     bisection_steps, known, lowest=1e-10)
        solves += k
        if mult is None:
            break
        tilt = sc[2] * math.sqrt(rho / P[2, 2])
        history.append(tilt)
        if best is None or tilt > best[2]:
            best = (P.copy(), rho, tilt)
        if len(history) > patience and max(history[-patience:]) < max(history[:-patience]) * 1.01:
            break
        # the shape: the largest box (bisection on its scale) in which some shape holds
        box = _box(P, rho, sc)
        P_new, lo_s, hi_s = None, 1.0, largest_box
        for s in [hi_s] + [None] * 4:
            s = s if s is not None else math.sqrt(lo_s * hi_s)
            scaled = box * s
            scaled[2] = min(scaled[2], math.pi / 2 * 0.999)
            got = _shape(loop, params, P, rho, mult[0], eps, scaled)
            solves += 1
            if got is not None:
                P_new, lo_s = got, s
                if s == largest_box:
                    break
            else:
                hi_s = s
        if P_new is None:
            break
        again = _feasible(loop, params, P_new, rho, eps)
        solves += 1
        if again is None:
            break
        P, known = P_new, (rho, again)
    if best is None:
        raise RuntimeError("no certified level: the LMI is infeasible even near the origin")
    P, rho, _ = best
    P_phys = np.diag(1 / sc) @ P @ np.diag(1 / sc)
    return RoaCertificate(P=P_phys, rho=rho, K=K, u_max=u_max,
                          certified_tilt=math.sqrt(rho / P_phys[2, 2]), tilt_history=history,
                          solves=solves, seconds=time.perf_counter() - start, law=law,
                          margin=eps)


# ------------------------------------------------------------------ the optimum per box
def _box_optimum(loop: _Loop, params: Params, box, rate: float, slack: float = 1e-7):
    """The largest certified tilt whose set lies in ``box`` = (theta_max, theta_d_max)
    [rad, rad/s]: for a fixed box the rectangle of (c_theta, c_p) is fixed, and in W = P^-1
    (level 1), Z = g W (the sector row g) and s = 1 / t every condition is linear
    (the congruence diag(W, s) of the decrease matrix; Tarbouriech et al., Stability and
    Stabilization of Linear Systems with Saturating Actuators, 2011, ch. 3): one SDP,
    minimizing e_theta' W^-1 e_theta. Returns (tilt [rad], P, rho, t, G, margin) checked
    in floating point (P, t, G in the form of :func:`_decrease`, margin its eps), or None."""
    from pydrake.solvers import MathematicalProgram

    corners = coefficient_corners(params, loop.A_lin, box[0], box[1])
    if corners is None:
        return None
    n, sc, sat = loop.n, loop.scale, loop.u_max is not None
    prog = MathematicalProgram()
    W = prog.NewSymmetricContinuousVariables(n, "W")
    sigma = prog.NewContinuousVariables(1, "sigma")[0]
    e = np.eye(n)
    with np.errstate(invalid="ignore"):  # numpy flags object (symbolic) arithmetic spuriously
        prog.AddPositiveSemidefiniteConstraint(W - 1e-9 * e)
        for k, b in ((2, box[0]), (3, box[1])):  # the set {z~' W^-1 z~ <= 1} inside the box
            prog.AddLinearConstraint(W[k, k] <= (b / sc[k]) ** 2)
        prog.AddPositiveSemidefiniteConstraint(np.block(
            [[np.array([[sigma]]), e[2].reshape(1, -1)], [e[2].reshape(-1, 1), W]]))
        if sat:
            Z = prog.NewContinuousVariables(n, "Z")
            s = prog.NewContinuousVariables(1, "s")[0]
            prog.AddBoundingBoxConstraint(1.0 / MULTIPLIER_BOUND, MULTIPLIER_BOUND, s)
            prog.AddBoundingBoxConstraint(-MULTIPLIER_BOUND, MULTIPLIER_BOUND, Z)
            a = loop.H @ W - Z
            prog.AddPositiveSemidefiniteConstraint(np.block(
                [[np.array([[loop.u_max ** 2]]), a.reshape(1, -1)], [a.reshape(-1, 1), W]]))
        for c in corners:
            M, N = loop.corner(*c)
            top = W @ M.T + M @ W + rate * W
            if sat:
                side = (N * s + 0.5 * Z).reshape(-1, 1)
                mat = np.block([[top, side], [side.T, np.array([[-s]])]])
            else:
                mat = top
            prog.AddPositiveSemidefiniteConstraint(-mat - slack * np.eye(mat.shape[0]))
    prog.AddLinearCost(sigma)
    res = solve(prog)
    if not res.is_success():
        return None
    Wv = symmetric(res.GetSolution(W))
    if not np.all(np.isfinite(Wv)) or np.min(np.linalg.eigvalsh(Wv)) <= 0:
        return None
    P = symmetric(np.linalg.inv(Wv))
    # the level: 1, or less where rounding put the set a hair outside the box; the extent of
    # the P certified (its own inverse), not the solver's W
    extent = np.sqrt(np.diag(np.linalg.inv(P))[2:4]) * sc[2:4]
    rho = min(1.0, float(np.min((np.asarray(box) / extent) ** 2))) * (1 - 1e-9)
    if sat:
        t = 1.0 / float(res.GetSolution(s))
        G = t * (res.GetSolution(Z) @ P)  # t times the sector row g = Z W^-1
        inclusion = symmetric(sector_inclusion(loop.H, loop.u_max, P, t, G, rho))
        if np.min(np.linalg.eigvalsh(inclusion)) < 0:
            return None
    else:
        t, G = 0.0, np.zeros(n)
    # the decrease margin of the check: V_dot <= -rate V >= -rate lambda_min(P) |z~|^2, half
    margin = 0.5 * rate * float(np.min(np.linalg.eigvalsh(P)))
    if not all(negative_definite(_decrease(loop, P, t, G, c, margin)) for c in corners):
        return None
    return sc[2] * math.sqrt(rho / P[2, 2]), P, rho, t, G, margin


def certify_roa_box(params: Params, K: np.ndarray | None, saturation: bool = True,
                    scale=DEFAULT_SCALE, law: tuple | None = None, rate: float | None = None,
                    grid: tuple = (12, 5), refine: int = 40) -> RoaCertificate:
    """Certify a region of attraction of the continuous nonlinear loop as the optimum over
    boxes of a convex program: for each box of (theta, theta_d) the largest certified tilt
    is one SDP (:func:`_box_optimum`); the box is searched on a fixed grid (``grid``: tilts up
    to 88 deg x ratios theta_d / theta) and refined by Nelder-Mead (``refine`` evaluations,
    fixed tolerances). The result is the loop's, not a search path's: the SDP's optimum moves
    continuously with the loop, and nothing depends on which feasibility test a bisection met
    first (:func:`certify_roa_polytopic`'s alternation moves by 8 % under a 1e-9 change of the
    gains).

    ``rate``: V_dot <= -rate V on the set [1/s], default a fiftieth of the linear loop's
    slowest decay. The claim and its checks are :func:`certify_roa_polytopic`'s.
    """
    from scipy.optimize import minimize

    start = time.perf_counter()
    u_max = wheel_speed_limit(params) if saturation else None
    K, law, Acl, sc, decay = linear_closed_loop(params, K, law, scale)
    rate = 0.02 * decay if rate is None else float(rate)
    loop = _Loop(params, K, law, u_max, sc)
    solves, best, history = 0, None, []

    def evaluate(theta_max: float, ratio: float):
        nonlocal solves, best
        theta_max = min(theta_max, math.radians(88.0))
        got = _box_optimum(loop, params, (theta_max, ratio * theta_max), rate)
        solves += 1
        if got is not None and (best is None or got[0] > best[0]):
            best = got
            history.append(got[0])
        return got[0] if got is not None else 0.0

    tilts = np.radians(np.linspace(88.0 / grid[0], 88.0, grid[0]))
    ratios = np.geomspace(0.5, 20.0, grid[1])
    values = np.array([[evaluate(th, r) for r in ratios] for th in tilts])
    if best is not None and refine > 0:
        i, j = np.unravel_index(np.argmax(values), values.shape)
        x0 = np.array([math.log(tilts[i]), math.log(ratios[j])])
        simplex = np.array([x0, x0 + [0.15, 0.0], x0 + [0.0, 0.3]])
        minimize(lambda x: -evaluate(math.exp(x[0]), math.exp(x[1])), x0, method="Nelder-Mead",
                 options={"initial_simplex": simplex, "maxfev": refine, "xatol": 1e-3,
                          "fatol": 1e-5})
    if best is None:
        raise RuntimeError("no certified level: the LMI is infeasible even near the origin")
    tilt, P, rho, _, _, margin = best
    P_phys = np.diag(1 / sc) @ P @ np.diag(1 / sc)
    return RoaCertificate(P=P_phys, rho=rho, K=K, u_max=u_max,
                          certified_tilt=math.sqrt(rho / P_phys[2, 2]), tilt_history=history,
                          solves=solves, seconds=time.perf_counter() - start, law=law,
                          margin=margin)
