"""Stability margins of EduBal's state-feedback loops, continuous and sampled-data.

The loop is the paper's linear model x_dot = A x + B u with state feedback
u = -K x (the firmware measures all four states: encoders and IMU). Loops
are broken one at a time:

* at the plant input: L(s) = K (sI - A)^-1 B;
* at measured state i: the feedback of x_i is cut while the other channels
  stay closed, L_i(s) = K_i e_i^T (sI - A + B K_(-i))^-1 B,

and, for the sampled-data loop, the same with the ZOH-sampled model at the
controller rate, optionally with a d-sample compute delay (z^-d at the cut).

For every broken loop (:class:`LoopMargins`):

* ``gain_margin_lower``/``_upper``: the interval (k_lo, k_hi) around 1 of
  loop gains k for which the closed loop stays stable. The plant is open-loop
  unstable, so reducing the gain destabilizes too. Candidates come from the
  negative-real-axis crossings of the frequency response; each interval is
  confirmed by the eigenvalues of the closed loop with gain k.
* ``phase_margin_deg`` at each gain crossover |L| = 1: the smallest phase
  rotation, either way, that puts the crossing on -1; the minimum over the
  crossovers is reported with its frequency.
* ``delay_margin``: min over crossovers of (the lag that reaches -1) /
  omega [s], i.e. PM / omega where the crossing lies above -180 deg and
  (360 deg - |PM|) / omega where it lies below; a valid lower bound on the
  tolerable extra loop delay, also in controller samples.
* ``disk_margin`` (alpha) and the disk-based gain and phase margins, from
  python-control's ``disk_margins`` with skew sigma; multi-loop disk margins
  use the 4x4 loop at the plant outputs (all channels perturbed at once).

Everything is gated by nominal stability: an unstable closed loop has all
margins zero, instead of numbers that look healthy.

Frequency grids are placed from the loop's own poles and zeros (a decade
below the slowest to a decade above the fastest, densified around each), up
to the Nyquist frequency for sampled loops.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from .linearize import LinearModel

__all__ = ["LoopMargins", "MarginReport", "loop_margins", "analyse_margins", "frequency_grid",
           "closed_loop_stable"]


@dataclass
class LoopMargins:
    """Margins of one broken loop (see the module docstring). Frequencies in rad/s."""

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

    @property
    def gain_margin_lower_db(self) -> float:
        """Lower gain margin in dB (negative)."""
        return 20 * math.log10(self.gain_margin_lower) if self.gain_margin_lower > 0 else -math.inf

    @property
    def gain_margin_upper_db(self) -> float:
        """Upper gain margin in dB (positive, inf when unbounded)."""
        return 20 * math.log10(self.gain_margin_upper) if math.isfinite(self.gain_margin_upper) \
            else math.inf

    def to_dict(self) -> dict:
        d = asdict(self)
        d["gain_margin_lower_db"] = self.gain_margin_lower_db
        d["gain_margin_upper_db"] = self.gain_margin_upper_db
        return d


@dataclass
class MarginReport:
    """Margins of all loops of one controller, plus the multi-loop disk margin."""

    sampled: bool
    period: float | None
    delay_samples: int
    loops: list
    multiloop_disk_margin: float
    multiloop_disk_gain_margin: tuple
    multiloop_disk_phase_margin_deg: float
    skew: float

    def worst(self, field: str) -> float:
        """Minimum of ``field`` over the loops (the margin the requirement checks)."""
        return min(getattr(loop, field) for loop in self.loops)

    def to_dict(self) -> dict:
        return {"sampled": self.sampled, "period": self.period, "delay_samples": self.delay_samples,
                "skew": self.skew, "loops": [loop.to_dict() for loop in self.loops],
                "multiloop_disk_margin": self.multiloop_disk_margin,
                "multiloop_disk_gain_margin": list(self.multiloop_disk_gain_margin),
                "multiloop_disk_phase_margin_deg": self.multiloop_disk_phase_margin_deg}


# ----------------------------------------------------------------------------- building loops
def _sampled(A, B, period, delay):
    from .design import delay_augment, zoh_discretize

    Ad, Bd = zoh_discretize(A, B, period)
    for _ in range(delay):
        Ad, Bd = delay_augment(Ad, Bd)
    return Ad, Bd


def _loop_systems(model: LinearModel, K: np.ndarray, period: float | None, delay: int):
    """(name, A_cut, B_cut, K_cut, dt) for every loop-breaking point.

    The loop L = K_cut (sI - A_cut)^-1 B_cut (or z for dt > 0) has negative
    feedback u = -L e at the cut. K may carry extra entries for delayed inputs
    (a delay-augmented discrete design); measured-state cuts are on the first
    four entries.
    """
    A, B = model.A, model.B
    n = A.shape[0]
    K = np.asarray(K, dtype=float).reshape(1, -1)
    if period is None:
        if K.shape[1] != n or delay:
            raise ValueError("K: a continuous loop takes a 4-entry K and no delay")
        Ab, Bb, dt = A, B, 0.0
    else:
        Ab, Bb = _sampled(A, B, period, delay)
        dt = period
        if K.shape[1] < Ab.shape[0]:
            K = np.hstack([K, np.zeros((1, Ab.shape[0] - K.shape[1]))])
    loops = [("plant input", Ab, Bb, K)]
    for i, name in enumerate(model.state):
        others = K.copy()
        others[0, i] = 0.0
        Ki = np.zeros_like(K)
        Ki[0, i] = K[0, i]
        loops.append((f"measured {name}", Ab - Bb @ others, Bb, Ki))
    return loops, (Ab, Bb, K, dt)


def closed_loop_stable(A: np.ndarray, B: np.ndarray, K: np.ndarray, dt: float, gain: float = 1.0) -> bool:
    """Stability of x+ or x_dot = (A - gain B K) x (continuous when dt = 0)."""
    eig = np.linalg.eigvals(A - gain * B @ K)
    return bool(np.all(np.abs(eig) < 1 - 1e-12)) if dt else bool(np.all(eig.real < -1e-12))


def frequency_grid(A: np.ndarray, dt: float, points: int = 4000) -> np.ndarray:
    """Frequencies placed from the loop's poles: log-spaced plus clusters around each |pole|."""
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
    clusters = [m * np.geomspace(0.8, 1.25, 200) for m in mags]
    grid = np.unique(np.concatenate([base, *clusters]))
    return grid[(grid > 0) & (grid <= hi)]


def _response(A, B, K, omega, dt):
    s = np.exp(1j * omega * dt) if dt else 1j * omega
    n = A.shape[0]
    out = np.empty(len(omega), dtype=complex)
    for k, sk in enumerate(s):
        out[k] = (K @ np.linalg.solve(sk * np.eye(n) - A, B))[0, 0]
    return out


def _gain_interval(A, B, K, dt, L):
    """(k_lo, k_hi) around 1 with a stable closed loop, from real-axis crossings, confirmed."""
    crossings = []
    sign = np.sign(L.imag)
    idx = np.flatnonzero(np.diff(sign) != 0)
    for i in idx:
        # linear interpolation of the crossing
        t = L.imag[i] / (L.imag[i] - L.imag[i + 1])
        re = L.real[i] + t * (L.real[i + 1] - L.real[i])
        if re < 0:
            crossings.append(-1.0 / re)
    # Low- and high-frequency ends of the Nyquist curve on the real axis.
    for end in (L[0], L[-1]):
        if abs(end.imag) < 1e-9 * max(abs(end), 1e-300) and end.real < 0:
            crossings.append(-1.0 / end.real)
    candidates = sorted({k for k in crossings if k > 0} | {0.0})
    lo, hi = 0.0, math.inf
    for k in candidates:
        if k < 1.0:
            lo = max(lo, k)
        elif k > 1.0:
            hi = min(hi, k)
    # Confirm (the crossings only bound where stability can change).
    def stable(k):
        return closed_loop_stable(A, B, K, dt, k)

    for _ in range(3):
        probe_lo = lo * 1.0001 if lo > 0 else 1e-6
        probe_hi = hi / 1.0001 if math.isfinite(hi) else 1e6
        if stable(probe_lo) and stable(probe_hi):
            break
        # A crossing was missed by the grid: bisect towards 1 on the failing side.
        if not stable(probe_lo):
            a, b = probe_lo, 1.0
            for _ in range(60):
                m = math.sqrt(a * b)
                a, b = (m, b) if not stable(m) else (a, m)
            lo = a
        if not stable(probe_hi):
            a, b = 1.0, probe_hi
            for _ in range(60):
                m = math.sqrt(a * b)
                a, b = (a, m) if not stable(m) else (m, b)
            hi = b
    return lo, hi


def loop_margins(name: str, A, B, K, dt: float, skew: float = 0.0) -> LoopMargins:
    """Margins of the loop L = K (sI - A)^-1 B (or discrete with dt), gated by nominal stability."""
    import control

    if not closed_loop_stable(A, B, K, dt):
        return LoopMargins(name, False, 1.0, 1.0, 0.0, math.nan, 0.0, 0.0 if dt else None,
                           0.0, 1.0, 1.0, 0.0)
    omega = frequency_grid(A, dt)
    L = _response(A, B, K, omega, dt)
    lo, hi = _gain_interval(A, B, K, dt, L)
    mag = np.abs(L)
    cross = np.flatnonzero(np.diff(np.sign(mag - 1.0)) != 0)
    pm, w_pm, delay = math.inf, math.nan, math.inf
    for i in cross:
        t = (1.0 - mag[i]) / (mag[i + 1] - mag[i])
        w = omega[i] + t * (omega[i + 1] - omega[i])
        Lc = L[i] + t * (L[i + 1] - L[i])
        # Phase distance to -180 deg, either way; a delay only adds lag, so it must
        # rotate the crossing by (margin mod 360) to reach -1.
        margin = math.degrees(math.atan2(Lc.imag, Lc.real)) + 180.0
        margin = (margin + 180.0) % 360.0 - 180.0
        if abs(margin) < abs(pm):
            pm, w_pm = abs(margin), w
        delay = min(delay, math.radians(margin % 360.0) / w)
    sys = control.ss(A, B, K, np.zeros((1, 1)), dt if dt else 0)
    dm, dgm, dpm = control.disk_margins(sys, omega, skew=skew)
    dm = float(np.squeeze(dm))
    # Disk gain margin interval [(2 - (1 - s) a) / (2 + (1 + s) a), (2 + (1 - s) a) / (2 - (1 + s) a)].
    lower = (2 - (1 - skew) * dm) / (2 + (1 + skew) * dm)
    upper_den = 2 - (1 + skew) * dm
    upper = (2 + (1 - skew) * dm) / upper_den if upper_den > 0 else math.inf
    return LoopMargins(
        loop=name, stable=True, gain_margin_lower=lo, gain_margin_upper=hi,
        phase_margin_deg=pm if math.isfinite(pm) else math.inf, phase_crossover_frequency=w_pm,
        delay_margin_s=delay, delay_margin_samples=(delay / dt if dt else None),
        disk_margin=dm, disk_gain_margin_lower=lower, disk_gain_margin_upper=upper,
        disk_phase_margin_deg=float(np.squeeze(dpm)))


def _multiloop_disk_margin(A, B, C, omega, dt, skew, scaled: bool = True):
    """Multi-loop disk margin 1 / max_w mu(S + (skew - 1)/2 I), S = (I + L)^-1, L = C (sI - A)^-1 B.

    The perturbation is diagonal (each loop perturbed by its own complex
    disk), so the relevant norm is the structured singular value mu. Its
    standard upper bound min_D sigma_max(D M D^-1) over positive diagonal D is
    used (``scaled``; warm-started L-BFGS over log D at each frequency), which
    keeps the result a valid lower bound on the margin. ``scaled=False``
    gives the unstructured, far more conservative sigma_max bound.
    (python-control's structured value needs slycot, which is not installed.)
    """
    from scipy.optimize import minimize

    n = A.shape[0]
    m = C.shape[0]
    s = np.exp(1j * omega * dt) if dt else 1j * omega
    eye = np.eye(m)
    worst = 0.0
    logd = np.zeros(m - 1)
    for sk in s:
        L = C @ np.linalg.solve(sk * np.eye(n) - A, B)
        M = np.linalg.inv(eye + L) + 0.5 * (skew - 1) * eye
        if not scaled:
            worst = max(worst, np.linalg.norm(M, 2))
            continue

        def bound(x):
            d = np.exp(np.concatenate([[0.0], x]))
            return np.linalg.norm((d[:, None] * M) / d[None, :], 2)

        res = minimize(bound, logd, method="L-BFGS-B", bounds=[(-20, 20)] * (m - 1))
        logd = res.x
        worst = max(worst, min(res.fun, np.linalg.norm(M, 2)))
    return 1.0 / worst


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


def analyse_margins(model: LinearModel, K: np.ndarray, period: float | None = None,
                    delay_samples: int = 0, skew: float = 0.0) -> MarginReport:
    """Margins at every loop-breaking point, continuous (period None) or sampled-data.

    Parameters
    ----------
    model : LinearModel
        The paper's linear model (from :func:`~edubal_drake.analysis.linearize.linearize_servo_plant`).
    K : array
        State-feedback gain, u = -K x (4 entries; 5 for a delay-augmented discrete design).
    period : float, optional
        Controller sample time [s]; ``None`` for the continuous loop.
    delay_samples : int
        Compute delay in samples (sampled loop only).
    skew : float
        Disk-margin skew sigma (0 balanced, 1 sensitivity S, -1 complementary T).
    """

    loops, (Ab, Bb, Kb, dt) = _loop_systems(model, K, period, delay_samples)
    results = [loop_margins(name, A, B, Kl, dt, skew) for name, A, B, Kl in loops]
    if closed_loop_stable(Ab, Bb, Kb, dt):
        # Multi-loop: perturb all four measured channels at once, L_o = diag-cut at the outputs.
        n = model.A.shape[0]
        C = np.zeros((n, Ab.shape[0]))
        C[:, :n] = np.eye(n)
        Kd = np.diag(Kb[0, :n])
        # Outputs y = x (measured states); controller u = -sum_i K_i y_i. Loop at the outputs:
        # L_o = C (sI - A_r)^-1 B [K_1 ... K_n] with A_r carrying the delayed-input feedback.
        A_r = Ab.copy()
        if Ab.shape[0] > n:
            A_r = Ab - Bb @ np.hstack([np.zeros((1, n)), Kb[:, n:]])
        omega = frequency_grid(Ab, dt, points=300)
        dm = _multiloop_disk_margin(A_r, Bb @ np.ones((1, n)) @ Kd, C, omega, dt, skew)
        lower = (2 - (1 - skew) * dm) / (2 + (1 + skew) * dm)
        den = 2 - (1 + skew) * dm
        upper = (2 + (1 - skew) * dm) / den if den > 0 else math.inf
        multi = (dm, (lower, upper), _disk_phase_margin(dm, skew))
    else:
        multi = (0.0, (1.0, 1.0), 0.0)
    return MarginReport(period is not None, period, delay_samples, results, multi[0], multi[1],
                        multi[2], skew)
