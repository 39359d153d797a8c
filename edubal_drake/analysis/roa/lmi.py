"""Shared pieces of the LMI region-of-attraction certificates (:mod:`.polytopic`,
:mod:`.sampled`): interval arithmetic, the exact decomposition of the tilt acceleration,
the level bisection and the solver's settings.

The tilt acceleration of the paper's model is its linearization plus one scalar, exactly:

    theta_dd = A[3] x + B[3] u + q,   q = c_theta theta + c_p phi_dd,
    c_theta = (g l m + r l m theta_d^2) sinc(theta) / D(cos theta) - A[3, 2],
    c_p = h(cos theta) - h(1),   h(c) = -r m (l c + r) / D(c),   phi_dd = (K u - phi_d) / t_EM,

(:func:`q_coefficients` encloses the two coefficients over boxes of (theta, theta_d)).
"""

from __future__ import annotations

import math

import numpy as np

from ...params import Params

__all__ = ["Interval", "q_coefficients", "tilt_acceleration_jacobian", "linearization",
           "largest_level", "MULTIPLIER_BOUND",
           "solve", "symmetric", "negative_definite", "sector_inclusion", "sector_multipliers",
           "sector_solution"]


_INT64_MIN = np.iinfo(np.int64).min


def next_down(x) -> np.ndarray:
    """``np.nextafter(x, -inf)`` of x as float64, bit for bit, by the float's integer view (a
    quarter of nextafter's time: this is the interval arithmetic's hot path); non-finite x by
    nextafter; an array (0-d for a scalar)."""
    x = np.asarray(x, dtype=float)
    if not np.all(np.isfinite(x)):
        return np.nextafter(x, -np.inf)
    b = np.atleast_1d(x).view(np.int64)
    d = b - 1  # a positive float's magnitude one ulp down
    d += (b < 0) * 2  # a negative one's one ulp up (its sign bit makes its view negative)
    d[b == 0] = _INT64_MIN + 1  # +0: the smallest negative subnormal (-0 is b < 0: the same)
    return d.view(np.float64).reshape(x.shape)


def next_up(x) -> np.ndarray:
    """``np.nextafter(x, inf)``, bit for bit (see :func:`next_down`)."""
    x = np.asarray(x, dtype=float)
    if not np.all(np.isfinite(x)):
        return np.nextafter(x, np.inf)
    b = np.atleast_1d(x).view(np.int64)
    u = b + 1
    u -= (b < 0) * 2
    u[b == _INT64_MIN] = 1  # -0: the smallest positive subnormal
    return u.view(np.float64).reshape(x.shape)


class Interval:
    """Intervals [lo, hi] (numpy arrays), every operation rounded outwards by one ulp."""

    __slots__ = ("lo", "hi")

    def __init__(self, lo, hi=None):
        self.lo = np.asarray(lo, dtype=float)
        self.hi = self.lo if hi is None else np.asarray(hi, dtype=float)

    @staticmethod
    def _out(lo, hi) -> "Interval":
        return Interval(next_down(lo), next_up(hi))

    def __add__(self, o):
        o = o if isinstance(o, Interval) else Interval(o)
        return Interval._out(self.lo + o.lo, self.hi + o.hi)

    __radd__ = __add__

    def __neg__(self):
        return Interval(-self.hi, -self.lo)

    def __sub__(self, o):
        return self + (-(o if isinstance(o, Interval) else Interval(o)))

    def __rsub__(self, o):
        return (-self) + o

    def __mul__(self, o):
        o = o if isinstance(o, Interval) else Interval(o)
        p1, p2, p3, p4 = self.lo * o.lo, self.lo * o.hi, self.hi * o.lo, self.hi * o.hi
        return Interval._out(np.minimum(np.minimum(p1, p2), np.minimum(p3, p4)),
                             np.maximum(np.maximum(p1, p2), np.maximum(p3, p4)))

    __rmul__ = __mul__

    def square(self) -> "Interval":
        lo2, hi2 = self.lo**2, self.hi**2
        lo = np.where((self.lo <= 0) & (self.hi >= 0), 0.0, np.minimum(lo2, hi2))
        return Interval._out(lo, np.maximum(lo2, hi2))

    def reciprocal(self) -> "Interval":
        if np.any(self.lo <= 0):
            raise ArithmeticError("interval division by an interval that reaches 0")
        return Interval._out(1.0 / self.hi, 1.0 / self.lo)

    def __truediv__(self, o):
        return self * (o if isinstance(o, Interval) else Interval(o)).reciprocal()

    def magnitude(self) -> np.ndarray:
        """max |x| over the interval."""
        return np.maximum(np.abs(self.lo), np.abs(self.hi))


def _sin_cos(theta: Interval) -> tuple[Interval, Interval]:
    """Enclosures of sin and cos over theta within [-pi/2, pi/2] (sin increasing, cos concave
    with its maximum at 0); widened by 4e-16 for the libm's rounding."""
    lo, hi = theta.lo, theta.hi
    if np.any(lo < -math.pi / 2) or np.any(hi > math.pi / 2):
        raise ArithmeticError("tilt interval beyond 90 deg")
    w = 4e-16
    s = Interval(np.sin(lo) - w, np.sin(hi) + w)
    c_hi = np.where((lo <= 0) & (hi >= 0), 1.0, np.maximum(np.cos(lo), np.cos(hi))) + w
    c_lo = np.minimum(np.cos(lo), np.cos(hi)) - w
    return s, Interval(c_lo, np.minimum(c_hi, 1.0))


def tilt_acceleration_jacobian(params: Params, phi_d: Interval, theta: Interval,
                               theta_d: Interval, a: Interval):
    """Enclosures of d theta_dd / d(phi, phi_d, theta, theta_d, a) over boxes (the model of
    ``analysis.models.nonlinear``: theta_dd = N / D, phi_dd = (K a - phi_d) / t_em)."""
    rp, sp = params.robot, params.servo
    m, r, l, g = rp.m, rp.r, rp.l, rp.g
    s, c = _sin_cos(theta)
    phi_dd = (sp.K * a - phi_d) * (1.0 / sp.t_em)
    lc_r = l * c + r
    td2 = theta_d.square()
    N = g * l * m * s + r * l * m * td2 * s - r * m * lc_r * phi_dd
    D = m * (2 * l**2 + 2 * r * l * c + r**2)
    inv_D = D.reciprocal()
    dN_dtheta = g * l * m * c + r * l * m * td2 * c + r * m * l * s * phi_dd
    dD_dtheta = (-2.0 * m * r * l) * s
    d_theta = dN_dtheta * inv_D - N * dD_dtheta * inv_D.square()
    d_theta_d = (2.0 * r * l * m) * theta_d * s * inv_D
    d_phi_d = (r * m / sp.t_em) * lc_r * inv_D
    d_a = (-r * m * sp.K / sp.t_em) * lc_r * inv_D
    zero = Interval(np.zeros_like(theta.lo))
    return [zero, d_phi_d, d_theta, d_theta_d, d_a]


def _sinc(theta: Interval) -> Interval:
    """sin(theta) / theta over intervals within [-pi/2, pi/2] (even, decreasing in |theta|)."""
    lo, hi = theta.lo, theta.hi
    far = np.maximum(np.abs(lo), np.abs(hi))
    near = np.where((lo <= 0) & (hi >= 0), 0.0, np.minimum(np.abs(lo), np.abs(hi)))

    def sinc(t):
        safe = np.maximum(t, 1e-300)
        return np.where(t > 1e-4, np.sin(safe) / safe, 1 - t * t / 6)

    w = 1e-15
    return Interval(sinc(far) - w, np.minimum(sinc(near) + w, 1.0))


def q_coefficients(params: Params, A: np.ndarray, theta: Interval, theta_d: Interval):
    """Enclosures of (c_theta, c_p) with q = c_theta theta + c_p phi_dd exactly, over boxes.

    theta_dd = [g l m s + r l m theta_d^2 s] / D + h(c) phi_dd with h(c) = -r m (l c + r) / D:
    c_theta = (g l m + r l m theta_d^2) sinc(theta) / D - A[3, 2] and c_p = h(c) - h(1). The
    first is the weakening gravity and the centrifugal term, the second vanishes with
    1 - cos(theta); no mean-value theorem, so no product of two box extremes.
    """
    rp = params.robot
    m, r, l, g = rp.m, rp.r, rp.l, rp.g
    _, c = _sin_cos(theta)
    inv_D = (m * (2 * l**2 + 2 * r * l * c + r**2)).reciprocal()
    c_theta = (g * l * m + (r * l * m) * theta_d.square()) * _sinc(theta) * inv_D - float(A[3, 2])
    h1 = -r * m * (l + r) / (m * (2 * l**2 + 2 * r * l + r**2))
    c_p = (-r * m) * (l * c + r) * inv_D - h1
    return c_theta, c_p


def linearization(params: Params) -> tuple[np.ndarray, np.ndarray]:
    """(A, B) of the model at the upright equilibrium, from the same derivatives the bounds
    use (so the remainder g has zero gradient there)."""
    sp = params.servo
    point = Interval(np.zeros(1))
    row = [float(d.lo[0] + d.hi[0]) / 2 for d in
           tilt_acceleration_jacobian(params, point, point, point, point)]
    A = np.zeros((4, 4))
    A[0, 1] = 1.0
    A[1, 1] = -1.0 / sp.t_em
    A[2, 3] = 1.0
    A[3, :] = row[:4]
    B = np.array([[0.0], [sp.K / sp.t_em], [0.0], [row[4]]])
    return A, B


#: Bounds on the multipliers and the sector row: unbounded ones drift to huge values on the
#: margins of feasibility, and Clarabel's PSD cone can then fail (a panic that aborts the
#: process; callers that must survive it run the certificate in a child process).
MULTIPLIER_BOUND = 1e6


def solve(prog, checked_afterwards: bool = False):
    """Clarabel through Drake (its INFO lines muted).

    ``checked_afterwards``: for programs whose answer is a search heuristic checked in
    floating point afterwards (the sampled-data box programs), looser settings: duality gaps
    of 1e-6 (absolute and relative) instead of 1e-8; when its step stalls, an "almost
    solved" answer within gaps of 1e-2 and a feasibility of 1e-5 (Drake reports it as
    solved); no chordal decomposition. On the sampled-data certificate of the paper LQR they
    halved the time and moved the certified tilt by 2e-4 (relative).
    """
    from .continuous import _solve

    if not checked_afterwards:
        return _solve(prog)
    from pydrake.solvers import ClarabelSolver, SolverOptions

    options = SolverOptions()
    settings = {"tol_gap_abs": 1e-6, "tol_gap_rel": 1e-6, "reduced_tol_gap_abs": 1e-2,
                "reduced_tol_gap_rel": 1e-2, "reduced_tol_feas": 1e-5,
                "chordal_decomposition_enable": False}
    for key, value in settings.items():
        options.SetOption(ClarabelSolver.id(), key, value)
    return _solve(prog, options)


def negative_definite(X) -> bool:
    """Whether the symmetric matrix X is negative definite beyond the rounding of its
    eigenvalues (largest eigenvalue below -1e-13 times its largest entry: a few hundred
    times the error of a symmetric eigensolver)."""
    X = symmetric(X)
    return bool(np.max(np.linalg.eigvalsh(X)) < -1e-13 * max(1.0, float(np.max(np.abs(X)))))


def symmetric(X):
    """The symmetric part of X, as floats."""
    X = np.asarray(X, dtype=float)
    return 0.5 * (X + X.T)


def largest_level(feasible, hi: float, steps: int, known=None, shrink: float = 8.0,
                  lowest: float = 1e-8, first_growth: float = 4.0):
    """Geometric bisection for the largest level rho with ``feasible(rho)`` not None.

    ``known`` = (rho, result) already feasible: the search tries 4 rho, growing by 4x until
    infeasible, then bisects ``steps`` times. Else a feasible start is sought from ``hi``
    down by factors of ``shrink`` to ``lowest * hi``, and the growth starts at
    ``first_growth`` times it. Returns (rho, result, calls); rho = 0 and result None when
    nothing was feasible.
    """
    calls = 0
    if known is None:
        lo, found, r = 0.0, None, hi
        while r > hi * lowest:
            got = feasible(r)
            calls += 1
            if got is not None:
                lo, found = r, got
                break
            r /= shrink
        if found is None:
            return 0.0, None, calls
        up = lo * first_growth
    else:
        (lo, found), up = known, known[0] * 4
    while True:
        got = feasible(up)
        calls += 1
        if got is None:
            break
        lo, found, up = up, got, up * 4
    for _ in range(steps):
        mid = math.sqrt(lo * up)
        got = feasible(mid)
        calls += 1
        if got is None:
            up = mid
        else:
            lo, found = mid, got
    return lo, found, calls


def sector_inclusion(H, u_max: float, P, t, G, rho: float):
    """[[t u^2 / rho, (t H - G)], [., t P]] >= 0: the set where the generalized sector
    condition holds, |(H - G / t) z| <= u_max, contains {z' P z <= rho} (Schur complement).
    G is t times the sector row; numpy or symbolic entries."""
    a = t * np.asarray(H) - G
    return np.block([[np.array([[t * u_max**2 / rho]]), a.reshape(1, -1)],
                     [a.reshape(-1, 1), t * P]])


def sector_multipliers(prog, H, u_max, P, rho: float):
    """The saturation's multipliers (t, G) as bounded decision variables of ``prog`` with
    their set inclusion; (0, zeros) and nothing added without saturation."""
    n = len(H)
    if u_max is None:
        return 0.0, np.zeros(n)
    t = prog.NewContinuousVariables(1, "t")[0]
    G = prog.NewContinuousVariables(n, "G")
    prog.AddBoundingBoxConstraint(1e-6, MULTIPLIER_BOUND, t)
    prog.AddBoundingBoxConstraint(-MULTIPLIER_BOUND, MULTIPLIER_BOUND, G)
    with np.errstate(invalid="ignore"):
        prog.AddPositiveSemidefiniteConstraint(sector_inclusion(H, u_max, P, t, G, rho))
    return t, G


def sector_solution(res, t, G, H, u_max, P, rho: float):
    """The solved (t, G), or None when their set inclusion fails in floating point."""
    if u_max is None:
        return 0.0, np.zeros(len(H))
    tv, Gv = float(res.GetSolution(t)), res.GetSolution(G)
    inclusion = symmetric(sector_inclusion(H, u_max, P, tv, Gv, rho))
    return (tv, Gv) if np.min(np.linalg.eigvalsh(inclusion)) >= 0 else None
