"""Robust stability of a parametric family by zero exclusion on the stability boundary.

A family of loops over a connected parameter box is stable at every point when it is stable
at one point and no point has an eigenvalue on the stability boundary (the unit circle for
frame maps, the imaginary axis for state matrices): the eigenvalues move continuously with the
parameters and would have to cross it (the zero exclusion principle; Frazer and Duncan, 1929;
Barmish, *New Tools for Robustness of Linear Systems*, 1994). So it suffices to prove that

    z I - A(p) is nonsingular   for every p in the box and every z on the boundary.

The box and the boundary (``z = e^{i t}``, ``t`` in [0, pi], the conjugates being symmetric;
or ``z = i w``, ``w`` in [0, R] with R a bound on every eigenvalue's modulus) are split into
cells. On a parameter cell the family is enclosed by its mean-value form
``A(c) + sum_i dA/dp_i(cell) [-r_i, r_i]`` (:meth:`ParametricFamily.centred`), taken to the
modal coordinates of the box centre's loop, ``X A T`` (T its real eigenvector basis, the slow
modes last, X ~ T^-1 in floating point: when ``X (z I - A) T`` is nonsingular, so is
``z I - A``, whatever X and T; that ``X T`` is near I only guards the conditioning). There
the loop is nearly diagonal, each mode's own sensitivity sits on the diagonal (the
structured first-order term, with its sign across the parameters), and the couplings
between modes enter only through products. Gaussian elimination of ``z X T - X A T`` in
complex disk arithmetic over the boundary cell then proves the matrix
nonsingular for every member when no pivot disk holds 0 (every actual pivot lies in its disk).
A boundary cell that fails is halved; one that fails even at its centre point halves the
parameter cell instead. Unlike one common quadratic Lyapunov function
(:func:`.certificate.certify_box`), the test does not need a decrease margin, which a slow,
nearly defective mode makes tiny.

What is proved, and what is floating point: every enclosure is sound in IEEE double with round
to nearest (:mod:`.interval`; the disks' radii carry the rounding of each operation); the one
stable point is the box centre, proved by a quadratic Lyapunov function on a box of 1e-9
half-widths about it; floating-point eigenvalues choose the basis and stop the search early at
an unstable cell centre, neither enters the proof.
"""

from __future__ import annotations

import math
import time
from typing import Callable

import numpy as np

from .box import BoxCertificate, measure
from .interval import IntervalMatrix, _inf_norm_bound, certainly_positive_definite, times_symmetric

__all__ = ["certify_box_zero_exclusion", "centre_is_stable", "matrix_norm_bound", "modal_basis",
           "modal_enclosure", "nonsingular_on_cells"]

_U = 2.0**-53
_GROW = 1.0 + 32 * _U     # a radius computed with a few roundings, rounded up
_TINY = 2.0**-1000        # absorbs underflow in radii


#: Above this condition number the eigenvector basis gives way to the real Schur basis.
MAX_BASIS_CONDITION = 1e4


def modal_basis(F: np.ndarray, discrete: bool) -> tuple[np.ndarray, np.ndarray]:
    """(T, X): the real eigenvector basis of ``F`` (a complex pair as its real and imaginary
    parts), the modes nearest the stability boundary last, and X = T^-1 in floating point;
    where that basis is ill-conditioned (a nearly defective ``F``), the orthogonal real Schur
    basis ordered the same way (X = T')."""
    from scipy.linalg import schur

    T = _eigenvector_basis(F, discrete)
    if T is not None and np.linalg.cond(T) <= MAX_BASIS_CONDITION:
        return T, np.linalg.inv(T)
    # real Schur form, the eigenvalues nearest the boundary last: sort the others first
    w = np.linalg.eigvals(F)
    key = np.abs(w) if discrete else w.real
    cut = np.sort(key)[len(key) // 2]
    if discrete:
        _, Z, _ = schur(F, output="real", sort=lambda re, im: abs(complex(re, im)) < cut)
    else:
        _, Z, _ = schur(F, output="real", sort=lambda re, im: re < cut)
    return Z, Z.T


def _eigenvector_basis(F: np.ndarray, discrete: bool) -> np.ndarray | None:
    w, V = np.linalg.eig(F)
    order = np.argsort(np.abs(w) if discrete else w.real)
    cols, seen = [], set()
    for i in order:
        if i in seen:
            continue
        seen.add(i)
        if abs(w[i].imag) > 1e-12 * max(1.0, abs(w[i])):
            j = min((k for k in range(len(w)) if k not in seen),
                    key=lambda k: abs(w[k] - np.conj(w[i])))
            seen.add(j)
            cols += [V[:, i].real, V[:, i].imag]
        else:
            cols.append(V[:, i].real)
    T = np.array(cols).T
    norms = np.linalg.norm(T, axis=0)
    if not np.all(np.isfinite(T)) or np.any(norms == 0):
        return None
    return T / norms


def _disk_product(ca, ra, cb, rb):
    c = ca * cb
    r = (np.abs(ca) * rb + np.abs(cb) * ra + ra * rb + 8 * _U * np.abs(ca) * np.abs(cb)) * _GROW
    return c, r + _TINY


def _disk_reciprocal(c, r):
    """1 / <c, r> for disks not holding 0: within <1 / c, r / (|c| (|c| - r))>, since
    |1/w - 1/c| = |c - w| / (|w| |c|); the centre's rounding (a complex division, a few ulps)
    and the radius's are added. Where |c| - r, rounded down, is not positive the radius is
    infinite (an accepted pivot within ulps of 0 would otherwise give a negative one)."""
    inv = 1.0 / c
    m = np.abs(c) * (1 - 4 * _U)                   # |c| rounded down
    gap = m - r * _GROW                            # |c| - r, rounded down
    denominator = m * gap * (1 - 4 * _U)
    with np.errstate(divide="ignore", invalid="ignore"):
        radius = (r / denominator) * _GROW + 16 * _U * np.abs(inv) + _TINY
    # a disk within a few ulps of 0 (or holding it): no finite bound
    return inv, np.where(gap > 0, radius, np.inf)


def nonsingular_on_cells(XT: IntervalMatrix, A: IntervalMatrix, z_centre: np.ndarray,
                         z_radius: np.ndarray) -> np.ndarray:
    """For each boundary cell (a disk of z), whether ``z XT - A`` is nonsingular for every z in
    the disk and every member of ``XT`` and ``A`` (real interval matrices (s, s)): Gaussian
    elimination without pivoting in complex disk arithmetic, every pivot disk excluding 0."""
    with np.errstate(over="ignore", invalid="ignore"):   # an infinite radius just fails
        return _eliminate(XT, A, z_centre, z_radius)


def _eliminate(XT: IntervalMatrix, A: IntervalMatrix, z_centre, z_radius) -> np.ndarray:
    s = A.mid.shape[-1]
    zc = np.asarray(z_centre, dtype=complex)[:, None, None]
    zr = np.asarray(z_radius, dtype=float)[:, None, None]
    # z XT: disks <zc m, |zc| r + zr (|m| + r)>, minus A
    prod_c, prod_r = _disk_product(zc, zr, XT.mid[None].astype(complex), XT.rad[None])
    c = prod_c - A.mid[None]
    r = (prod_r + A.rad[None] + 4 * _U * np.abs(c)) * _GROW
    c, r = c.copy(), r.copy()
    ok = np.ones(len(zc), dtype=bool)
    for k in range(s):
        pc, pr = c[:, k, k], r[:, k, k]
        good = np.abs(pc) * (1 - 8 * _U) > pr     # (False where a radius is nan or inf)
        ok &= good
        if k == s - 1 or not ok.any():
            break
        pc = np.where(good, pc, 1.0)
        pr = np.where(good, pr, 0.0)
        ic, ir = _disk_reciprocal(pc, pr)
        ok &= np.isfinite(ir)
        # l_i = G_ik / p, G_ij -= l_i G_kj for i, j > k
        lc, lr = _disk_product(c[:, k + 1:, k], r[:, k + 1:, k], ic[:, None], ir[:, None])
        uc, ur = _disk_product(lc[:, :, None], lr[:, :, None], c[:, None, k, k + 1:],
                               r[:, None, k, k + 1:])
        new = c[:, k + 1:, k + 1:] - uc
        r[:, k + 1:, k + 1:] = (r[:, k + 1:, k + 1:] + ur + 4 * _U * np.abs(new)) * _GROW
        c[:, k + 1:, k + 1:] = new
    return ok


def _contour(discrete: bool, centre: np.ndarray, half: np.ndarray):
    """Disks (centre, radius) holding z over each boundary cell of t (z = e^{i t}) or w
    (z = i w)."""
    if discrete:
        # |e^{it} - e^{it_c}| <= |t - t_c|; cos and sin rounded to an ulp or two
        return np.exp(1j * centre), half * _GROW + 4 * _U
    return 1j * centre, half * _GROW


def certify_box_zero_exclusion(family, scale: float, max_boxes: int = 4000, batch: int = 32,
                               deadline: float | None = None, boundary_cells: int = 64,
                               max_boundary_cells: int = 4096,
                               progress: Callable | None = None):
    """Prove every point of ``family``'s box scaled by ``scale`` stable by zero exclusion
    (the module docstring). Returns a :class:`~.certificate.BoxCertificate` (``boxes``:
    parameter cells proved, ``examined``: parameter cells looked at); stops at an unstable
    cell centre, after ``max_boxes`` parameter cells or at ``deadline``."""
    n = len(family.centre)
    splits = np.zeros(n, dtype=int)
    lo0 = np.nextafter(family.centre - scale * family.half_width, -np.inf)
    hi0 = np.nextafter(family.centre + scale * family.half_width, np.inf)
    method = "zero exclusion"
    discrete = family.discrete
    if not centre_is_stable(family):
        centre = family.centre.copy()
        unstable = centre if measure(family.matrices(centre[None]), discrete)[0] >= 0 else None
        return BoxCertificate(scale, False, 0, 1, unstable, splits, method)
    centre_matrix = family.matrices(0.5 * (lo0 + hi0)[None])[0]
    T, X = modal_basis(centre_matrix, discrete)
    Xi, Ti = IntervalMatrix(X), IntervalMatrix(T)
    XT = Xi @ Ti
    if np.max(np.abs(XT.mid - np.eye(len(T))) + XT.rad) > 0.5:
        return BoxCertificate(scale, False, 0, 1, None, splits, method)   # basis unusable
    span = math.pi if discrete else matrix_norm_bound(family, lo0, hi0)
    edges = np.linspace(0.0, span, boundary_cells + 1)
    queue = [(lo0, hi0, (edges[:-1], edges[1:]))]
    done, examined = 0, 1
    while queue:
        if examined >= max_boxes or (deadline is not None and time.perf_counter() > deadline):
            return BoxCertificate(scale, False, done, examined, None, splits, method)
        take, queue = queue[:batch], queue[batch:]
        lo = np.array([t[0] for t in take])
        hi = np.array([t[1] for t in take])
        examined += len(take)
        centres = 0.5 * (lo + hi)
        with np.errstate(invalid="ignore"):
            radius = measure(family.matrices(centres), discrete)
        if np.any(radius >= 0):
            return BoxCertificate(scale, False, done, examined, centres[np.argmax(radius)], splits,
                                  method)
        modal, parts, r = modal_enclosure(family, Xi, Ti, lo, hi)
        for j, item in enumerate(take):
            failing = _refine(discrete, XT, modal[j], item[2], max_boundary_cells)
            if failing is None:
                done += 1
                continue
            # halve the side whose modal perturbation is largest
            size = [float(np.max(parts[i][j].magnitude())) * r[j, i] for i in range(n)]
            d = int(np.argmax(size))
            splits[d] += 1
            m = 0.5 * (lo[j, d] + hi[j, d])
            left_hi, right_lo = hi[j].copy(), lo[j].copy()
            left_hi[d], right_lo[d] = m, m
            queue += [(lo[j], left_hi, failing), (right_lo, hi[j], failing)]
        if progress is not None:
            progress(done, done + len(queue))
    return BoxCertificate(scale, True, done, examined, None, splits, method)


def matrix_norm_bound(family, lo: np.ndarray, hi: np.ndarray) -> float:
    """An upper bound of ||F||_inf over every member of the box [lo, hi] (mean-value form), so
    of every eigenvalue's modulus: the continuous contour's extent."""
    Fc, J = family.centred(lo[None], hi[None])
    c = 0.5 * (lo + hi)
    r = np.nextafter(np.maximum(hi - c, c - lo), np.inf)
    A = Fc[0:1]
    for i in range(len(c)):
        A = A + times_symmetric(J[i, 0:1], r[i:i + 1])
    return float(np.max(_inf_norm_bound(A)))


def modal_enclosure(family, Xi: IntervalMatrix, Ti: IntervalMatrix, lo: np.ndarray, hi: np.ndarray):
    """(modal, parts, r): enclosures of X F T over each box [lo_j, hi_j] by the mean-value form
    (the centre's X F T plus each parameter's X dF/dp_i T over the box times [-r_i, r_i]),
    the parts X dF/dp_i T, and the half widths r (N, n), rounded up."""
    with np.errstate(invalid="ignore", over="ignore"):
        Fc, J = family.centred(lo, hi)
        centres = 0.5 * (lo + hi)
        r = np.nextafter(np.maximum(hi - centres, centres - lo), np.inf)   # (N, n)
        modal = Xi @ Fc @ Ti
        parts = [Xi @ J[i] @ Ti for i in range(len(family.centre))]
        for i in range(len(parts)):
            modal = modal + times_symmetric(parts[i], r[:, i])
    return modal, parts, r


def centre_is_stable(family) -> bool:
    """The box centre's loop proved stable: a quadratic Lyapunov function (the Lyapunov
    equation's solution in floating point) with P > 0 and P - F' P F > 0 (Schur) or
    -(F' P + P F) > 0 (Hurwitz) proved in interval arithmetic for the centre's enclosure."""
    import warnings

    from scipy.linalg import solve_continuous_lyapunov, solve_discrete_lyapunov

    c = family.centre[None]
    F, _ = family.centred(c, c)
    A = F.mid[0]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            if family.discrete:
                P = solve_discrete_lyapunov(A.T, np.eye(len(A)))
            else:
                P = solve_continuous_lyapunov(A.T, -np.eye(len(A)))
        except (ValueError, np.linalg.LinAlgError):
            return False
    if not np.all(np.isfinite(P)):
        return False
    P = IntervalMatrix(0.5 * (P + P.T))
    if family.discrete:
        decrease = P - F.T @ P @ F
    else:
        decrease = -(F.T @ P + P @ F)
    return bool(certainly_positive_definite(P[None])[0] and certainly_positive_definite(decrease)[0])


def _refine(discrete: bool, XT: IntervalMatrix, A: IntervalMatrix, cells, max_cells: int):
    """Exclude the boundary cells of one parameter cell, halving those that fail while their
    centre point passes. None when all are excluded, else the cells (lo, hi) that fail at
    their centre (the parameter cell must be split) or were left when ``max_cells`` ran out."""
    a, b = cells
    stuck_a, stuck_b, total = [], [], 0
    while len(a):
        total += len(a)
        centre = 0.5 * (a + b)
        half = np.nextafter(np.maximum(b - centre, centre - a), np.inf)   # about the rounded centre
        zc, zr = _contour(discrete, centre, half)
        ok = nonsingular_on_cells(XT, A, zc, zr)
        if ok.all():
            break
        a, b, centre = a[~ok], b[~ok], centre[~ok]
        zc0, zr0 = _contour(discrete, centre, np.zeros_like(centre))
        point_ok = nonsingular_on_cells(XT, A, zc0, zr0)
        stuck_a.append(a[~point_ok])
        stuck_b.append(b[~point_ok])
        a, b, centre = a[point_ok], b[point_ok], centre[point_ok]
        if total > max_cells:
            stuck_a.append(a)
            stuck_b.append(b)
            break
        a, b = np.concatenate([a, centre]), np.concatenate([centre, b])
    if not stuck_a or not sum(len(x) for x in stuck_a):
        return None
    return np.concatenate(stuck_a), np.concatenate(stuck_b)
