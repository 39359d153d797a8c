"""Stability margins at every loop-breaking point, of any linear loop broken at one signal.

A loop is broken at a signal (:class:`~edubal_drake.analysis.models.as_run.BrokenLoop`):
``x+ = A x + B w, s = C x + D w`` (or ``x_dot = ...`` when continuous), where
``s`` is the signal computed upstream of the cut and ``w`` the value used
downstream; the loop closes with ``w = s``. The loop transfer function in the
negative-feedback convention is ``L = -(C (zI - A)^-1 B + D)``. A cut may
carry several samples per frame (a fast signal lifted to a slower frame):
then ``L`` is a matrix and its eigenvalues are the loop's characteristic
loci.

Every margin is defined by a *constant scalar perturbation* ``c`` at the cut,
``w = c s``, and computed from the closed loop it gives,
``A + c B (I - c D)^-1 C``:

* ``gain_margin_lower``/``_upper``: the interval (k_lo, k_hi) around 1 of
  real gains c = k with a stable loop (the plant is open-loop unstable, so
  reducing the gain destabilizes too): a scan of k and bisection of the
  eigenvalues.
* ``phase_margin_deg``: the smallest rotation phi, either way, for which
  c = e^(j phi) destabilizes the loop (for a SISO LTI loop the classical
  phase margin at the worst gain crossover); ``phase_crossover_frequency``
  is the frequency of the closed-loop eigenvalue that reaches the stability
  boundary there (folded into the frame's Nyquist band for a lifted loop).
* ``delay_margin_samples``: the largest whole number of extra samples of
  the cut signal that the loop tolerates (a delay line at the cut, exact);
  ``delay_margin_s``: for a single-rate loop the smallest lag phi / omega
  over every unit-circle crossing as the rotation grows to 360 deg (the
  classical delay margin); for a lifted fast signal the whole-sample value
  times its period (a lower bound).
* ``disk_margin`` (alpha, skew sigma): the largest disk of complex gains
  c = (1 + (1 - sigma) delta / 2) / (1 - (1 + sigma) delta / 2), |delta| <= alpha,
  that keeps the loop stable, from the characteristic loci on a frequency
  grid (refined locally) that includes both ends of the axis exactly:
  frequency 0 (or its limit, at a pole there) and infinity (L = -D) for a
  continuous loop, the Nyquist frequency for a sampled one, so the reported
  alpha is never above the infimum over the axis; for a SISO loop it is
  python-control's ``disk_margins``. ``disk_margin_frequency`` is where the
  minimum is (``inf``: the limit at infinity). The disk-based gain and phase
  margins follow from alpha (the lower gain clamped at 0 once the disk
  reaches it, alpha >= 2 / (1 - sigma)).

Everything is gated by nominal stability: an unstable closed loop has
``stable = False`` and all margins zero, instead of numbers that look
healthy. Unbounded margins are ``inf`` in Python and ``null`` in JSON.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from ..jsonout import strict_json
from ..linearize import LinearModel

INF = math.inf

__all__ = ["LoopMargins", "MarginReport", "loop_margins", "broken_loop_margins", "analyse_margins",
           "analyse_model_margins", "analyse_controller_margins", "multiloop_disk_margin",
           "multiloop_disk_margin_at", "lti_margins",
           "ideal_loops", "analyse_as_run_margins", "frequency_grid", "closed_loop_stable",
           "loop_response", "SENSOR_LOOPS", "IDEAL_POINTS", "state_feedback_ideal_model"]


@dataclass
class LoopMargins:
    """Margins of one broken loop (see the module docstring). Frequencies in rad/s.

    ``inf`` marks an unbounded margin (``null`` in :meth:`to_dict`).
    """

    loop: str
    stable: bool
    gain_margin_lower: float
    gain_margin_upper: float
    phase_margin_deg: float
    phase_crossover_frequency: float
    delay_margin_s: float
    delay_margin_samples: float | None
    disk_margin: float
    disk_gain_margin_lower: float
    disk_gain_margin_upper: float
    disk_phase_margin_deg: float
    sample_period: float = 0.0
    disk_margin_frequency: float = math.nan

    @property
    def gain_margin_lower_db(self) -> float:
        """Lower gain margin in dB (negative; -inf when any gain reduction is tolerated)."""
        return 20 * math.log10(self.gain_margin_lower) if self.gain_margin_lower > 0 else -INF

    @property
    def gain_margin_upper_db(self) -> float:
        """Upper gain margin in dB (positive, inf when unbounded)."""
        return 20 * math.log10(self.gain_margin_upper) if math.isfinite(self.gain_margin_upper) \
            else INF

    def to_dict(self) -> dict:
        """Strict-JSON mapping (unbounded margins are None; a ``disk_margin_frequency`` of None
        is the limit at infinite frequency of a continuous loop)."""
        d = asdict(self)
        d["gain_margin_lower_db"] = self.gain_margin_lower_db
        d["gain_margin_upper_db"] = self.gain_margin_upper_db
        return strict_json(d)


@dataclass
class MarginReport:
    """Margins of every loop-breaking point of one model of one controller.

    Attributes
    ----------
    model : str
        ``"ideal"`` (the paper's linear model, sampled at the controller rate
        with its compute delay) or ``"as_run"`` (:mod:`~edubal_drake.analysis.models.as_run`).
    sampled : bool
    period : float or None
        Controller period [s].
    delay_samples : int
        The controller's compute delay [samples].
    loops : list of LoopMargins
    multiloop_disk_margin : float or None
        Disk margin with the four signals the controller reads perturbed at once.
    multiloop_disk_margin_frequency : float
        The frequency of its worst case [rad/s] (``inf``: the limit at infinity; ``nan``:
        not computed).
    """

    sampled: bool
    period: float | None
    delay_samples: int
    loops: list
    multiloop_disk_margin: float | None
    multiloop_disk_gain_margin: tuple | None
    multiloop_disk_phase_margin_deg: float | None
    skew: float
    model: str = "ideal"
    multiloop_disk_margin_frequency: float = math.nan

    def loop(self, name: str) -> LoopMargins:
        """The margins at the loop-breaking point ``name``."""
        for loop in self.loops:
            if loop.loop == name:
                return loop
        raise KeyError(f"no loop-breaking point {name!r} in the {self.model} model; "
                       f"use one of {', '.join(lp.loop for lp in self.loops)}")

    def worst(self, field: str) -> float:
        """Minimum of ``field`` over the loops."""
        return min(getattr(loop, field) for loop in self.loops)

    def to_dict(self) -> dict:
        """Strict-JSON mapping."""
        return strict_json({
            "model": self.model, "sampled": self.sampled, "period": self.period,
            "delay_samples": self.delay_samples, "skew": self.skew,
            "loops": [loop.to_dict() for loop in self.loops],
            "multiloop_disk_margin": self.multiloop_disk_margin,
            "multiloop_disk_margin_frequency": self.multiloop_disk_margin_frequency,
            "multiloop_disk_gain_margin": self.multiloop_disk_gain_margin,
            "multiloop_disk_phase_margin_deg": self.multiloop_disk_phase_margin_deg})


# ----------------------------------------------------------------------------- the engine
def _closed(loop, c) -> np.ndarray:
    """Closed-loop matrix with the constant gain ``c`` at the cut (w = c s)."""
    m = loop.D.shape[0]
    return loop.A + c * loop.B @ np.linalg.solve(np.eye(m) - c * loop.D, loop.C)


def _instability(A: np.ndarray, dt: float) -> float:
    """Spectral radius - 1 (sampled) or spectral abscissa (continuous): < 0 is stable."""
    eig = np.linalg.eigvals(A)
    return float(np.max(np.abs(eig)) - 1.0) if dt else float(np.max(eig.real))


def _closed_batch(loop, cs: np.ndarray) -> np.ndarray:
    """Closed-loop matrices for many constant gains at once, shape (len(cs), n, n)."""
    cs = np.asarray(cs)
    m = loop.D.shape[0]
    M = np.eye(m)[None] - cs[:, None, None] * loop.D[None]
    gain = np.linalg.solve(M, np.broadcast_to(loop.C, (len(cs), *loop.C.shape)))
    return loop.A[None] + cs[:, None, None] * (loop.B[None] @ gain)


def _instability_batch(mats: np.ndarray, dt: float) -> np.ndarray:
    """:func:`_instability` of a stack of matrices (one batched eigenvalue call)."""
    eig = np.linalg.eigvals(mats)
    return np.abs(eig).max(axis=1) - 1.0 if dt else eig.real.max(axis=1)


def _stable(loop, c=1.0) -> bool:
    return _instability(_closed(loop, c), loop.dt) < -1e-12


def _bisect(f_stable, a: float, b: float, iterations: int = 50) -> float:
    """Boundary between a (stable) and b (unstable) of a scalar parameter."""
    for _ in range(iterations):
        m = 0.5 * (a + b)
        a, b = (m, b) if f_stable(m) else (a, m)
    return 0.5 * (a + b)


def _gain_margins(loop, points: int = 400, extra=()) -> tuple[float, float]:
    def stable_at(logk):
        return _stable(loop, math.exp(logk))

    upper, lower = INF, 0.0
    grid = np.linspace(0.0, math.log(1e4), points)
    extra = np.log([c for c in extra if 1e-4 <= c <= 1e4 and c != 1.0])
    for sign in (1.0, -1.0):
        near = sign * extra[sign * extra > 0]
        near = np.concatenate([near - 0.002, near, near + 0.002])
        logs = sign * np.unique(np.concatenate([grid, near[near > 0]]))
        unstable = _instability_batch(_closed_batch(loop, np.exp(logs[1:])), loop.dt) >= -1e-12
        if unstable.any():
            i = int(np.argmax(unstable))  # the first unstable grid point
            edge = math.exp(_bisect(stable_at, logs[i], logs[i + 1]))
            upper, lower = (edge, lower) if sign > 0 else (upper, edge)
    return lower, upper


def _boundary_frequency(A: np.ndarray, dt: float) -> float:
    """Frequency of the eigenvalue closest to the stability boundary [rad/s]."""
    eig = np.linalg.eigvals(A)
    if dt:
        lam = eig[np.argmin(np.abs(np.abs(eig) - 1.0))]
        return abs(math.atan2(lam.imag, lam.real)) / dt
    lam = eig[np.argmin(np.abs(eig.real))]
    return abs(lam.imag)


def _phase_scan(loop, points: int = 721, extra=()):
    """Rotations phi in (0, 2 pi) where c = e^(-j phi) moves an eigenvalue across the boundary.

    Returns the list of (phi, frequency) of every crossing, in order of phi.
    """
    def measure(phi):
        return _instability(_closed(loop, np.exp(-1j * phi)), loop.dt)

    # A real loop's stability is symmetric in +-phi: scan [0, pi], mirror the crossings.
    near = np.array([min(x, 2 * math.pi - x) for x in extra])
    near = np.concatenate([near - 0.002, near, near + 0.002])
    phis = np.unique(np.concatenate([np.linspace(0.0, math.pi, points // 2 + 1),
                                     near[(near > 0) & (near < math.pi)]]))
    values = _instability_batch(_closed_batch(loop, np.exp(-1j * phis)), loop.dt)
    crossings = []
    for i in range(1, len(phis)):
        if (values[i - 1] < 0) != (values[i] < 0):
            a, b = phis[i - 1], phis[i]
            sa = values[i - 1] < 0
            for _ in range(44):
                m = 0.5 * (a + b)
                if (measure(m) < 0) == sa:
                    a = m
                else:
                    b = m
            phi = 0.5 * (a + b)
            w = _boundary_frequency(_closed(loop, np.exp(-1j * phi)), loop.dt)
            crossings += [(phi, w), (2 * math.pi - phi, w)]
    return sorted(crossings)


def _delay_line_stable(loop, d: int) -> bool:
    """Stability with ``d`` extra samples of delay at the cut (a delay line, exact)."""
    if d == 0:
        return _stable(loop)
    m = loop.D.shape[0]
    n = loop.A.shape[0]
    # Sequence [z (d old samples), s (m new samples)]; w = seq[:m], z+ = seq[m:].
    E = np.eye(d + m)
    Pz, Ps = E[:m, :d], E[:m, d:]
    Rz, Rs = E[m:, :d], E[m:, d:]
    # s = C x + D w = C x + D (Pz z + Ps s)  ->  s = (I - D Ps)^-1 (C x + D Pz z)
    Minv = np.linalg.inv(np.eye(m) - loop.D @ Ps)
    Sx, Sz = Minv @ loop.C, Minv @ loop.D @ Pz
    Wx, Wz = Ps @ Sx, Pz + Ps @ Sz
    top = np.hstack([loop.A + loop.B @ Wx, loop.B @ Wz])
    bottom = np.hstack([Rs @ Sx, Rz + Rs @ Sz])
    return _instability(np.vstack([top, bottom]), loop.dt) < -1e-12 if n + d else True


class _Response:
    """G(omega) = C (zI - A)^-1 B + D of a broken loop (L = -G), fast at many frequencies.

    The complex Schur form A = U T U* (computed once, numerically stable for any A) turns
    every solve into a back substitution with the triangular zI - T, done for all
    frequencies at once: O(n^2) per frequency instead of O(n^3).
    """

    def __init__(self, loop):
        from scipy.linalg import schur

        self.loop = loop
        self.z_of = (lambda w: np.exp(1j * w * loop.dt)) if loop.dt else (lambda w: 1j * w)
        T, U = schur(loop.A.astype(complex), output="complex")
        self.T, self.UB, self.CU = T, U.conj().T @ loop.B, loop.C @ U
        self.poles = np.diag(T).copy()

    def __call__(self, omega) -> np.ndarray:
        """G at each frequency, shape (len(omega), m, m)."""
        omega = np.atleast_1d(np.asarray(omega, dtype=float))
        z = self.z_of(omega)
        T, n = self.T, self.T.shape[0]
        X = np.empty((len(z), n, self.UB.shape[1]), dtype=complex)
        with np.errstate(divide="ignore", invalid="ignore"):
            for i in range(n - 1, -1, -1):
                rest = T[i, i + 1:] @ X[:, i + 1:, :] if i < n - 1 else 0.0
                X[:, i, :] = (self.UB[i][None, :] + rest) / (z - T[i, i])[:, None]
        return self.CU[None] @ X + self.loop.D[None]

    def at(self, w: float) -> np.ndarray:
        """G at one frequency (one dense solve: cheaper than the batched path for one point)."""
        loop = self.loop
        z = complex(self.z_of(np.array([w]))[0])
        X = np.linalg.solve(z * np.eye(loop.A.shape[0]) - loop.A, loop.B.astype(complex))
        return loop.C @ X + loop.D

    def siso(self, w: float) -> complex:
        """G at one frequency of a single-channel cut."""
        return complex(self.at(w)[0, 0])


def loop_response(loop, omega: np.ndarray) -> np.ndarray:
    """L(e^(j omega dt)) (or L(j omega)) at each frequency, shape (len(omega), m, m)."""
    if loop.A.shape[0] == 0:
        return np.broadcast_to(-loop.D, (len(np.atleast_1d(omega)), *loop.D.shape)).astype(complex)
    return -_Response(loop)(omega)


def _disk_alphas(L_eigs: np.ndarray, skew: float) -> np.ndarray:
    """Smallest disk size |delta| of the destabilizing gains c = -1/lambda, per row of loci:
    |1 + lambda| / |(1 + sigma) / 2 - (1 - sigma) lambda / 2| (the SISO 1 / |S + (sigma - 1) / 2|),
    exact at lambda = 0 (a strictly proper loop at infinite frequency: 2 / (1 + sigma)) and at
    an infinite lambda (a pole on the axis: the limit 2 / (1 - sigma))."""
    lam = np.asarray(L_eigs)
    finite = np.isfinite(lam)
    safe = np.where(finite, lam, 0.0)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        a = np.abs(1.0 + safe) / np.abs(0.5 * (1 + skew) - 0.5 * (1 - skew) * safe)
    limit = 2.0 / (1.0 - skew) if skew < 1 else INF
    a = np.where(finite, a, limit)
    a = np.where(np.isnan(a), INF, a)
    return a.min(axis=-1)


def _has_pole_at_zero_frequency(response: "_Response", dt: float) -> bool:
    """Whether the loop has a pole at s = 0 (z = 1), where its response is infinite."""
    at = 1.0 if dt else 0.0
    return bool(np.any(np.abs(response.poles - at) < 1e-10))


def _with_axis_ends(omega: np.ndarray, response: _Response, dt: float,
                    tail_points: int) -> np.ndarray:
    """``omega`` from 0 (exactly, unless a pole sits there: then from just above it) and, for
    a continuous loop, on to 1e6 times its top in ``tail_points`` log steps (infinity itself
    is the callers'); a sampled grid already ends at the Nyquist frequency."""
    start = [1e-9] if _has_pole_at_zero_frequency(response, dt) else [0.0, 1e-9]
    top = omega[-1] if omega.size else 1.0
    tail = [] if dt else np.geomspace(top, 1e6 * top, tail_points)
    return np.unique(np.concatenate([start, omega, tail]))


def _loop_grid(loop, response: _Response, points: int) -> np.ndarray:
    """The frequency grid placed once from the loop's poles, over the whole axis
    (:func:`_with_axis_ends`; a sampled loop's band also evenly, to its Nyquist frequency)."""
    omega = frequency_grid(np.diag(response.poles), loop.dt, points=points, cluster=60)
    if loop.dt:
        omega = np.concatenate([omega, np.linspace(0.0, math.pi / loop.dt, 800)[1:]])
    return _with_axis_ends(omega, response, loop.dt, 120)


def _disk_at_infinity(loop, skew: float) -> float:
    """alpha at infinite frequency of a continuous loop (L = -D there); inf for a sampled one
    (its band ends at the Nyquist frequency, which the grid holds)."""
    if loop.dt:
        return INF
    return float(_disk_alphas(np.linalg.eigvals(-loop.D)[None], skew)[0])


def _disk_margin(loop, skew: float, response: _Response | None = None,
                 omega: np.ndarray | None = None, G: np.ndarray | None = None
                 ) -> tuple[float, float]:
    """(alpha, the frequency of the minimum [rad/s], inf for the limit at infinity)."""
    from scipy.optimize import minimize_scalar

    response = response or _Response(loop)
    if omega is None:
        omega = _loop_grid(loop, response, 1500)
        G = response(omega)
    with np.errstate(invalid="ignore"):
        loci = (-G[:, 0, :1] if G.shape[1] == 1 else _eigvals_or_inf(-G))   # (N, m)
    values = _disk_alphas(loci, skew)

    def alpha(w):
        return float(_disk_alphas(np.linalg.eigvals(-response.at(w))[None], skew)[0])

    k = int(np.argmin(values))
    best, where = float(values[k]), float(omega[k])
    for i in np.argsort(values)[:3]:
        lo = omega[max(i - 1, 0)]
        hi = omega[min(i + 1, len(omega) - 1)]
        if hi > lo:
            res = minimize_scalar(alpha, bounds=(lo, hi), method="bounded",
                                  options={"xatol": 1e-10 * max(hi, 1.0)})
            if float(res.fun) < best:
                best, where = float(res.fun), float(res.x)
    at_infinity = _disk_at_infinity(loop, skew)
    if at_infinity <= best:
        best, where = at_infinity, INF
    return best, where


def _eigvals_or_inf(G: np.ndarray) -> np.ndarray:
    """Eigenvalues of each matrix of a stack; a matrix with a non-finite entry (a pole on the
    axis) gets infinite ones."""
    bad = ~np.all(np.isfinite(G), axis=(-2, -1))
    out = np.full(G.shape[:-1], INF, dtype=complex)
    if (~bad).any():
        out[~bad] = np.linalg.eigvals(G[~bad])
    return out


def _siso_crossings(f, omega: np.ndarray, values: np.ndarray) -> list:
    """Frequencies where ``f`` (a real function of omega, ``values`` on the grid) changes sign,
    each refined by Brent's method."""
    from scipy.optimize import brentq

    out = []
    sign = np.sign(values)
    for i in np.nonzero(sign[:-1] * sign[1:] < 0)[0]:
        a, b = omega[i], omega[i + 1]
        fa, fb = f(a), f(b)
        if fa * fb > 0:  # the grid's batched values and f differ in the last digits at a root
            out.append(a if abs(fa) < abs(fb) else b)
            continue
        out.append(brentq(f, a, b, xtol=1e-13 * max(b, 1e-9), rtol=1e-15, maxiter=200))
    # Exact zeros on the grid: one point per run of them (a function that is zero all along,
    # like the response to a signal the law does not read, has no crossings).
    zero = values == 0.0
    if zero.any() and not zero.all():
        edges = np.diff(np.concatenate([[0], zero.astype(int), [0]]))
        for start, stop in zip(np.nonzero(edges == 1)[0], np.nonzero(edges == -1)[0]):
            out.append(float(omega[(start + stop - 1) // 2]))
    return out


def _siso_margins(loop, max_delay_samples: int):
    """Gain, phase, delay and disk margins of a single-channel cut from its frequency response
    on a grid placed once; the edges confirmed by closed-loop eigenvalues where it matters.

    Returns (lower, upper, pm_deg, w_pm, delay_s, delay_samples, response, omega, G), or None
    when a confirmation fails (the caller then scans the eigenvalues).
    """
    response = _Response(loop)
    omega = _loop_grid(loop, response, 1500)
    G = response(omega)
    g = G[:, 0, 0]
    # Gain: c (real) destabilizes where c G = 1 with G real: c = 1 / G at the real-axis
    # crossings, at omega = 0 and at the band's top (sampled) or infinity (continuous: G = D).
    ws = _siso_crossings(lambda w: response.siso(w).imag, omega, g.imag)
    reals = [response.siso(w).real for w in ws] + ([g[0].real] if np.isfinite(g[0]) else [])
    if loop.dt:
        reals.append(response.siso(math.pi / loop.dt).real)
    elif loop.D.size and loop.D[0, 0] != 0:
        reals.append(float(loop.D[0, 0]))
    with np.errstate(divide="ignore"):
        gains = sorted({1.0 / x for x in reals if x != 0.0})
    upper, lower = INF, 0.0
    for c in (c for c in gains if 1.0 < c <= 1e4):
        if not _stable(loop, c * (1 + 1e-7)):
            upper = c
            break
    for c in (c for c in reversed(gains) if 1e-4 <= c < 1.0):
        if not _stable(loop, c * (1 - 1e-7)):
            lower = c
            break
    if (upper < INF and not _stable(loop, 1.0 + 0.999 * (upper - 1.0))) or (
            lower > 0 and not _stable(loop, 1.0 - 0.999 * (1.0 - lower))):
        return None  # an edge the grid missed: let the eigenvalue scan decide
    # No edge found is a claim too: the eigenvalues at a few gains out to the scan's limits.
    probes = ([*(np.geomspace(1.05, 1e4, 10) if upper == INF else [])]
              + [*(np.geomspace(1e-4, 0.95, 10) if lower == 0.0 else [])])
    if probes and np.any(_instability_batch(_closed_batch(loop, np.array(probes)), loop.dt)
                         >= -1e-12):
        return None
    # Phase: a rotation c = e^(-j phi) destabilizes where G = e^(j phi), |G| = 1.
    magnitude = np.log(np.maximum(np.abs(g), 1e-300))
    unit = _siso_crossings(lambda w: math.log(max(abs(response.siso(w)), 1e-300)), omega, magnitude)
    phases = [(float(np.angle(response.siso(w))) % (2 * math.pi), w) for w in unit]
    if phases:
        pm_rad, w_pm = min((min(phi, 2 * math.pi - phi), w) for phi, w in phases)
        pm = math.degrees(pm_rad)
        # A delay tau rotates G by e^(-j omega tau): the lag phi / omega with phi = arg G in (0, 2 pi).
        lags = [(phi if phi > 0 else 2 * math.pi) / w for phi, w in phases if w > 0]
        delay_phase = min(lags) if lags else INF
    else:
        pm, w_pm, delay_phase = INF, math.nan, INF
        rotations = np.exp(-1j * np.radians(np.linspace(5.0, 180.0, 12)))
        if np.any(_instability_batch(_closed_batch(loop, rotations), loop.dt) >= -1e-12):
            return None  # no unit-gain crossing on the grid, yet a rotation destabilizes
    if not loop.dt:
        return lower, upper, pm, w_pm, delay_phase, None, response, omega, G
    # Whole samples of delay: the first lag phi / (omega dt) that the delay line reaches,
    # confirmed by the delay line's eigenvalues.
    lags = [(phi if phi > 0 else 2 * math.pi) / (w * loop.dt) for phi, w in phases if w > 0]
    d = math.ceil(min(lags)) - 1 if lags else max_delay_samples
    d = min(max(d, 0), max_delay_samples)
    if d < max_delay_samples:
        if not (_delay_line_stable(loop, d) and not _delay_line_stable(loop, d + 1)):
            d = _delay_search(loop, max_delay_samples)
    elif not _delay_line_stable(loop, d):
        d = _delay_search(loop, max_delay_samples)
    samples = float(d) if d < max_delay_samples else INF
    return lower, upper, pm, w_pm, delay_phase, samples, response, omega, G


def _loci_candidates(response: _Response, G: np.ndarray) -> tuple[list, list]:
    """Where the characteristic loci (eigenvalues of G = -L on the grid) come close to the real
    axis (the gains c = 1 / lambda) and to the unit circle (the rotations arg lambda): extra
    points for the eigenvalue scans, so that a narrow window between grid points is sampled."""
    loci = np.linalg.eigvals(G).ravel()
    loci = loci[np.isfinite(loci) & (np.abs(loci) > 1e-12)]
    real = loci[(np.abs(loci.imag) < 0.02 * np.abs(loci)) & (loci.real > 0)]
    logs = np.log(1.0 / real.real)
    unit = loci[np.abs(np.abs(loci) - 1.0) < 0.02]
    phis = np.angle(unit) % (2 * math.pi)
    # The exact values, one per 0.005 bin (neighbours along a locus say the same thing).
    _, first = np.unique(np.round(logs / 0.005), return_index=True)
    _, first_phi = np.unique(np.round(phis / 0.005), return_index=True)
    return list(np.exp(logs[first])), list(phis[first_phi])


def _delay_search(loop, max_delay_samples: int) -> int:
    d = 0
    while d < max_delay_samples and _delay_line_stable(loop, d + 1):
        d += 1
    return d


def _disk_gain_interval(dm: float, skew: float) -> tuple[float, float]:
    """Disk-based gain margin interval.

    [(2 - (1 - s) a) / (2 + (1 + s) a), (2 + (1 - s) a) / (2 - (1 + s) a)], the lower end
    clamped at 0 (the disk reaches the origin at a = 2 / (1 - s): every gain reduction down to
    0 is in it) and the upper end inf once the disk is unbounded (a >= 2 / (1 + s)).
    """
    lower = max(0.0, (2 - (1 - skew) * dm) / (2 + (1 + skew) * dm)) if math.isfinite(dm) else 0.0
    den = 2 - (1 + skew) * dm
    upper = (2 + (1 - skew) * dm) / den if den > 0 else INF
    return lower, upper


def broken_loop_margins(loop, skew: float = 0.0, max_delay_samples: int = 60) -> LoopMargins:
    """Margins of a loop broken at one point (see the module docstring), gated by nominal stability.

    Parameters
    ----------
    loop : BrokenLoop
        The loop, lifted to its frame (:meth:`AsRunModel.broken` or :func:`ideal_loops`).
    skew : float
        Disk-margin skew sigma (0 balanced, 1 sensitivity S, -1 complementary T).
    max_delay_samples : int
        The delay-line search stops here (the margin is reported as at least this).
    """
    sample_period = loop.sample_period or loop.dt
    if not _stable(loop):
        return LoopMargins(loop.name, False,
                           1.0, 1.0, 0.0, math.nan, 0.0, 0.0 if loop.dt else None, 0.0, 1.0, 1.0,
                           0.0, sample_period)
    fast = _siso_margins(loop, max_delay_samples) if loop.D.shape == (1, 1) else None
    if fast is not None:
        lower, upper, pm, w_pm, delay_s, delay_samples, response, omega, G = fast
        if loop.dt and loop.samples != 1 and delay_samples is not None:
            delay_s = delay_samples * sample_period
        dm, w_dm = _disk_margin(loop, skew, response, omega, G)
    else:
        response = _Response(loop)
        omega = _loop_grid(loop, response, 1500)
        G = response(omega)
        lower, upper, pm, w_pm, delay_s, delay_samples = _scanned_margins(
            loop, max_delay_samples, sample_period, _loci_candidates(response, G))
        dm, w_dm = _disk_margin(loop, skew, response, omega, G)
    dlo, dhi = _disk_gain_interval(dm, skew)
    return LoopMargins(
        loop=loop.name, stable=True, gain_margin_lower=lower, gain_margin_upper=upper,
        phase_margin_deg=pm, phase_crossover_frequency=w_pm, delay_margin_s=delay_s,
        delay_margin_samples=delay_samples, disk_margin=dm, disk_gain_margin_lower=dlo,
        disk_gain_margin_upper=dhi, disk_phase_margin_deg=_disk_phase_margin(dm, skew),
        sample_period=sample_period, disk_margin_frequency=w_dm)


def _scanned_margins(loop, max_delay_samples: int, sample_period: float, candidates):
    """Gain, phase and delay margins by scans of the closed-loop eigenvalues (any cut), on
    coarse grids plus the points of ``candidates`` (:func:`_loci_candidates`)."""
    lower, upper = _gain_margins(loop, 100, candidates[0])
    crossings = _phase_scan(loop, 181, candidates[1])
    if crossings:
        # Stability is symmetric in +-phi for a real loop: the margin is the nearest crossing.
        pm_rad, w_pm = min(((phi if phi <= math.pi else 2 * math.pi - phi), w)
                           for phi, w in crossings)
        pm = math.degrees(pm_rad)
        lags = [phi / w for phi, w in crossings if w > 0]
        delay_phase = min(lags) if lags else INF
    else:
        pm, w_pm, delay_phase = INF, math.nan, INF
    delay_s, delay_samples = _scanned_delay(loop, max_delay_samples, sample_period, delay_phase)
    return lower, upper, pm, w_pm, delay_s, delay_samples


def _scanned_delay(loop, max_delay_samples: int, sample_period: float, delay_phase: float):
    """(delay margin [s], [samples]) by the delay line (sampled) or the phase lag (continuous)."""
    if not loop.dt:
        return delay_phase, None
    d = _delay_search(loop, max_delay_samples)
    delay_samples = float(d) if d < max_delay_samples else INF
    return (delay_phase if loop.samples == 1 else delay_samples * sample_period), delay_samples


# ----------------------------------------------------------------------------- models
def closed_loop_stable(A: np.ndarray, B: np.ndarray, K: np.ndarray, dt: float, gain: float = 1.0) -> bool:
    """Stability of x+ or x_dot = (A - gain B K) x (continuous when dt = 0)."""
    eig = np.linalg.eigvals(A - gain * B @ K)
    return bool(np.all(np.abs(eig) < 1 - 1e-12)) if dt else bool(np.all(eig.real < -1e-12))


def frequency_grid(A: np.ndarray, dt: float, points: int = 4000, cluster: int = 200) -> np.ndarray:
    """Frequencies placed from the loop's poles: log-spaced plus ``cluster`` points around
    each |pole| (from 0.8 to 1.25 times it)."""
    eig = np.linalg.eigvals(A)
    if dt:
        with np.errstate(divide="ignore"):
            mags = np.abs(np.log(eig[np.abs(eig) > 1e-12].astype(complex))) / dt
        top = math.pi / dt
    else:
        mags = np.abs(eig)
        top = None
    mags = mags[np.isfinite(mags) & (mags > 1e-6)]
    lo = (mags.min() if mags.size else 1.0) / 100.0
    hi = top if top is not None else (mags.max() if mags.size else 1.0) * 100.0
    base = np.geomspace(lo, hi, points)
    clusters = [m * np.geomspace(0.8, 1.25, cluster) for m in np.unique(np.round(mags, 9))]
    grid = np.unique(np.concatenate([base, *clusters]))
    return grid[(grid > 0) & (grid <= hi)]


#: Names of the measured-state cuts, in the paper's state order.
SENSOR_LOOPS = ("sensor phi", "sensor phi_dot", "sensor theta", "sensor theta_dot")
#: The ideal model's points in reports (the controller output has the plant input's margins).
IDEAL_POINTS = ("plant input", *SENSOR_LOOPS)


def state_feedback_ideal_model(model: LinearModel, K: np.ndarray, period: float | None = None,
                               delay_samples: int = 0):
    """The ideal model (:class:`~edubal_drake.analysis.models.as_run.IdealModel`) of a state-feedback row.

    K: 4 gains (u = -K x), or 4 + delay_samples with the delayed inputs (a
    delay-augmented discrete design, the law's memory of its own outputs).
    """
    from ..controllers.state_feedback import state_feedback_law
    from .models.as_run import IdealModel

    K = np.asarray(K, dtype=float).ravel()
    if period is None and (len(K) != 4 or delay_samples):
        raise ValueError("K: a continuous loop takes a 4-entry K and no delay")
    law = state_feedback_law(K, delay_samples, period or 0.0)
    return IdealModel(np.asarray(model.A), np.asarray(model.B), law, delay_samples)


def ideal_loops(model: LinearModel, K: np.ndarray, period: float | None = None,
                delay_samples: int = 0) -> list:
    """The ideal state-feedback loop broken at the plant input and at each measured state."""
    ideal = state_feedback_ideal_model(model, K, period, delay_samples)
    return [ideal.broken(name) for name in IDEAL_POINTS]


def loop_margins(name: str, A, B, K, dt: float, skew: float = 0.0) -> LoopMargins:
    """Margins of the loop L = K (sI - A)^-1 B (or discrete with dt), gated by nominal stability."""
    from .models.as_run import BrokenLoop

    # L = K (zI - A)^-1 B  <=>  s = -K x, x+ = A x + B w.
    loop = BrokenLoop(name, np.atleast_2d(A), np.atleast_2d(B), -np.asarray(K).reshape(1, -1),
                      np.zeros((1, 1)), dt, 1, dt)
    return broken_loop_margins(loop, skew)


def _scaled_norm(M: np.ndarray, logd: np.ndarray) -> float:
    """sigma_max(D M D^-1), D = diag(exp(logd))."""
    d = np.exp(logd)
    return float(np.linalg.norm((d[:, None] * M) / d[None, :], 2))


def _perron_log_scaling(M: np.ndarray) -> np.ndarray:
    """log D of the Perron-Frobenius scaling of |M| (a stack (..., m, m) or one matrix):
    d_i = sqrt(y_i / x_i) with x, y the right and left Perron vectors (the classical starting
    point of the D-scaled mu bound)."""
    A = np.abs(M) + 1e-300
    w, V = np.linalg.eig(A)
    k = np.argmax(w.real, axis=-1)
    x = np.abs(np.take_along_axis(V, k[..., None, None], axis=-1)[..., 0])
    w, U = np.linalg.eig(np.swapaxes(A, -1, -2))
    k = np.argmax(w.real, axis=-1)
    y = np.abs(np.take_along_axis(U, k[..., None, None], axis=-1)[..., 0])
    tiny = 1e-12 * np.maximum(x.max(axis=-1), y.max(axis=-1))[..., None] + 1e-300
    return 0.5 * (np.log(y + tiny) - np.log(x + tiny))


def _scaled_norms(Ms: np.ndarray, logd: np.ndarray) -> np.ndarray:
    """sigma_max(D M D^-1) of every matrix of a stack."""
    d = np.exp(logd)
    return np.linalg.norm((d[:, :, None] * Ms) / d[:, None, :], 2, axis=(1, 2))


def multiloop_disk_margin(loop, skew: float = 0.0, points: int = 300) -> float:
    """Multi-loop disk margin of a loop broken at several channels at once (a diagonal
    perturbation); :func:`multiloop_disk_margin_at` also says at which frequency."""
    return multiloop_disk_margin_at(loop, skew, points)[0]


def multiloop_disk_margin_at(loop, skew: float = 0.0, points: int = 300
                             ) -> tuple[float, float]:
    """(multi-loop disk margin, the frequency of its worst case [rad/s]) of a loop broken at
    several channels at once (a diagonal perturbation).

    1 / max_w mu(S + (skew - 1)/2 I), S = (I + L)^-1, L = -(C (zI - A)^-1 B + D): each
    channel perturbed by its own complex disk, so the relevant norm is the
    structured singular value mu. Its standard upper bound min_D sigma_max(D M D^-1)
    over positive diagonal D is used (Perron-Frobenius scaling at every frequency,
    L-BFGS over log D where it matters), which keeps the result a lower bound on the
    margin; 0 when the nominal loop is unstable. The grid holds both ends of the axis:
    frequency 0 (or just above a pole there) and infinity (continuous: G = D) or the
    Nyquist frequency (sampled).
    """
    from scipy.optimize import minimize

    if not _stable(loop):
        return 0.0, math.nan
    m = loop.D.shape[0]
    response = _Response(loop)
    omega = _with_axis_ends(frequency_grid(np.diag(response.poles), loop.dt, points=points,
                                           cluster=60), response, loop.dt, 40)
    eye = np.eye(m)
    G = response(omega)
    if not loop.dt:  # infinity: G = D, kept last with frequency inf
        omega = np.concatenate([omega, [INF]])
        G = np.concatenate([G, loop.D[None].astype(complex)])
    Ms = np.linalg.inv(eye[None] - G) + 0.5 * (skew - 1) * eye[None]
    sigma = np.linalg.norm(Ms, 2, axis=(1, 2))
    # Any positive diagonal D gives an upper bound sigma_max(D M D^-1) of mu, so the margin
    # stays a lower bound whatever D is: the Perron-Frobenius scaling of |M| at every
    # frequency (cheap, near optimal), then L-BFGS over log D from it where the bound is
    # largest, until the next frequency's bound cannot raise the maximum.
    logd_pf = _perron_log_scaling(Ms)
    bounds = np.minimum(sigma, _scaled_norms(Ms, logd_pf))
    # The peaks between grid points: the Perron bound maximized locally around the largest few.
    from scipy.optimize import minimize_scalar

    def scaled_M(w):
        M = np.linalg.inv(eye - response.at(w)) + 0.5 * (skew - 1) * eye
        return M, _perron_log_scaling(M)

    def pf_bound(w):
        M, logd = scaled_M(w)
        return min(np.linalg.norm(M, 2), _scaled_norm(M, logd))

    extra = []
    for i in np.argsort(-bounds)[:3]:
        lo, hi = omega[max(i - 1, 0)], omega[min(i + 1, len(omega) - 1)]
        if hi > lo and math.isfinite(hi):
            res = minimize_scalar(lambda w: -pf_bound(w), bounds=(lo, hi), method="bounded",
                                  options={"xatol": 1e-9 * max(hi, 1.0)})
            extra.append(res.x)
    if extra:
        more = [scaled_M(w) for w in extra]
        Ms = np.concatenate([Ms, np.array([M for M, _ in more])])
        omega = np.concatenate([omega, extra])
        logd_pf = np.concatenate([logd_pf, np.array([d for _, d in more])])
        bounds = np.minimum(np.linalg.norm(Ms, 2, axis=(1, 2)), _scaled_norms(Ms, logd_pf))
    worst, where = 0.0, math.nan
    for k in np.argsort(-bounds):
        if bounds[k] <= worst:
            break
        M = Ms[k]
        if m > 1:
            res = minimize(lambda x: _scaled_norm(M, np.concatenate([[0.0], x])),
                           logd_pf[k][1:] - logd_pf[k][0], method="L-BFGS-B",
                           bounds=[(-20, 20)] * (m - 1))
            value = min(res.fun, bounds[k])
        else:
            value = bounds[k]
        if value > worst:
            worst, where = value, float(omega[k])
    return (1.0 / worst, where) if worst > 0 else (INF, math.nan)


def _disk_phase_margin(alpha: float, skew: float) -> float:
    """Disk-based phase margin [deg] of disk margin alpha and skew sigma.

    The disk meets the real axis at gamma_min = (1 - a (1 - s) / 2) / (1 + a (1 + s) / 2) and
    gamma_max = (1 + a (1 - s) / 2) / (1 - a (1 + s) / 2); it meets the unit circle at the phase
    phi with cos(phi) = (1 + gamma_min gamma_max) / (gamma_min + gamma_max) (the formula of
    python-control's ``disk_margins``).
    """
    g_min = (1 - 0.5 * alpha * (1 - skew)) / (1 + 0.5 * alpha * (1 + skew))
    den = 1 - 0.5 * alpha * (1 + skew)
    if den <= 0:
        return 90.0
    g_max = (1 + 0.5 * alpha * (1 - skew)) / den
    c = (1 + g_min * g_max) / (g_min + g_max)
    return math.inf if abs(c) >= 1 else math.degrees(math.acos(c))


def analyse_model_margins(model, skew: float = 0.0, points=None, name: str = "ideal",
                          period: float | None = None, delay_samples: int = 0) -> MarginReport:
    """Margins of a linear loop model at every loop-breaking point, plus the multi-loop disk margin.

    ``model`` is any model with ``broken(point)`` and ``points``
    (:class:`~edubal_drake.analysis.models.as_run.IdealModel`,
    :class:`~edubal_drake.analysis.models.as_run.AsRunModel`); the multi-loop disk
    margin perturbs the four signals the controller reads at once.
    """
    from .models.as_run import MULTILOOP_CUT

    results = [broken_loop_margins(model.broken(point), skew) for point in (points or model.points)]
    dm, w_dm = (multiloop_disk_margin_at(model.broken(MULTILOOP_CUT), skew) if results[0].stable
                else (0.0, math.nan))
    multi = (dm, _disk_gain_interval(dm, skew), _disk_phase_margin(dm, skew)) if dm else \
        (0.0, (1.0, 1.0), 0.0)
    return MarginReport(period is not None, period, delay_samples, results, multi[0], multi[1],
                        multi[2], skew, model=name, multiloop_disk_margin_frequency=w_dm)


def lti_margins(L, skew: float = 0.0, max_delay_samples: int = 60) -> MarginReport:
    """Margins of the negative-feedback loop ``u = -L u`` of any square python-control LTI
    loop transfer function ``L`` (``StateSpace`` or ``TransferFunction``, continuous or
    with its sample time), as MATLAB's ``diskmargin(L)`` and ``allmargin`` report them.

    Returns a :class:`MarginReport` (model ``"lti"``) whose ``loops`` are the channels broken
    one at a time with the others closed ("channel 1", ...; "L" for a SISO loop) and whose
    multi-loop disk margin perturbs every channel at once (for a SISO loop it is the loop's).
    """
    import control

    from .models.as_run import BrokenLoop

    sys = control.ss(L)
    if sys.ninputs != sys.noutputs:
        raise ValueError(f"L: {sys.noutputs} outputs and {sys.ninputs} inputs; a loop transfer "
                         "function is square (outputs fed back to the inputs)")
    if sys.dt is True:
        raise ValueError("L: a discrete system without its sample time (dt=True); give dt")
    dt = float(sys.dt or 0.0)
    A, B, C, D = (np.asarray(M, dtype=float) for M in (sys.A, sys.B, sys.C, sys.D))
    if not (np.all(np.isfinite(A)) and np.all(np.isfinite(B)) and np.all(np.isfinite(C))
            and np.all(np.isfinite(D))):
        raise ValueError("L: non-finite entries in its state-space matrices")
    m = D.shape[0]
    # Cut at the inputs: w = u downstream, s = -y = -(C x + D w) upstream, closed by w = s.
    full = BrokenLoop("all channels", A, B, -C, -D, dt, 1, dt)
    names = ["L"] if m == 1 else [f"channel {i + 1}" for i in range(m)]
    loops = [broken_loop_margins(_one_channel(full, i, name), skew, max_delay_samples)
             for i, name in enumerate(names)]
    if m == 1:
        dm, w_dm = loops[0].disk_margin, loops[0].disk_margin_frequency
    else:
        dm, w_dm = multiloop_disk_margin_at(full, skew) if _stable(full) else (0.0, math.nan)
    multi = (dm, _disk_gain_interval(dm, skew), _disk_phase_margin(dm, skew)) if dm else \
        (0.0, (1.0, 1.0), 0.0)
    return MarginReport(bool(dt), dt or None, 0, loops, multi[0], multi[1], multi[2], skew,
                        model="lti", multiloop_disk_margin_frequency=w_dm)


def _one_channel(loop, i: int, name: str):
    """Channel ``i`` of a loop broken at all channels, the others closed (w_o = s_o)."""
    from .models.as_run import BrokenLoop

    m = loop.D.shape[0]
    if m == 1:
        return BrokenLoop(name, loop.A, loop.B, loop.C, loop.D, loop.dt, 1, loop.dt)
    o = [j for j in range(m) if j != i]
    N = np.linalg.inv(np.eye(m - 1) - loop.D[np.ix_(o, o)])
    Bi, Bo = loop.B[:, [i]], loop.B[:, o]
    Ci, Co = loop.C[[i], :], loop.C[o, :]
    Dii, Dio, Doi = loop.D[np.ix_([i], [i])], loop.D[np.ix_([i], o)], loop.D[np.ix_(o, [i])]
    return BrokenLoop(name, loop.A + Bo @ N @ Co, Bi + Bo @ N @ Doi, Ci + Dio @ N @ Co,
                      Dii + Dio @ N @ Doi, loop.dt, 1, loop.dt)


def analyse_margins(model: LinearModel, K: np.ndarray, period: float | None = None,
                    delay_samples: int = 0, skew: float = 0.0) -> MarginReport:
    """Margins of the ideal state-feedback loop at every loop-breaking point, continuous or sampled.

    Parameters
    ----------
    model : LinearModel
        The paper's linear model (from :func:`~edubal_drake.linearize.linearize_servo_plant`).
    K : array
        State-feedback gain, u = -K x (4 entries; 4 + delay for a delay-augmented discrete design).
    period : float, optional
        Controller sample time [s]; ``None`` for the continuous loop.
    delay_samples : int
        Compute delay in samples (sampled loop only).
    skew : float
        Disk-margin skew sigma (0 balanced, 1 sensitivity S, -1 complementary T).
    """
    ideal = state_feedback_ideal_model(model, K, period, delay_samples)
    return analyse_model_margins(ideal, skew, IDEAL_POINTS, "ideal", period, delay_samples)


def analyse_controller_margins(params, controller, skew: float = 0.0) -> dict:
    """Margins of a designed controller on both models: ``{"ideal": report, "as_run": report}``."""
    from .models.as_run import as_run_model, ideal_model

    return {
        "ideal": analyse_model_margins(ideal_model(params, controller), skew, IDEAL_POINTS, "ideal",
                                       controller.period, controller.delay_samples),
        "as_run": analyse_as_run_margins(as_run_model(params, controller), controller, skew),
    }


def analyse_as_run_margins(as_run, controller, skew: float = 0.0, points=None) -> MarginReport:
    """Margins of the as-run model (:class:`~edubal_drake.analysis.models.as_run.AsRunModel`)
    at its points."""
    return analyse_model_margins(as_run, skew, points, "as_run", controller.period,
                                 controller.delay_samples)
