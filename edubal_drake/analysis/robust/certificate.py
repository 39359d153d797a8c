"""Robust stability margin over a parameter box, with a certified lower and an attained upper bound.

A *parametric family* (:class:`ParametricFamily`) maps a point ``p`` of a box of parameters
(centre ``c``, half widths ``w``) to a matrix: the closed-loop state matrix (continuous
family: stable when Hurwitz) or frame map (discrete family: stable when Schur). The
*robust stability margin* is the largest ``k`` such that every point of the scaled box
``|p_i - c_i| <= k w_i`` gives a stable loop (``k >= 1``: the whole box is stable), the
quantity MATLAB's ``robstab`` reports for real parameters.

* **Upper bound** (:func:`destabilizing_point`): a point of the box scaled by ``k_upper``
  whose loop is unstable, found on rays from the centre (to every corner, along every axis,
  random directions), each ray's first crossing located by bisection, and its critical mode
  (frequency, growth rate). The point is checked again in floating point.
* **Lower bound** (:func:`certify_box`): branch and bound. On each sub-box the family is
  written in its mean-value form ``F(p) = F(c) + sum_i d_i J_i(xi)`` (:meth:`centred`: the
  centre's matrix and interval enclosures of the partial derivatives over the sub-box), split
  into an affine part and a second-order interval remainder. The sub-box is certified when one
  quadratic Lyapunov function ``V = x^T X^T P X x`` decreases at every vertex of the affine
  part with the remainder subtracted (:func:`_vertex_test`: ``Z^T P Z - A^T P A`` is concave
  in the offsets, so the vertices suffice), proved by
  :func:`~.interval.certainly_positive_definite`. ``P`` is the one the parent tried, the
  Lyapunov equation's solution at the centre or a small vertex SDP's, in balanced or
  balanced-Schur coordinates ``W`` (``X = W^-1`` in floating point; the congruence with ``W``
  keeps definiteness). Sub-boxes that fail are halved along their widest side; the search
  gives up after ``max_boxes`` or at a deadline.
* **Lower bound by zero exclusion** (:mod:`.zero_exclusion`): no point of the box has an
  eigenvalue on the stability boundary and the centre is stable, proved by interval Gaussian
  elimination of ``z I - F`` in the centre loop's modal coordinates over cells of the box and
  of the boundary. It needs no Lyapunov decrease margin, which slow, nearly defective modes
  (EduBal's wheel-position mode) make tiny; it loses on loops that are defective at the
  centre (Jordan blocks), where the Lyapunov test is the better one.
  :func:`robust_stability_margin` searches ``k`` between the two bounds, each attempt trying
  zero exclusion and then the Lyapunov test (``method="both"``, the default) or one of them.

What is proved and what is floating point: the enclosures and the definiteness tests are
rigorous for the family as defined (its matrices' constant entries are floats taken as
exact). The upper bound's point is found and checked in floating point (an eigenvalue
computation), as ``robstab``'s is.
"""

from __future__ import annotations

import itertools
import math
import time
from dataclasses import dataclass, field
from typing import Callable, Protocol

import numpy as np

from .box import BoxCertificate
from .box import measure as _measure
from .interval import IntervalMatrix, certainly_positive_definite
from .interval import times_symmetric as _times_delta

__all__ = ["ParametricFamily", "AffineFamily", "FormulaFamily", "stability_measure", "critical_mode",
           "destabilizing_point", "certify_box", "robust_stability_margin",
           "RobustStabilityMargin", "BoxCertificate", "DestabilizingPoint"]


class ParametricFamily(Protocol):
    """A family of closed-loop matrices over a parameter box."""

    keys: tuple[str, ...]
    centre: np.ndarray       # (n,)
    half_width: np.ndarray   # (n,), > 0
    discrete: bool           # Schur (frame maps) or Hurwitz (state matrices)
    period: float            # frame period [s] of a discrete family (for mode frequencies)
    max_scale: float         # the largest k for which the scaled box is physical

    def matrices(self, points: np.ndarray) -> np.ndarray:
        """Closed-loop matrices (N, s, s) at parameter points (N, n), in floating point."""

    def enclosure(self, lo: np.ndarray, hi: np.ndarray) -> IntervalMatrix:
        """Interval matrices (N, s, s) holding the family's matrix at every point of each box."""

    def centred(self, lo: np.ndarray, hi: np.ndarray) -> tuple:
        """(the matrix at each box centre fl((lo + hi) / 2), (N, s, s); enclosures of its K
        partial derivatives over each box, (K, N, s, s)): the mean-value form."""


@dataclass
class AffineFamily:
    """``M(p) = M0 + sum_i p_i M_i`` over a box: the textbook form of real parametric uncertainty.

    Parameters
    ----------
    M0 : array (s, s)
    Ms : list of arrays (s, s), one per parameter
    centre, half_width : arrays (n,)
    discrete : bool
    keys : names of the parameters (default ``p1``, ``p2``, ...)
    """

    M0: np.ndarray
    Ms: list
    centre: np.ndarray
    half_width: np.ndarray
    discrete: bool = False
    keys: tuple = ()
    period: float = 1.0
    max_scale: float = math.inf

    def __post_init__(self):
        self.M0 = np.asarray(self.M0, dtype=float)
        self.Ms = [np.asarray(M, dtype=float) for M in self.Ms]
        self.centre = np.asarray(self.centre, dtype=float)
        self.half_width = np.asarray(self.half_width, dtype=float)
        if not self.keys:
            self.keys = tuple(f"p{i + 1}" for i in range(len(self.Ms)))
        if not (len(self.Ms) == len(self.centre) == len(self.half_width) == len(self.keys)):
            raise ValueError("AffineFamily: one matrix, centre, half width and key per parameter")
        if np.any(self.half_width <= 0):
            raise ValueError("AffineFamily.half_width: every half width must be positive")

    def matrices(self, points: np.ndarray) -> np.ndarray:
        points = np.atleast_2d(points)
        return self.M0 + np.einsum("ni,ijk->njk", points, np.array(self.Ms))

    def centred(self, lo: np.ndarray, hi: np.ndarray):
        """(M at each box centre, the constant partial derivatives M_i): the mean-value form,
        exact for an affine family."""
        lo, hi = np.atleast_2d(lo), np.atleast_2d(hi)
        c = 0.5 * (lo + hi)
        Mc = self.enclosure(c, c)
        J = np.broadcast_to(np.array(self.Ms)[:, None], (len(self.Ms), len(lo), *self.M0.shape))
        return Mc, IntervalMatrix(J)

    def enclosure(self, lo: np.ndarray, hi: np.ndarray) -> IntervalMatrix:
        from .interval import Interval

        lo, hi = np.atleast_2d(lo), np.atleast_2d(hi)
        out = IntervalMatrix(np.broadcast_to(self.M0, (len(lo), *self.M0.shape)))
        for i, M in enumerate(self.Ms):
            coefficient = IntervalMatrix.from_interval(Interval(lo[:, i], hi[:, i]))
            term = IntervalMatrix(coefficient.mid[:, None, None] * M,
                                  coefficient.rad[:, None, None] * np.abs(M))
            out = out + IntervalMatrix(term.mid, term.rad * (1 + 4e-16)
                                       + 2.0**-53 * np.abs(term.mid) + 2.0**-1074)
        return out


@dataclass
class FormulaFamily:
    """A family given by a formula: ``formula(**values)`` returns the matrix as rows of scalars.

    The formula is plain arithmetic (``+ - * /`` and ``**2``) on its arguments, so it is
    evaluated on arrays of floats (:meth:`matrices`), on intervals (:meth:`enclosure`) and on
    interval dual numbers (:meth:`centred`, the mean-value form) alike: one source for all three.

    Parameters
    ----------
    formula : callable
        ``formula(**{key: value})`` -> list of rows (numbers or expressions of the values).
    keys : names of the parameters (the formula's keyword arguments)
    centre, half_width : arrays (n,)
    discrete : bool
    period : float
        Sample period [s] of a discrete family (for the critical mode's frequency).
    max_scale : float
        The largest scale of the box the formula is meant for (e.g. before a mass reaches 0).
    """

    formula: Callable
    keys: tuple
    centre: np.ndarray
    half_width: np.ndarray
    discrete: bool = False
    period: float = 1.0
    max_scale: float = math.inf

    def __post_init__(self):
        self.keys = tuple(self.keys)
        self.centre = np.asarray(self.centre, dtype=float)
        self.half_width = np.asarray(self.half_width, dtype=float)
        if not (len(self.keys) == len(self.centre) == len(self.half_width)):
            raise ValueError("FormulaFamily: one centre and half width per key")
        if np.any(self.half_width <= 0):
            raise ValueError("FormulaFamily.half_width: every half width must be positive")

    def _rows(self, values):
        return self.formula(**dict(zip(self.keys, values)))

    def matrices(self, points: np.ndarray) -> np.ndarray:
        points = np.atleast_2d(points)
        rows = self._rows([points[:, i] for i in range(len(self.keys))])
        N = len(points)
        return np.stack([np.stack([np.broadcast_to(np.asarray(e, float), (N,)) for e in row], -1)
                         for row in rows], -2)

    def enclosure(self, lo: np.ndarray, hi: np.ndarray) -> IntervalMatrix:
        from .interval import Interval

        lo, hi = np.atleast_2d(lo), np.atleast_2d(hi)
        rows = self._rows([Interval(lo[:, i], hi[:, i]) for i in range(len(self.keys))])
        return _interval_rows(rows, len(lo))

    def centred(self, lo: np.ndarray, hi: np.ndarray):
        from .interval import Interval, IntervalDual, dual_variables

        lo, hi = np.atleast_2d(lo), np.atleast_2d(hi)
        N, K = len(lo), len(self.keys)
        c = 0.5 * (lo + hi)
        Fc = _interval_rows(self._rows([Interval(c[:, i]) for i in range(K)]), N)
        rows = self._rows(dual_variables(lo, hi))
        grads = []
        for i in range(K):
            grads.append(_interval_rows(
                [[Interval(e.grad.lo[i], e.grad.hi[i]) if isinstance(e, IntervalDual) else 0.0
                  for e in row] for row in rows], N))
        return Fc, IntervalMatrix(np.stack([g.mid for g in grads]), np.stack([g.rad for g in grads]))


def _interval_rows(rows, N: int) -> IntervalMatrix:
    """An interval matrix (N, r, c) from rows of Intervals, floats or arrays."""
    from .interval import Interval

    def of(e):
        return e if isinstance(e, Interval) else Interval(np.asarray(e, dtype=float))

    rows = [[of(e) for e in row] for row in rows]
    lo = np.stack([np.stack([np.broadcast_to(e.lo, (N,)) for e in row], -1) for row in rows], -2)
    hi = np.stack([np.stack([np.broadcast_to(e.hi, (N,)) for e in row], -1) for row in rows], -2)
    return IntervalMatrix.from_interval(Interval(lo, hi))


# ---------------------------------------------------------------------------- measures
def stability_measure(family: ParametricFamily, points: np.ndarray) -> np.ndarray:
    """Per point: spectral radius - 1 (discrete) or spectral abscissa (continuous); < 0 stable.

    NaN where the family's formulas could not be evaluated (a denominator near 0)."""
    with np.errstate(invalid="ignore"):
        return _measure(family.matrices(np.atleast_2d(points)), family.discrete)


def critical_mode(family: ParametricFamily, point: np.ndarray) -> dict:
    """The least stable eigenvalue at ``point``: frequency [rad/s] and growth rate [1/s]."""
    eig = np.linalg.eigvals(family.matrices(np.atleast_2d(point))[0])
    if family.discrete:
        lam = eig[np.argmax(np.abs(eig))]
        return {"eigenvalue": [float(lam.real), float(lam.imag)],
                "frequency_rad_s": abs(float(np.angle(lam))) / family.period,
                "growth_rate_per_s": math.log(max(abs(lam), 1e-300)) / family.period}
    lam = eig[np.argmax(eig.real)]
    return {"eigenvalue": [float(lam.real), float(lam.imag)],
            "frequency_rad_s": abs(float(lam.imag)), "growth_rate_per_s": float(lam.real)}


def _scale_of(family, point) -> float:
    return float(np.max(np.abs(np.asarray(point) - family.centre) / family.half_width))


# ---------------------------------------------------------------------------- upper bound
@dataclass
class DestabilizingPoint:
    """A parameter point whose loop is unstable, ``scale`` box half widths from the centre."""

    values: dict
    scale: float
    measure: float
    mode: dict


def _directions(n: int, rng: np.random.Generator, random_directions: int) -> np.ndarray:
    corners = list(itertools.product((-1.0, 1.0), repeat=n)) if n <= 8 else []
    axes = [s * e for e in np.eye(n) for s in (-1.0, 1.0)]
    rand = rng.uniform(-1.0, 1.0, (random_directions, n))
    rand /= np.max(np.abs(rand), axis=1, keepdims=True)
    return np.vstack([np.array(corners).reshape(-1, n), np.array(axes).reshape(-1, n), rand])


def destabilizing_point(family: ParametricFamily, k_max: float | None = None, seed: int = 0,
                        random_directions: int = 64, grid: int = 24,
                        bisections: int = 30) -> DestabilizingPoint | None:
    """The unstable point nearest the centre found on rays (in box-scaled infinity norm).

    Every ray ``c + k d w`` (``d`` a corner, an axis or a random direction, ``|d|_inf = 1``)
    is scanned at ``grid`` scales up to ``k_max`` (default: the family's ``max_scale``,
    at most 64), and its first unstable scale refined by ``bisections`` bisections. None if
    no ray meets an unstable point.
    """
    k_max = min(family.max_scale, 64.0) if k_max is None else k_max
    rng = np.random.default_rng(seed)
    n = len(family.centre)
    D = _directions(n, rng, random_directions)
    centre = family.centre
    if stability_measure(family, centre[None])[0] >= 0:
        return DestabilizingPoint(dict(zip(family.keys, map(float, centre))), 0.0,
                                  float(stability_measure(family, centre[None])[0]),
                                  critical_mode(family, centre))
    scales = k_max * (np.arange(1, grid + 1) / grid) ** 2   # finer near the centre
    points = centre + scales[None, :, None] * D[:, None, :] * family.half_width
    measure = stability_measure(family, points.reshape(-1, n)).reshape(len(D), grid)
    unstable = measure >= 0
    best = None
    for j in np.flatnonzero(unstable.any(axis=1)):
        first = int(np.argmax(unstable[j]))
        lo = scales[first - 1] if first else 0.0
        hi = scales[first]
        if best is not None and lo >= best[0]:
            continue
        for _ in range(bisections):
            mid = 0.5 * (lo + hi)
            if stability_measure(family, (centre + mid * D[j] * family.half_width)[None])[0] >= 0:
                hi = mid
            else:
                lo = mid
        candidate = centre + hi * D[j] * family.half_width
        measure_at = float(stability_measure(family, candidate[None])[0])
        if measure_at >= 0 and (best is None or hi < best[0]):   # checked again, alone
            best = (hi, candidate, measure_at)
    if best is None:
        return None
    point = best[1]
    return DestabilizingPoint(dict(zip(family.keys, map(float, point))), _scale_of(family, point),
                              best[2], critical_mode(family, point))


# ---------------------------------------------------------------------------- lower bound
def _lyapunov_matrix(F: np.ndarray, discrete: bool) -> np.ndarray | None:
    """P of the Lyapunov equation with Q = I, exactly symmetric, scaled to max |P_ij| = 1."""
    from scipy.linalg import solve_continuous_lyapunov, solve_discrete_lyapunov

    n = len(F)
    try:
        P = solve_discrete_lyapunov(F.T, np.eye(n)) if discrete else \
            solve_continuous_lyapunov(F.T, -np.eye(n))
    except (np.linalg.LinAlgError, ValueError):
        return None
    if not np.all(np.isfinite(P)):
        return None
    P = np.triu(P) + np.triu(P, 1).T
    return P / np.max(np.abs(P))


def _sdp_matrix(vertices: np.ndarray, discrete: bool) -> np.ndarray | None:
    """The best-conditioned P with ``I <= P`` and ``P - A^T P A >= I`` (or
    ``-(A^T P + P A) >= I``) at every vertex matrix A: ``min s`` with ``P <= s I``, a small
    semidefinite program (Clarabel). None when the vertices have no common quadratic
    Lyapunov function (the program is infeasible) or the solver fails."""
    import logging

    from pydrake.solvers import ClarabelSolver, MathematicalProgram

    n = vertices.shape[-1]
    prog = MathematicalProgram()
    P = prog.NewSymmetricContinuousVariables(n, "P")
    s = prog.NewContinuousVariables(1, "s")[0]
    eye = np.eye(n)
    prog.AddPositiveSemidefiniteConstraint(P - eye)
    prog.AddPositiveSemidefiniteConstraint(s * eye - P)
    for A in vertices:
        decrease = P - A.T @ P @ A if discrete else -(A.T @ P + P @ A)
        prog.AddPositiveSemidefiniteConstraint(decrease - eye)
    prog.AddLinearCost(s)
    logger = logging.getLogger("drake")
    level = logger.level
    logger.setLevel(logging.WARNING)
    try:
        result = ClarabelSolver().Solve(prog)
    finally:
        logger.setLevel(level)
    if not result.is_success():
        return None
    P = result.GetSolution(P)
    if not np.all(np.isfinite(P)):
        return None
    P = np.triu(P) + np.triu(P, 1).T
    return P / np.max(np.abs(P))


def _scale_batch(M: IntervalMatrix, c: np.ndarray) -> IntervalMatrix:
    """``c_k M_k`` for a float per batch entry (rounded outwards)."""
    mid = c[:, None, None] * M.mid
    return IntervalMatrix(mid, (np.abs(c)[:, None, None] * M.rad + 2.0**-53 * np.abs(mid))
                          * (1 + 8 * 2.0**-53) + 2.0**-1074)


@dataclass
class _AffineModel:
    """The loop over sub-boxes in a basis W (X = W^-1 in floating point): ``Y(d) = X F W =
    Y_c + sum_i d_i G_i + E2``, |d_i| <= w_i, with ``E2`` (second order: the Jacobian's
    variation over the box), the hull ``A`` of the affine part and ``Z = X W`` (~ I) as
    interval matrices."""

    Yc: IntervalMatrix
    G: list
    E2: IntervalMatrix
    hull: IntervalMatrix
    Z: IntervalMatrix
    offsets: np.ndarray

    def part(self, sub: np.ndarray) -> "_AffineModel":
        return _AffineModel(self.Yc[sub], [G[sub] for G in self.G], self.E2[sub], self.hull[sub],
                            self.Z[sub], self.offsets[sub])


def _affine_model(Fc: IntervalMatrix, J: IntervalMatrix, offsets: np.ndarray,
                  W: np.ndarray) -> _AffineModel:
    """The mean-value form ``F = F(c) + sum_i d_i J_i(xi)``, split as ``J_i(xi) = mid J_i +
    (J_i(xi) - mid J_i)``, in the basis W (N, n, n)."""
    X = IntervalMatrix(np.linalg.inv(W))

    def basis(M: IntervalMatrix) -> IntervalMatrix:
        return (X @ M) @ W

    Yc = basis(Fc)
    G = [basis(IntervalMatrix(J[i].mid)) for i in range(J.shape[0])]
    E2, hull = None, Yc
    for i in range(J.shape[0]):
        dG = basis(IntervalMatrix(np.zeros_like(J[i].mid), J[i].rad))
        term = _times_delta(dG, offsets[:, i])
        E2 = term if E2 is None else E2 + term
        hull = hull + _times_delta(G[i], offsets[:, i])
    if E2 is None:
        E2 = IntervalMatrix(np.zeros_like(Yc.mid))
    return _AffineModel(Yc, G, E2, hull, X @ W, offsets)


def _vertices(model: _AffineModel):
    """Sign patterns of the box's vertices."""
    return itertools.product((-1.0, 1.0), repeat=len(model.G))


def _vertex_test(model: _AffineModel, P: np.ndarray, discrete: bool) -> np.ndarray:
    """True where ``V(x) = x^T X^T P X x`` is proved to decrease for every loop of the sub-box.

    In the basis (congruence with W, which keeps definiteness) the conditions read
    ``Z^T P Z > 0`` and ``Q = Z^T P Z - Y^T P Y > 0`` (discrete) or ``-(Y^T P Z + Z^T P Y)
    > 0`` (continuous). With Y = A(d) + E2, A affine in d: ``Z^T P Z - A^T P A`` is concave
    in d (P >= 0) and ``-(A^T P Z + Z^T P A)`` linear, so definiteness at the box's vertices
    gives it on the whole box; E2 enters as ``E2^T P A + A^T P E2 + E2^T P E2`` over the hull
    A (discrete) or ``E2^T P Z + Z^T P E2`` (continuous), subtracted at every vertex.
    """
    Pi = IntervalMatrix(P)
    PZ = Pi @ model.Z
    ZPZ = model.Z.T @ PZ
    if discrete:
        R = model.E2.T @ (Pi @ model.hull) + model.hull.T @ (Pi @ model.E2) \
            + model.E2.T @ (Pi @ model.E2)
    else:
        R = model.E2.T @ PZ + PZ.T @ model.E2
    ok = certainly_positive_definite(ZPZ)
    for signs in _vertices(model):
        if not ok.any():
            break
        A = model.Yc
        for s, G, w in zip(signs, model.G, model.offsets.T):
            A = A + _scale_batch(G, s * w)
        if discrete:
            Q = ZPZ - A.T @ (Pi @ A) - R
        else:
            APZ = A.T @ PZ
            Q = -(APZ + APZ.T) - R
        ok = ok & certainly_positive_definite(Q)
    return ok


def _vertex_matrices(model: _AffineModel, k: int) -> np.ndarray:
    """Floating-point vertex matrices of sub-box ``k``'s affine part (in the basis)."""
    out = []
    for signs in _vertices(model):
        A = model.Yc.mid[k].copy()
        for s, G, w in zip(signs, model.G, model.offsets[k]):
            A += s * w * G.mid[k]
        out.append(A)
    return np.array(out)


def _balanced_basis(F: np.ndarray) -> np.ndarray:
    """W = D: the diagonal scaling (powers of two) that balances F's rows and columns."""
    from scipy.linalg import matrix_balance

    try:
        _, (scale, _) = matrix_balance(F, permute=False, separate=True)
    except (ValueError, np.linalg.LinAlgError):
        return np.eye(len(F))
    return np.diag(scale)


def _basis(F: np.ndarray) -> np.ndarray:
    """W = U D: the real Schur vectors of F (orthogonal) times the diagonal scaling (powers
    of two) that balances the Schur form's rows and columns, so that stiff and non-normal
    loops get a well-scaled quadratic Lyapunov function."""
    from scipy.linalg import matrix_balance, schur

    try:
        T, U = schur(F, output="real")
        _, (scale, _) = matrix_balance(T, permute=False, separate=True)
    except (ValueError, np.linalg.LinAlgError):
        return np.eye(len(F))
    return U * scale[None, :]


def certify_box(family: ParametricFamily, scale: float, max_boxes: int = 4000,
                batch: int = 64, deadline: float | None = None, sdp_states: int = 16,
                progress: Callable | None = None) -> BoxCertificate:
    """Prove every point of the box scaled by ``scale`` stable, by branch and bound.

    Each sub-box tries, in two bases (the balanced coordinates, then a balanced real Schur
    basis), the Lyapunov matrix its parent last tried, the Lyapunov equation's solution at
    its centre and (families of at most ``sdp_states`` states) the matrix of a small
    semidefinite program over its vertices; :func:`_vertex_test` decides.
    A sub-box none of them proves is halved along its widest side (in box half-widths).
    Stops at the first sub-box whose centre is unstable (no proof possible), after
    ``max_boxes`` examined sub-boxes or at ``deadline`` (``time.perf_counter()``):
    ``certified`` False then.
    """
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # ill-conditioned Lyapunov solves just fail the test
        return _certify_box(family, scale, max_boxes, batch, deadline, sdp_states, progress)


def _certify_box(family, scale, max_boxes, batch, deadline, sdp_states, progress):
    n = len(family.centre)
    # The scaled box, rounded outwards so that it holds every point within ``scale`` half widths.
    queue = [(np.nextafter(family.centre - scale * family.half_width, -np.inf),
              np.nextafter(family.centre + scale * family.half_width, np.inf), None)]
    done = examined = 0
    splits = np.zeros(n, dtype=int)
    while queue:
        if examined >= max_boxes or (deadline is not None and time.perf_counter() > deadline):
            return BoxCertificate(scale, False, done, examined, None, splits)
        take, queue = queue[:batch], queue[batch:]
        lo = np.array([b[0] for b in take])
        hi = np.array([b[1] for b in take])
        centres = 0.5 * (lo + hi)
        examined += len(take)
        with np.errstate(invalid="ignore"):
            mats = family.matrices(centres)
        measure = _measure(mats, family.discrete)
        if np.any(measure >= 0):
            return BoxCertificate(scale, False, done, examined, centres[np.argmax(measure)], splits)
        finite = np.isfinite(measure)
        ok = np.zeros(len(take), dtype=bool)
        tried: list = [None] * len(take)  # (basis, P) last tried, passed on to the halves
        idx = np.flatnonzero(finite)
        with np.errstate(invalid="ignore", over="ignore"):
            Fc, J = family.centred(lo[idx], hi[idx]) if len(idx) else (None, None)
        # |p - c| <= offsets on all of [lo, hi], c = fl((lo + hi) / 2) the centre ``centred``
        # evaluates at (the float half width may fall short of a face by an ulp).
        c = 0.5 * (lo[idx] + hi[idx])
        offsets = np.nextafter(np.maximum(hi[idx] - c, c - lo[idx]), np.inf)
        for basis in (_balanced_basis, _basis):
            rest = np.array([j for j, i in enumerate(idx) if not ok[i]], dtype=int)
            if not len(rest):
                break
            W = np.array([basis(mats[idx[j]]) for j in rest])
            with np.errstate(invalid="ignore", over="ignore"):
                model = _affine_model(Fc[rest], J[:, rest], offsets[rest], W)

            def attempt(candidates: dict):
                sub = np.array([j for j in candidates if not ok[idx[rest[j]]]], dtype=int)
                if not len(sub):
                    return
                with np.errstate(invalid="ignore", over="ignore"):
                    proved = _vertex_test(model.part(sub), np.array([candidates[j] for j in sub]),
                                          family.discrete)
                for j, good in zip(sub, proved):
                    i = idx[rest[j]]
                    tried[i] = (basis, candidates[j])
                    ok[i] = ok[i] or bool(good)

            attempt({j: take[idx[r]][2][1] for j, r in enumerate(rest)
                     if take[idx[r]][2] is not None and take[idx[r]][2][0] is basis})
            attempt({j: P for j in range(len(rest)) if not ok[idx[rest[j]]]
                     and (P := _lyapunov_matrix(model.Yc.mid[j], family.discrete)) is not None})
            if mats.shape[-1] <= sdp_states:
                attempt({j: P for j in range(len(rest)) if not ok[idx[rest[j]]]
                         and (P := _sdp_matrix(_vertex_matrices(model, j), family.discrete))
                         is not None})
        done += int(ok.sum())
        for i in np.flatnonzero(~ok):
            width = (hi[i] - lo[i]) / family.half_width
            j = int(np.argmax(width))
            splits[j] += 1
            m = 0.5 * (lo[i, j] + hi[i, j])
            left_hi, right_lo = hi[i].copy(), lo[i].copy()
            left_hi[j], right_lo[j] = m, m
            queue += [(lo[i], left_hi, tried[i]), (right_lo, hi[i], tried[i])]
        if progress is not None:
            progress(done, done + len(queue))
    return BoxCertificate(scale, True, done, examined, None, splits)


# ---------------------------------------------------------------------------- the margin
@dataclass
class RobustStabilityMargin:
    """Bounds on the robust stability margin ``k`` of a family over its box.

    ``lower``: every point of the box scaled by ``lower`` is proved stable (0 when nothing
    was proved). ``upper``: the box scaled by ``upper`` holds ``destabilizing``, an unstable
    point (``inf`` when none was found up to ``searched_to``).
    """

    keys: tuple
    lower: float
    upper: float
    destabilizing: DestabilizingPoint | None
    certificate: BoxCertificate | None
    searched_to: float
    sensitivity: dict
    seconds: float
    discrete: bool
    attempts: list = field(default_factory=list)

    @property
    def gap(self) -> float:
        """(upper - lower) / upper; 0 when the bounds meet, inf when nothing is proved."""
        if not math.isfinite(self.upper):
            return math.inf
        return (self.upper - self.lower) / self.upper if self.upper > 0 else 0.0

    def statement(self) -> str:
        """What was proved and what was found, in one sentence each."""
        kind = "Schur (frame map)" if self.discrete else "Hurwitz (state matrix)"
        parts = []
        if self.lower > 0:
            c = self.certificate
            how = ("each with one quadratic Lyapunov function shown to decrease at the vertices "
                   "of an outward-rounded mean-value enclosure of its loops"
                   if c.method == "lyapunov" else
                   "on each no eigenvalue on the stability boundary, by interval Gaussian "
                   "elimination of an outward-rounded mean-value enclosure in modal coordinates, "
                   "and the centre proved stable by a Lyapunov function")
            parts.append(f"Proved: every parameter point within {self.lower:.4g} box half-widths "
                         f"of the box's centre gives a {kind} stable loop ({c.boxes} sub-boxes, "
                         f"{how}).")
        else:
            parts.append("Nothing proved: no scaled box could be certified.")
        if self.destabilizing is not None:
            d = self.destabilizing
            parts.append(f"Found: an unstable loop at {self.upper:.4g} half-widths "
                         f"({', '.join(f'{k} = {v:.5g}' for k, v in d.values.items())}), critical "
                         f"mode at {d.mode['frequency_rad_s']:.4g} rad/s growing at "
                         f"{d.mode['growth_rate_per_s']:.3g} 1/s (floating-point eigenvalues).")
        else:
            parts.append(f"No unstable point found up to {self.searched_to:.4g} half-widths.")
        return " ".join(parts)

    def to_dict(self) -> dict:
        d = self.destabilizing
        return {"keys": list(self.keys), "lower": self.lower,
                "upper": self.upper if math.isfinite(self.upper) else None,
                "gap": self.gap if math.isfinite(self.gap) else None,
                "searched_to": self.searched_to,
                "destabilizing": None if d is None else
                {"values": d.values, "scale": d.scale, "measure": d.measure, "mode": d.mode},
                "sub_boxes": None if self.certificate is None else self.certificate.boxes,
                "method": None if self.certificate is None else self.certificate.method,
                "sensitivity": self.sensitivity, "seconds": self.seconds,
                "statement": self.statement()}


def _sensitivity(family: ParametricFamily) -> dict:
    """d(stability measure)/d(parameter / half width) at the centre, largest first."""
    n = len(family.centre)
    h = 1e-4
    E = np.eye(n) * h * family.half_width
    plus = stability_measure(family, family.centre + E)
    minus = stability_measure(family, family.centre - E)
    grad = (plus - minus) / (2 * h)
    order = np.argsort(-np.abs(grad))
    return {family.keys[i]: float(grad[i]) for i in order}


#: The lower bound's methods: zero exclusion, then the Lyapunov test, or one of them.
METHODS = ("both", "zero exclusion", "lyapunov")


def _certify(family, k: float, method: str, budget: int, seconds: float, progress):
    """One attempt at the box scaled by ``k`` with at most ``budget`` sub-boxes and
    ``seconds``: (certificate, sub-boxes examined)."""
    from .zero_exclusion import certify_box_zero_exclusion

    end = time.perf_counter() + seconds
    examined = 0
    cert = None
    if method in ("both", "zero exclusion"):
        share = budget // 2 if method == "both" else budget
        cert = certify_box_zero_exclusion(family, k, max(1, share), progress=progress,
                                          deadline=time.perf_counter()
                                          + (seconds / 2 if method == "both" else seconds))
        examined += cert.examined
        if cert.certified or cert.unstable_centre is not None or method != "both":
            return cert, examined
    lyapunov = certify_box(family, k, max(1, budget - examined), deadline=end, progress=progress)
    return lyapunov, examined + lyapunov.examined


def robust_stability_margin(family: ParametricFamily, tolerance: float = 0.05,
                            max_boxes: int = 20000, seconds: float = 120.0, seed: int = 0,
                            k_max: float | None = None,
                            progress: Callable | None = None,
                            method: str = "both") -> RobustStabilityMargin:
    """Bounds ``lower <= k* <= upper`` on the robust stability margin of ``family``.

    The upper bound comes first (:func:`destabilizing_point`); then boxes are certified at
    ``upper / (1 + tolerance)`` and, failing that, by bisection towards 0, until the bounds
    are within ``tolerance`` (relative gap), ``max_boxes`` sub-boxes in all or ``seconds``
    of wall time are spent (the effort knobs). ``method``: how each box is proved
    (:data:`METHODS`).
    """
    if method not in METHODS:
        raise ValueError(f"method: got {method!r}, use one of {', '.join(METHODS)}")
    start = time.perf_counter()
    deadline = start + seconds
    k_max = min(family.max_scale, 64.0) if k_max is None else k_max
    found = destabilizing_point(family, k_max, seed)
    upper = found.scale if found is not None else math.inf
    attempts = []
    best = None
    lo, hi = 0.0, (upper if math.isfinite(upper) else k_max)
    budget = max_boxes
    # Grow the certified scale geometrically from hi/16, then bisect, each attempt with at
    # most a third of what is left of the effort.
    while upper > 0 and budget > 0 and time.perf_counter() < deadline:
        if best is not None and hi - lo <= tolerance * hi:
            break
        if lo == 0.0:
            k = hi / 16.0 if not attempts else 0.5 * hi
        else:
            k = min(2.0 * lo, 0.5 * (lo + hi)) if 2.0 * lo < hi else 0.5 * (lo + hi)
            if not math.isfinite(upper) and lo * (1 + tolerance) >= k_max:
                break
        left = deadline - time.perf_counter()
        cert, examined = _certify(family, k, method, max(1, budget // 3), left / 3, progress)
        budget -= examined
        attempts.append({"scale": k, "certified": cert.certified, "sub_boxes": examined,
                         "method": cert.method})
        if cert.certified:
            best, lo = cert, k
        else:
            hi = k
            if cert.unstable_centre is not None and _scale_of(family, cert.unstable_centre) < upper \
                    and stability_measure(family, cert.unstable_centre[None])[0] >= 0:
                point = cert.unstable_centre
                upper = _scale_of(family, point)
                found = DestabilizingPoint(dict(zip(family.keys, map(float, point))), upper,
                                           float(stability_measure(family, point[None])[0]),
                                           critical_mode(family, point))
    lower = best.scale if best is not None else 0.0
    return RobustStabilityMargin(tuple(family.keys), lower, upper, found, best,
                                 k_max, _sensitivity(family), time.perf_counter() - start,
                                 family.discrete, attempts)
