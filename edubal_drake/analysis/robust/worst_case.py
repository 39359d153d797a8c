"""The worst-case disk margin at the plant input over a parameter box, with bounds.

For a loop whose plant input is multiplied by ``f``, the closed loop is ``F + (f - 1) b c'``
(:meth:`~.families.IdealFamily.plant_input`), and by the matrix determinant lemma

    det(z I - F - (f - 1) b c') = det(z I - F) (1 - (f - 1) g(z)),   g(z) = c' (z I - F)^-1 b,

with ``g = -T`` the complementary sensitivity at that point and ``S = 1 + g``. The disk
margin for skew ``sigma`` (Seiler, Packard and Gahinet, "An introduction to disk margins",
IEEE Control Systems Magazine 40(5), 2020) is ``alpha = 1 / max_z |S + (sigma - 1)/2|``
``= 1 / max_z |g(z) + (1 + sigma)/2|`` over the stability boundary: every gain-phase factor
``f`` of the disk D(alpha, sigma) leaves the loop stable. Over a box of parameters p:

* **Upper bound** (attained): the least disk margin found at points of the box (its corners,
  centre, seeded random points, then a bounded local search), each computed from the
  family's floating-point matrices on a dense boundary grid refined at its peak. The worst
  point, the peak's frequency and the destabilizing factor ``f = 1 + 1 / g`` (a gain and a
  phase on the disk's boundary) are reported.
* **Certified lower bound**: ``alpha_lower`` is proved when, for every parameter cell and
  every boundary cell, Gaussian elimination of ``z X T - X F T`` (the loop in the box
  centre's modal coordinates, :mod:`.zero_exclusion`) in complex disk arithmetic has no pivot
  disk holding 0 *and* its back substitution with right-hand side ``X b`` encloses
  ``g`` with ``|g + (1 + sigma)/2| < 1 / alpha_lower``. The first part is the zero-exclusion
  proof that the box is stable (with the centre's Lyapunov proof); the second bounds the
  sensitivity at every member and frequency, so every member has disk margin at least
  ``alpha_lower``. Cells that fail are refined (boundary cells first, parameter cells when a
  boundary cell fails at its own centre), and the target is bisected between 0 and the upper
  bound until the gap is within the tolerance or the effort is spent. For a continuous loop the
  imaginary axis beyond ``W`` is covered by ``|g| <= ||c||_1 ||b||_inf / (w - ||F||_inf)``.

What is floating point: the upper bound (a margin computed in double precision at one robot);
the basis X, T and the search order. What is proved: the lower bound (every disk and interval
operation rounded outward, as :mod:`.zero_exclusion`).

From the disk margin follow a gain and a phase margin that hold for gain and phase
perturbations each alone (disk-based, so a lower bound of the classical margins):
:func:`disk_gain_phase`.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from .interval import IntervalMatrix
from .zero_exclusion import (
    _GROW,
    _U,
    _contour,
    _disk_product,
    _disk_reciprocal,
    centre_is_stable,
    matrix_norm_bound,
    modal_basis,
    modal_enclosure,
)

__all__ = ["WorstCaseDiskMargin", "disk_gain_phase", "disk_margins_at", "worst_case_disk_margin"]


def disk_gain_phase(alpha: float, skew: float = 0.0) -> tuple[float, float, float]:
    """(lower gain factor, upper gain factor, phase margin [rad]) of the disk D(alpha, skew),
    as the margins module computes them for a nominal loop (its real-axis points, clamped at 0
    and infinite beyond the disk's pole, and the phase of its unit-modulus points)."""
    from ..margins import _disk_gain_interval, _disk_phase_margin

    lo, hi = _disk_gain_interval(alpha, skew)
    return lo, hi, math.radians(_disk_phase_margin(alpha, skew))


# ---------------------------------------------------------------------------- floating point
def _boundary_points(discrete: bool, points: int, span: float | None = None) -> np.ndarray:
    if discrete:
        return np.linspace(0.0, math.pi, points)
    top = max(span or 1.0, 1.0) * 1e3
    return np.concatenate([[0.0], np.logspace(-4, math.log10(top), points - 1)])


def _g_at(F: np.ndarray, b: np.ndarray, c: np.ndarray, z: np.ndarray) -> np.ndarray:
    """g(z) = c' (z I - F)^-1 b for one loop (F (s, s), b (s,)) at many z."""
    s = F.shape[0]
    M = z[:, None, None] * np.eye(s) - F
    with np.errstate(all="ignore"):
        y = np.linalg.solve(M, np.broadcast_to(b.astype(complex), (len(z), s))[..., None])[..., 0]
    return y @ c


def _peak(F, b, c, discrete: bool, skew: float, points: int = 1024, refine: bool = True):
    """(alpha, boundary coordinate of the peak, g there) of one loop in floating point: the
    peak of |g + (1 + skew)/2| on a grid, refined by a bounded scalar search."""
    from scipy.optimize import minimize_scalar

    h = 0.5 * (1.0 + skew)
    span = float(np.max(np.abs(np.linalg.eigvals(F)))) if not discrete else None
    t = _boundary_points(discrete, points, span)

    def z_of(t):
        return np.exp(1j * t) if discrete else 1j * t

    values = np.abs(_g_at(F, b, c, z_of(t)) + h)
    values = np.where(np.isfinite(values), values, np.inf)
    i = int(np.argmax(values))
    best_t, best = t[i], values[i]
    if refine and math.isfinite(best):
        a, bb = t[max(i - 1, 0)], t[min(i + 1, len(t) - 1)]
        if bb > a:
            res = minimize_scalar(lambda x: -abs(_g_at(F, b, c, z_of(np.array([x])))[0] + h),
                                  bounds=(a, bb), method="bounded", options={"xatol": 1e-10 * (1 + bb)})
            if -res.fun > best:
                best_t, best = float(res.x), -float(res.fun)
    g = _g_at(F, b, c, z_of(np.array([best_t])))[0]
    return (1.0 / best if best > 0 else math.inf), float(best_t), complex(g)


def disk_margins_at(family, points: np.ndarray, skew: float = 0.0, grid: int = 1024,
                    refine: bool = True, point: str = "plant input") -> np.ndarray:
    """The disk margin (skew ``skew``) of ``family``'s loop broken at ``point`` at each point, in
    floating point (0 where the loop is unstable): the peak on ``grid`` boundary points,
    ``refine``d by a scalar search (a coarse grid can only overestimate the margin)."""
    from .box import measure

    points = np.atleast_2d(points)
    F = family.matrices(points)
    b, c = family.loop_point(points, points, point)
    stable = measure(F, family.discrete) < 0
    out = np.zeros(len(points))
    for j in np.flatnonzero(stable):
        out[j] = _peak(F[j], b.mid[j, :, 0], c, family.discrete, skew, grid, refine)[0]
    return out


# ---------------------------------------------------------------------------- disk arithmetic
def _sum_disks(c: np.ndarray, r: np.ndarray, axis: int):
    """Sum of disks along ``axis``, the floating-point sum's rounding added."""
    total = c.sum(axis=axis)
    m = c.shape[axis]
    # the radii's own sum rounds by up to (m - 1) u of it: inflated by 2 (m + 2) u
    return total, ((r.sum(axis=axis) + (m + 2) * 4 * _U * np.abs(c).sum(axis=axis))
                   * (1 + 2 * (m + 2) * _U) * _GROW)


def _solve(XT: IntervalMatrix, A: IntervalMatrix, rhs: IntervalMatrix, z_centre: np.ndarray,
           z_radius: np.ndarray):
    """For each boundary disk of z: (ok, y centre, y radius) with ``ok`` where every pivot of
    the elimination of ``z XT - A`` excludes 0 (so the matrix is nonsingular for every member
    and z of the disk) and then ``(z XT - A)^-1 rhs`` lies in the disks <y centre, y radius>
    (arrays (nz, s)) for every member (``rhs`` a real interval matrix (s, 1)). ``A`` and
    ``rhs`` may also hold one matrix for each disk ((nz, s, s), (nz, s, 1))."""
    s = A.mid.shape[-1]
    nz = len(z_centre)
    zc = np.asarray(z_centre, dtype=complex)[:, None, None]
    zr = np.asarray(z_radius, dtype=float)[:, None, None]
    Am, Ar = (A.mid, A.rad) if A.mid.ndim == 3 else (A.mid[None], A.rad[None])
    prod_c, prod_r = _disk_product(zc, zr, XT.mid[None].astype(complex), XT.rad[None])
    c = prod_c - Am
    r = (prod_r + Ar + 4 * _U * np.abs(c)) * _GROW
    c, r = c.copy(), r.copy()
    bc = np.broadcast_to(rhs.mid[..., 0].astype(complex), (nz, s)).copy()
    br = np.broadcast_to(rhs.rad[..., 0], (nz, s)).copy()
    inv_c = np.ones((nz, s), dtype=complex)
    inv_r = np.zeros((nz, s))
    ok = np.ones(nz, dtype=bool)
    for k in range(s):
        pc, pr = c[:, k, k], r[:, k, k]
        good = np.abs(pc) * (1 - 8 * _U) > pr
        ok &= good
        if not ok.any():
            break
        pc = np.where(good, pc, 1.0)
        pr = np.where(good, pr, 0.0)
        inv_c[:, k], inv_r[:, k] = _disk_reciprocal(pc, pr)
        ok &= np.isfinite(inv_r[:, k])
        if k == s - 1:
            break
        lc, lr = _disk_product(c[:, k + 1:, k], r[:, k + 1:, k], inv_c[:, k, None], inv_r[:, k, None])
        uc, ur = _disk_product(lc[:, :, None], lr[:, :, None], c[:, None, k, k + 1:],
                               r[:, None, k, k + 1:])
        new = c[:, k + 1:, k + 1:] - uc
        r[:, k + 1:, k + 1:] = (r[:, k + 1:, k + 1:] + ur + 4 * _U * np.abs(new)) * _GROW
        c[:, k + 1:, k + 1:] = new
        vc, vr = _disk_product(lc, lr, bc[:, k, None], br[:, k, None])
        newb = bc[:, k + 1:] - vc
        br[:, k + 1:] = (br[:, k + 1:] + vr + 4 * _U * np.abs(newb)) * _GROW
        bc[:, k + 1:] = newb
    yc = np.zeros((nz, s), dtype=complex)
    yr = np.zeros((nz, s))
    for k in reversed(range(s)):
        ac, ar = bc[:, k], br[:, k]
        if k < s - 1:
            pc_, pr_ = _disk_product(c[:, k, k + 1:], r[:, k, k + 1:], yc[:, k + 1:], yr[:, k + 1:])
            sc, sr = _sum_disks(pc_, pr_, axis=1)
            ac = ac - sc
            ar = (ar + sr + 4 * _U * np.abs(ac)) * _GROW
        yc[:, k], yr[:, k] = _disk_product(ac, ar, inv_c[:, k], inv_r[:, k])
    return ok, yc, yr


def _dot(row: IntervalMatrix, yc: np.ndarray, yr: np.ndarray):
    """row y for a real interval row (1, s) and disk vectors y (nz, s): disks (nz,)."""
    pc, pr = _disk_product(row.mid[0][None, :].astype(complex), row.rad[0][None, :], yc, yr)
    return _sum_disks(pc, pr, axis=1)


class _CellLoops:
    """A batch of parameter cells' loops in modal coordinates: each cell's enclosure ``A`` (and
    ``rhs`` = X b), its centre point's ``A0`` (``rhs0``), the parts X dF/dp_i T over the cell
    and the half widths ``r`` (cells, n); b must not depend on the parameters for the centred
    form (``exact_b``)."""

    def __init__(self, XT, A, rhs, A0, rhs0, parts, r, row, exact_b: bool):
        self.XT, self.A, self.rhs, self.A0, self.rhs0 = XT, A, rhs, A0, rhs0
        self.parts, self.r, self.row, self.exact_b = parts, r, row, exact_b

    def g_bound(self, owner: np.ndarray, zc, zr, h: float):
        """(ok, upper bound of |g + h|) for each boundary disk over its ``owner`` cell: the
        smaller of the direct enclosure (elimination over the cell) and the centred form
        g(p_c, z) + sum_i dg/dp_i (cell, z) [-r_i, r_i], dg/dp_i = w' (X dF/dp_i T) y with
        y = (z XT - A)^-1 X b and w' = row (z XT - A)^-1 over the cell (b fixed)."""
        A, rhs = self.A[owner], self.rhs[owner]
        ok, yc, yr = _solve(self.XT, A, rhs, zc, zr)
        gc, gr = _dot(self.row, yc, yr)
        with np.errstate(invalid="ignore", over="ignore"):
            bound = (np.abs(gc + h) * (1 + 8 * _U) + gr) * _GROW
            if self.exact_b and ok.any():
                ok0, y0c, y0r = _solve(self.XT, self.A0[owner], self.rhs0[owner], zc, zr)
                g0c, g0r = _dot(self.row, y0c, y0r)
                okw, wc, wr = _solve(self.XT.T, A.T, self.row.T, zc, zr)
                spread = np.zeros(len(zc))
                for i, part in enumerate(self.parts):
                    # (X dF/dp_i T) y, then w' of it
                    qc_, qr_ = _disk_product(part.mid[owner].astype(complex), part.rad[owner],
                                             yc[:, None, :], yr[:, None, :])
                    qc, qr = _sum_disks(qc_, qr_, axis=2)
                    dc_, dr_ = _disk_product(wc, wr, qc, qr)
                    dc, dr = _sum_disks(dc_, dr_, axis=1)
                    spread = spread + (np.abs(dc) * (1 + 8 * _U) + dr) * self.r[owner, i]
                centred = (np.abs(g0c + h) * (1 + 8 * _U) + g0r + spread * _GROW) * _GROW
                bound = np.where(ok0 & okw, np.minimum(bound, centred), bound)
        return ok, bound

    def passes(self, owner, zc, zr, h: float, limit: float) -> np.ndarray:
        """Where the boundary disks are proved: nonsingular and |g + h| < limit."""
        ok, bound = self.g_bound(owner, zc, zr, h)
        return ok & np.isfinite(bound) & (bound < limit * (1 - 8 * _U))


# ---------------------------------------------------------------------------- the result
@dataclass
class WorstCaseDiskMargin:
    """Bounds ``lower <= alpha_wc <= upper`` on the worst disk margin at ``at`` over the box
    scaled by ``scale`` (like MATLAB's ``wcdiskmargin``)."""

    keys: tuple
    scale: float
    skew: float
    lower: float                      # certified (0: nothing proved)
    upper: float                      # attained at ``point``
    point: dict                       # the worst parameter point found
    frequency_rad_s: float            # of the peak at ``point``
    destabilizing_gain: float         # |f| of the factor that destabilizes ``point``'s loop
    destabilizing_phase_deg: float    # arg f
    discrete: bool
    seconds: float
    sub_boxes: int
    attempts: list = field(default_factory=list)
    sensitivity: dict = field(default_factory=dict)   # d alpha / d(p / half width) at the centre
    nominal: float = math.nan         # the disk margin at the box centre
    at: str = "plant input"           # where the loop is broken

    @property
    def gap(self) -> float:
        return (self.upper - self.lower) / self.upper if self.upper > 0 else math.inf

    def margins(self, alpha: float) -> dict:
        lo, hi, phase = disk_gain_phase(alpha, self.skew)
        return {"disk_margin": alpha,
                "gain_margin_lower_db": 20 * math.log10(lo) if lo > 0 else -math.inf,
                "gain_margin_upper_db": 20 * math.log10(hi) if math.isfinite(hi) else math.inf,
                "phase_margin_deg": math.degrees(phase)}

    def statement(self) -> str:
        proved = (f"proved: every robot of the box scaled by {self.scale:g} has a disk margin at "
                  f"the {self.at} (skew {self.skew:g}) of at least {self.lower:.4g}, and its loop is "
                  "stable (zero exclusion in complex disk arithmetic with outward rounding)"
                  if self.lower > 0 else "nothing proved")
        point = ", ".join(f"{k} = {v:.6g}" for k, v in self.point.items())
        if not self.upper > 0:
            return f"{proved}; the loop is unstable at {point} (no disk margin there)."
        if not math.isfinite(self.upper):
            return f"{proved}; no finite disk margin found (the loop is not sensitive at this point)."
        return (f"{proved}; attained: {self.upper:.4g} at {point} (peak at "
                f"{self.frequency_rad_s:.4g} rad/s; the factor {self.destabilizing_gain:.4g} at "
                f"{self.destabilizing_phase_deg:.4g} deg destabilizes it).")

    def to_dict(self) -> dict:
        def finite(x):
            return x if isinstance(x, (int, float)) and math.isfinite(x) else None

        return {"keys": list(self.keys), "at": self.at, "scale": self.scale, "skew": self.skew,
                "lower": self.lower, "upper": finite(self.upper), "gap": finite(self.gap),
                "worst_point": self.point, "frequency_rad_s": finite(self.frequency_rad_s),
                "destabilizing_factor": {"gain": finite(self.destabilizing_gain),
                                         "phase_deg": finite(self.destabilizing_phase_deg)},
                "lower_margins": {k: finite(v) for k, v in self.margins(self.lower).items()},
                "upper_margins": {k: finite(v) for k, v in self.margins(self.upper).items()},
                "nominal_disk_margin": finite(self.nominal),
                "sensitivity": self.sensitivity, "discrete": self.discrete,
                "seconds": self.seconds, "sub_boxes": self.sub_boxes, "attempts": self.attempts,
                "statement": self.statement()}


# ---------------------------------------------------------------------------- the search
def _scaled_box(family, scale: float):
    lo = np.nextafter(family.centre - scale * family.half_width, -np.inf)
    hi = np.nextafter(family.centre + scale * family.half_width, np.inf)
    return lo, hi


def _upper_bound(family, scale: float, skew: float, seed: int, samples: int, local_starts: int,
                 point: str):
    """(alpha, point): the least disk margin found at points of the scaled box."""
    import itertools

    from scipy.optimize import minimize

    lo, hi = family.centre - scale * family.half_width, family.centre + scale * family.half_width
    n = len(lo)
    corners = np.array(list(itertools.product(*zip(lo, hi)))) if n <= 10 else np.zeros((0, n))
    rng = np.random.default_rng(seed)
    points = np.vstack([family.centre[None], corners, lo + (hi - lo) * rng.random((samples, n))])
    alphas = disk_margins_at(family, points, skew, point=point)
    order = np.argsort(alphas)
    best_x, best = points[order[0]].copy(), float(alphas[order[0]])
    span = np.where(hi > lo, hi - lo, 1.0)
    for start in points[order[:local_starts]]:
        if best <= 0.0:
            break

        def objective(u):
            return float(disk_margins_at(family, (lo + span * np.clip(u, 0, 1))[None], skew,
                                         point=point)[0])

        res = minimize(objective, (start - lo) / span, method="Nelder-Mead",
                       options={"xatol": 1e-4, "fatol": 1e-6 * max(best, 1e-9), "maxfev": 60 * n})
        if res.fun < best:
            best, best_x = float(res.fun), lo + span * np.clip(res.x, 0, 1)
    return best, best_x


def _attempt(family, scale: float, skew: float, target: float, basis, max_boxes: int,
             deadline: float, point: str, boundary_cells: int = 64, max_boundary_cells: int = 512):
    """Try to prove a disk margin of ``target`` over the scaled box: (proved, sub-boxes,
    a cell centre whose floating-point margin is below the target or None)."""
    n = len(family.centre)
    discrete = family.discrete
    h = 0.5 * (1.0 + skew)
    limit = 1.0 / target
    lo0, hi0 = _scaled_box(family, scale)
    Xi, Ti, XT, rows = basis
    if discrete:
        span, tail_ok = math.pi, True
    else:
        norm = matrix_norm_bound(family, lo0, hi0)
        b_box, c = family.loop_point(lo0[None], hi0[None], point)
        cb = float(np.sum(np.abs(c))) * float(np.max(b_box.magnitude())) * (1 + 2 * (len(c) + 4) * _U)
        span = norm + max(norm, 100.0 * cb, 1.0)
        tail = cb / ((span - norm) * (1 - 8 * _U))
        tail_ok = (h + tail) * (1 + 8 * _U) < limit
    if not tail_ok:
        return False, 0, None
    edges = np.linspace(0.0, span, boundary_cells + 1)
    queue = [(lo0, hi0, (edges[:-1], edges[1:]))]
    examined = 0
    while queue:
        if examined >= max_boxes or time.perf_counter() > deadline:
            return False, examined, None
        take, queue = queue[:32], queue[32:]
        lo = np.array([t[0] for t in take])
        hi = np.array([t[1] for t in take])
        examined += len(take)
        centres = 0.5 * (lo + hi)
        below = disk_margins_at(family, centres, skew, grid=256, refine=False, point=point) < target
        if below.any():
            return False, examined, centres[int(np.argmax(below))]
        modal, parts, r = modal_enclosure(family, Xi, Ti, lo, hi)
        modal0, _, _ = modal_enclosure(family, Xi, Ti, centres, centres)
        b, _ = family.loop_point(lo, hi, point)
        b0, _ = family.loop_point(centres, centres, point)
        loops = _CellLoops(XT, modal, Xi @ b, modal0, Xi @ b0, parts, r, rows,
                           bool(np.all(b.rad == 0)))
        failing = _refine(discrete, loops, [item[2] for item in take], h, limit, max_boundary_cells)
        for j, cells in enumerate(failing):
            if cells is None:
                continue
            size = [float(np.max(parts[i][j].magnitude())) * r[j, i] for i in range(n)]
            d = int(np.argmax(size))
            m = 0.5 * (lo[j, d] + hi[j, d])
            left_hi, right_lo = hi[j].copy(), lo[j].copy()
            left_hi[d], right_lo[d] = m, m
            queue += [(lo[j], left_hi, cells), (right_lo, hi[j], cells)]
    return True, examined, None


def _refine(discrete: bool, loops: _CellLoops, cells: list, h: float, limit: float,
            max_cells: int) -> list:
    """As :func:`.zero_exclusion._refine` with the sensitivity bound as the test, for a batch
    of parameter cells at once: for each, None when all its boundary cells are proved, else
    the boundary cells (lo, hi) that fail at their centre (the parameter cell must be split)
    or were left when ``max_cells`` ran out."""
    owner = np.concatenate([np.full(len(c[0]), j) for j, c in enumerate(cells)])
    a = np.concatenate([c[0] for c in cells])
    b = np.concatenate([c[1] for c in cells])
    total = np.zeros(len(cells), dtype=int)
    stuck = [([], []) for _ in cells]
    while len(a):
        np.add.at(total, owner, 1)
        centre = 0.5 * (a + b)
        half = np.nextafter(np.maximum(b - centre, centre - a), np.inf)   # about the rounded centre
        ok = loops.passes(owner, *_contour(discrete, centre, half), h, limit)
        a, b, centre, owner = a[~ok], b[~ok], centre[~ok], owner[~ok]
        if not len(a):
            break
        point_ok = loops.passes(owner, *_contour(discrete, centre, np.zeros_like(centre)), h, limit)
        over = total[owner] > max_cells
        for j in np.unique(owner[~point_ok | over]):
            keep = (owner == j) & (~point_ok | over)
            stuck[j][0].append(a[keep])
            stuck[j][1].append(b[keep])
        go = point_ok & ~over
        a, b, centre, owner = a[go], b[go], centre[go], owner[go]
        a, b, owner = np.concatenate([a, centre]), np.concatenate([centre, b]), np.concatenate([owner, owner])
    return [None if not sa else (np.concatenate(sa), np.concatenate(sb)) for sa, sb in stuck]


def worst_case_disk_margin(family, scale: float = 1.0, skew: float = 0.0, tolerance: float = 0.05,
                           seconds: float = 60.0, max_boxes: int = 20000, seed: int = 0,
                           samples: int = 64, local_starts: int = 2,
                           point: str = "plant input") -> WorstCaseDiskMargin:
    """Bounds on the worst disk margin of ``family``'s loop broken at ``point`` (``plant
    input`` or ``sensor NAME``, :meth:`~.families.IdealFamily.loop_point`) over its box scaled
    by ``scale`` (the module docstring): the upper bound first, then proofs of targets between 0
    and it (the first at ``upper / (1 + tolerance)``, then by bisection) until the gap is within
    ``tolerance``, ``max_boxes`` sub-boxes in all or ``seconds`` are spent."""
    if not hasattr(family, "loop_point"):
        raise ValueError("model: the worst-case disk margin is implemented for the ideal model "
                         "(its loop as a rank-one term at each point)")
    family.loop_point(family.centre[None], family.centre[None], point)   # names a bad point
    if not -1.0 <= skew <= 1.0:
        raise ValueError(f"skew: got {skew}, use -1 .. 1")
    if not 0.0 < scale <= family.max_scale:
        raise ValueError(f"scale: got {scale}, use 0 .. {family.max_scale:.4g} (the parameters' ranges)")
    start = time.perf_counter()
    deadline = start + seconds
    upper, worst = _upper_bound(family, scale, skew, seed, samples, local_starts, point)
    nominal = float(disk_margins_at(family, family.centre[None], skew, point=point)[0])
    attempts, lower, sub_boxes = [], 0.0, 0
    if 0 < upper < math.inf and centre_is_stable(family):
        F0 = family.matrices(family.centre[None])[0]
        T, X = modal_basis(F0, family.discrete)
        Xi, Ti = IntervalMatrix(X), IntervalMatrix(T)
        XT = Xi @ Ti
        _, c = family.loop_point(family.centre[None], family.centre[None], point)
        rows = IntervalMatrix(c[None, :]) @ Ti
        if np.max(np.abs(XT.mid - np.eye(len(T))) + XT.rad) <= 0.5:
            lo_t, hi_t = 0.0, upper
            target = upper / (1.0 + tolerance)
            while sub_boxes < max_boxes and time.perf_counter() < deadline:
                left = deadline - time.perf_counter()
                proved, examined, below = _attempt(family, scale, skew, target, (Xi, Ti, XT, rows),
                                                   max(1, (max_boxes - sub_boxes) // 3),
                                                   time.perf_counter() + left / 3, point)
                sub_boxes += examined
                attempts.append({"target": target, "proved": proved, "sub_boxes": examined})
                if proved:
                    lower = lo_t = target
                else:
                    hi_t = target
                    if below is not None:
                        alpha = float(disk_margins_at(family, below[None], skew, point=point)[0])
                        if alpha < upper:
                            upper, worst = alpha, below
                            hi_t = min(hi_t, upper)
                if upper <= 0 or (hi_t - lo_t) <= tolerance * upper:
                    break
                target = 0.5 * (lo_t + hi_t) if lo_t > 0 else hi_t / 4.0
    alpha, t_peak, g = math.inf, math.nan, complex(math.nan)
    if upper > 0:
        F = family.matrices(worst[None])[0]
        b, c = family.loop_point(worst[None], worst[None], point)
        alpha, t_peak, g = _peak(F, b.mid[0, :, 0], c, family.discrete, skew)
    found = np.isfinite(g) and g != 0
    f = 1.0 + 1.0 / g if found else complex(math.nan, math.nan)
    frequency = t_peak * family.rate_hz if family.discrete and math.isfinite(t_peak) else t_peak
    h = 1e-4
    sens = {}
    if nominal > 0:
        for i, key in enumerate(family.keys):
            e = np.zeros(len(family.keys))
            e[i] = h * family.half_width[i]
            plus, minus = disk_margins_at(family, np.array([family.centre + e, family.centre - e]), skew,
                                          point=point)
            sens[key] = float((plus - minus) / (2 * h))
        sens = dict(sorted(sens.items(), key=lambda kv: -abs(kv[1])))
    return WorstCaseDiskMargin(tuple(family.keys), scale, skew, lower, upper,
                               {k: float(v) for k, v in zip(family.keys, worst)}, frequency,
                               abs(f) if found else math.nan,
                               math.degrees(np.angle(f)) if found else math.nan, family.discrete,
                               time.perf_counter() - start, sub_boxes, attempts, sens, nominal,
                               point)
