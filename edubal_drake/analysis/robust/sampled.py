"""Parametric robustness of any linear controller: Monte Carlo, worst case, stability maps.

The controller is a state-feedback row K (u = -K x) or any linear law
(:class:`~edubal_drake.controllers.base.LinearController`, e.g. from a
:class:`~edubal_drake.controllers.base.DesignedController`): the closed loop
is augmented with the law's state and the compute-delay line. This is the
*ideal* model (the paper's plant with exact states). The linear checks are
batched in numpy: for N parameter samples the closed-form paper matrices
A(p), B(p) (N x 4 x 4, the same formulas that Drake's linearization is
tested against) are built at once, sampled by ZOH (batched
``scipy.linalg.expm``) when a sample rate is given, and the closed loop is
judged by its eigenvalues: the spectral abscissa max Re(lambda) for the
continuous loop, the spectral radius for the sampled one.
``stability_measure`` < 0 means stable in both cases (radius - 1 for sampled
loops).

Uncertain parameters are dotted parameter keys (``robot.l``, ``servo.t_em``,
...) plus ``controller.rate_hz`` and ``controller.delay_samples``, each with
a range (uniform, or the box of the worst-case search) or a normal
distribution.

Long sweeps run in chunks on any ``concurrent.futures.Executor`` (a process
pool, or ``distributed.Client(address).get_executor()`` for a Dask cluster),
with an optional progress callback.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from ...params import Params, copy_params

__all__ = ["Uncertain", "UNCERTAIN_KEYS", "AS_RUN_KEYS", "stability_measure", "monte_carlo",
           "paper_plant_entries",
           "worst_case", "stability_map", "MonteCarloResult", "WorstCaseResult",
           "as_run_stability_measure", "as_run_box_check", "as_run_monte_carlo"]

#: Keys that can be uncertain and the default range used when only a name is given.
UNCERTAIN_KEYS = ("robot.m", "robot.l", "robot.r", "robot.g", "servo.K", "servo.t_em",
                  "controller.rate_hz", "controller.delay_samples")
#: Keys of the as-run model's plant (the rolling dynamics from the URDF); the servo keys
#: describe the ideal model's first-order servo, which the as-run model does not have.
AS_RUN_KEYS = ("robot.m", "robot.l", "robot.r", "robot.g")


@dataclass
class Uncertain:
    """An uncertain parameter.

    Attributes
    ----------
    key : str
        One of :data:`UNCERTAIN_KEYS`.
    low, high : float
        Range (uniform sampling, and the worst-case box).
    distribution : str
        ``"uniform"`` or ``"normal"`` (mean (low + high) / 2, ``std``; clipped to the range).
    std : float, optional
        Standard deviation for ``"normal"``.
    """

    key: str
    low: float
    high: float
    distribution: str = "uniform"
    std: float | None = None

    def __post_init__(self):
        if self.key not in UNCERTAIN_KEYS:
            raise ValueError(f"uncertainty.{self.key}: not an uncertain parameter; use one of "
                             f"{', '.join(UNCERTAIN_KEYS)}")
        if not (math.isfinite(self.low) and math.isfinite(self.high) and self.low <= self.high):
            raise ValueError(f"uncertainty.{self.key}: need finite low <= high, got "
                             f"[{self.low}, {self.high}]")
        from ...params import parameter_range

        limits = {"controller.delay_samples": (0.0, 20.0), "controller.rate_hz": (1.0, 1e4)}
        lo, hi = limits.get(self.key) or parameter_range(self.key) or (0.0, math.inf)
        physical = f"{lo:g} .. {hi:g}"
        if self.low < lo or self.high > hi or (math.isinf(hi) and self.low <= 0):
            raise ValueError(f"uncertainty.{self.key}: the range [{self.low}, {self.high}] leaves "
                             f"the physical range ({physical})")
        if self.distribution not in ("uniform", "normal"):
            raise ValueError(f"uncertainty.{self.key}.distribution: use 'uniform' or 'normal'")
        if self.distribution == "normal" and not (self.std and 0 < self.std < math.inf):
            raise ValueError(f"uncertainty.{self.key}.std: a normal distribution needs std > 0")

    def sample(self, rng: np.random.Generator, n: int) -> np.ndarray:
        if self.distribution == "uniform":
            values = rng.uniform(self.low, self.high, n)
        else:
            values = np.clip(rng.normal(0.5 * (self.low + self.high), self.std, n), self.low, self.high)
        if self.key == "controller.delay_samples":
            values = np.round(values)
        return values


def _nominal(params: Params, key: str, rate_hz: float | None, delay: int) -> float:
    if key == "controller.rate_hz":
        return rate_hz if rate_hz is not None else math.nan
    if key == "controller.delay_samples":
        return float(delay)
    section, name = key.split(".")
    return float(getattr(getattr(params, section), name))


def _columns(params: Params, values: dict[str, np.ndarray], n: int, rate_hz, delay):
    """Full parameter columns (N,) for every key, nominal where not uncertain."""
    return {k: np.asarray(values[k], dtype=float) if k in values
            else np.full(n, _nominal(params, k, rate_hz, delay)) for k in UNCERTAIN_KEYS}


def paper_plant_entries(m, r, l, g, K, t) -> dict:
    """The nonzero entries of the paper's A and B (Sec. 2.3; B[3] with the servo gain K).

    Plain arithmetic on its arguments, so it evaluates on floats, arrays and
    :class:`~edubal_drake.analysis.robust.interval.Interval` alike (the certified bounds of
    :mod:`edubal_drake.analysis.robust` use this one formula).
    """
    eta = 2 * m * l + m * r + 2 * m * l**2 / r
    coupling = (l * m + r * m) / (t * eta)
    return {"A01": 1.0, "A11": -1.0 / t, "A23": 1.0, "A31": coupling,
            "A32": g * l * m / (r * eta), "B10": K / t, "B30": -(coupling * K)}


def _batched_model(cols: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """The paper's closed-form A (N, 4, 4), B (N, 4, 1) (:func:`paper_plant_entries`)."""
    e = paper_plant_entries(cols["robot.m"], cols["robot.r"], cols["robot.l"], cols["robot.g"],
                            cols["servo.K"], cols["servo.t_em"])
    n = len(cols["robot.m"])
    A = np.zeros((n, 4, 4))
    B = np.zeros((n, 4, 1))
    for name, value in e.items():
        (A if name[0] == "A" else B)[:, int(name[1]), int(name[2])] = value
    return A, B


def _as_law(controller, rate_hz, delay):
    """(law on y, rate_hz, delay) from a K row, a LinearController or a DesignedController."""
    from ...controllers.base import DesignedController, LinearController
    from ...controllers.state_feedback import state_feedback_law

    if isinstance(controller, DesignedController):
        law = controller.linear_law()
        return law.on_y(), (1.0 / controller.period if rate_hz is None else rate_hz), \
            (controller.delay_samples if delay is None else delay)
    if isinstance(controller, LinearController):
        if controller.dt and rate_hz is None:
            rate_hz = 1.0 / controller.dt
        return controller.on_y(), rate_hz, delay or 0
    K = np.asarray(controller, dtype=float).ravel()
    delay = delay or 0
    period = 0.0 if rate_hz is None else 1.0 / rate_hz
    memory = len(K) - 4
    if memory and rate_hz is None:
        raise ValueError("K: a delay-augmented gain needs a sample rate")
    return state_feedback_law(K, memory, period), rate_hz, delay


def _closed_loop_matrices(cols, law, sampled: bool):
    """Closed-loop matrices per sample, state (x, xc, delay line); the delay may differ per sample."""
    from scipy.linalg import expm

    A, B = _batched_model(cols)
    n = len(A)
    nc = law.states
    Ac, Bc, Cc, Dc = law.A, law.B, law.C, law.D
    if not sampled:
        size = 4 + nc
        Acl = np.zeros((n, size, size))
        Acl[:, :4, :4] = A + B @ Dc
        Acl[:, :4, 4:] = B @ Cc
        Acl[:, 4:, :4] = Bc
        Acl[:, 4:, 4:] = Ac
        return [Acl], [np.arange(n)]
    h = 1.0 / cols["controller.rate_hz"]
    M = np.zeros((n, 5, 5))
    M[:, :4, :4] = A * h[:, None, None]
    M[:, :4, 4:] = B * h[:, None, None]
    E = expm(M)
    Ad, Bd = E[:, :4, :4], E[:, :4, 4:]
    delays = cols["controller.delay_samples"].astype(int)
    out, index = [], []
    for d in np.unique(delays):
        sel = np.flatnonzero(delays == d)
        size = 4 + nc + d
        Acl = np.zeros((len(sel), size, size))
        Acl[:, :4, :4] = Ad[sel]
        Acl[:, 4:4 + nc, :4] = Bc
        Acl[:, 4:4 + nc, 4:4 + nc] = Ac
        if d == 0:  # the plant receives u = Cc xc + Dc x at once
            Acl[:, :4, :4] += Bd[sel] @ Dc
            Acl[:, :4, 4:4 + nc] = Bd[sel] @ Cc
        else:       # the plant reads the oldest entry of the delay line; u enters its end
            q = 4 + nc
            Acl[:, :4, q:q + 1] = Bd[sel]
            for j in range(d - 1):
                Acl[:, q + j, q + j + 1] = 1.0
            Acl[:, size - 1, :4] = Dc[0]
            Acl[:, size - 1, 4:4 + nc] = Cc[0]
        out.append(Acl)
        index.append(sel)
    return out, index


def stability_measure(params: Params, values: dict[str, np.ndarray], K,
                      rate_hz: float | None = None, delay_samples: int | None = None) -> np.ndarray:
    """Per sample: max Re(eig) (continuous) or max |eig| - 1 (sampled); < 0 is stable.

    Parameters
    ----------
    params : Params
        Nominal parameters.
    values : dict of key -> array (N,)
        Sampled values of the uncertain keys.
    K : array, LinearController or DesignedController
        Feedback gain (u = -K x; 4 + delay entries for a delay-augmented discrete
        design) or a linear law (its rate and delay are the defaults).
    rate_hz : float, optional
        Controller rate; ``None`` for the continuous loop (or the law's).
    delay_samples : int, optional
        Nominal compute delay (sampled loop).
    """
    law, rate_hz, delay_samples = _as_law(K, rate_hz, delay_samples)
    n = len(next(iter(values.values()))) if values else 1
    cols = _columns(params, values, n, rate_hz, delay_samples)
    sampled = rate_hz is not None or "controller.rate_hz" in values
    if sampled and not np.all(np.isfinite(cols["controller.rate_hz"])):
        raise ValueError("controller.rate_hz: a sampled analysis needs a rate")
    if sampled and not law.dt and law.states:
        raise ValueError("controller: a continuous law with states needs a continuous analysis")
    mats, index = _closed_loop_matrices(cols, law, sampled)
    out = np.empty(n)
    for M, sel in zip(mats, index):
        eig = np.linalg.eigvals(M)
        out[sel] = (np.abs(eig).max(axis=1) - 1.0) if sampled else eig.real.max(axis=1)
    return out


# ---------------------------------------------------------------------------- Monte Carlo
@dataclass
class MonteCarloResult:
    """Outcome of a Monte Carlo sweep."""

    samples: dict
    measure: np.ndarray
    n: int
    seed: int
    margins: dict = field(default_factory=dict)

    @property
    def stable(self) -> np.ndarray:
        return self.measure < 0

    @property
    def stability_probability(self) -> float:
        return float(np.mean(self.stable))

    def confidence_interval(self, z: float = 1.96) -> tuple[float, float]:
        """Wilson score interval of the stability probability."""
        p, n = self.stability_probability, self.n
        centre = (p + z * z / (2 * n)) / (1 + z * z / n)
        half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
        return (max(0.0, centre - half), min(1.0, centre + half))


def _chunk_measure(args):
    params, chunk, K, rate_hz, delay = args
    return stability_measure(params, chunk, K, rate_hz, delay)


def monte_carlo(params: Params, uncertain: list[Uncertain], K, n: int = 10000,
                seed: int = 0, rate_hz: float | None = None, delay_samples: int | None = None,
                executor=None, chunk_size: int = 5000, progress: Callable | None = None,
                margin_samples: int = 0) -> MonteCarloResult:
    """Sample the uncertain parameters and check closed-loop stability of every sample.

    ``executor`` (any ``concurrent.futures.Executor``) receives the chunks;
    ``progress(done, total)`` is called after each chunk. With
    ``margin_samples`` > 0, the plant-input gain, phase and disk margins of
    the first samples are computed too (``margins``: key -> array).
    """
    K, rate_hz, delay_samples = _as_law(K, rate_hz, delay_samples)  # picklable for executors
    rng = np.random.default_rng(seed)
    samples = {u.key: u.sample(rng, n) for u in uncertain}
    starts = list(range(0, n, chunk_size))
    jobs = [(params, {k: v[s:s + chunk_size] for k, v in samples.items()}, K, rate_hz, delay_samples)
            for s in starts]
    from ...progress import bar

    results = []
    mapper = executor.map if executor is not None else map
    for i, part in enumerate(bar(mapper(_chunk_measure, jobs), total=len(jobs),
                                 desc="Monte Carlo (linear)", unit="chunk")):
        results.append(part)
        if progress is not None:
            progress(min((i + 1) * chunk_size, n), n)
    measure = np.concatenate(results) if results else np.zeros(0)
    result = MonteCarloResult(samples, measure, n, seed)
    if margin_samples:
        result.margins = _margin_samples(params, samples, K, rate_hz, delay_samples, margin_samples)
    return result


def _margin_samples(params, samples, K, rate_hz, delay, count):
    """Plant-input margins (gain, phase, disk) of the first ``count`` samples (ideal model)."""
    from ...linearize import closed_form_model
    from ..margins import broken_loop_margins
    from ..models.as_run import IdealModel

    out = {"gain_margin_lower_db": [], "gain_margin_upper_db": [], "phase_margin_deg": [],
           "disk_margin": []}
    from ...progress import bar

    n = len(next(iter(samples.values())))
    for i in bar(range(min(count, n)), desc="margins of samples", unit="sample"):
        p = copy_params(params, {k: float(v[i]) for k, v in samples.items()
                                 if not k.startswith("controller.")})
        rate = float(samples["controller.rate_hz"][i]) if "controller.rate_hz" in samples else rate_hz
        d = int(samples["controller.delay_samples"][i]) if "controller.delay_samples" in samples else delay
        law, rate, d = _as_law(K, rate, d)
        model = closed_form_model(p)
        if rate is not None and law.dt != 1.0 / rate:
            law = type(law)(law.A, law.B, law.C, law.D, 1.0 / rate)
        m = broken_loop_margins(IdealModel(model.A, model.B, law, d if rate else 0).broken("plant input"))
        out["gain_margin_lower_db"].append(m.gain_margin_lower_db)
        out["gain_margin_upper_db"].append(m.gain_margin_upper_db)
        out["phase_margin_deg"].append(m.phase_margin_deg)
        out["disk_margin"].append(m.disk_margin)
    return {k: np.array(v) for k, v in out.items()}


# ---------------------------------------------------------------------------- worst case
@dataclass
class WorstCaseResult:
    """The least stable point of the box (like robstab's wcu)."""

    values: dict
    measure: float
    destabilizing: bool
    evaluations: int


def worst_case(params: Params, uncertain: list[Uncertain], K,
               rate_hz: float | None = None, delay_samples: int | None = None, seed: int = 0,
               random_samples: int = 2000, local_starts: int = 5) -> WorstCaseResult:
    """Maximize the stability measure over the box of the uncertain parameters.

    Every corner of the box, ``random_samples`` points (batched), then
    ``local_starts`` bounded local optimizations (L-BFGS-B on the continuous
    keys; the integer delay is enumerated over its range) from the worst
    points found. Returns the worst values and whether they destabilize.
    """
    import itertools

    from scipy.optimize import minimize

    K, rate_hz, delay_samples = _as_law(K, rate_hz, delay_samples)
    keys = [u.key for u in uncertain]
    lows = np.array([u.low for u in uncertain])
    highs = np.array([u.high for u in uncertain])
    corners = np.array(list(itertools.product(*zip(lows, highs)))) if keys else np.zeros((1, 0))
    rng = np.random.default_rng(seed)
    random = lows + (highs - lows) * rng.random((random_samples, len(keys)))
    points = np.vstack([corners, random])
    if "controller.delay_samples" in keys:
        j = keys.index("controller.delay_samples")
        points[:, j] = np.round(points[:, j])

    def evaluate(P):
        return stability_measure(params, {k: P[:, i] for i, k in enumerate(keys)}, K, rate_hz,
                                 delay_samples)

    measure = evaluate(points)
    evaluations = len(points)
    order = np.argsort(-measure)[:local_starts]
    best_x, best = points[order[0]].copy(), float(measure[order[0]])
    continuous = [i for i, k in enumerate(keys) if k != "controller.delay_samples"]
    for start in points[order]:
        fixed = start.copy()

        def objective(z):
            x = fixed.copy()
            x[continuous] = lows[continuous] + (highs[continuous] - lows[continuous]) * z
            return -float(evaluate(x[None, :])[0])

        span = highs[continuous] - lows[continuous]
        z0 = np.where(span > 0, (start[continuous] - lows[continuous]) / np.where(span > 0, span, 1), 0.0)
        res = minimize(objective, z0, method="L-BFGS-B", bounds=[(0, 1)] * len(continuous))
        evaluations += res.nfev
        if -res.fun > best:
            best = -res.fun
            best_x = fixed.copy()
            best_x[continuous] = lows[continuous] + span * res.x
    return WorstCaseResult({k: float(best_x[i]) for i, k in enumerate(keys)}, best, best >= 0,
                           evaluations)


# ---------------------------------------------------------------------------- 2-D maps
def stability_map(params: Params, x: Uncertain, y: Uncertain, K,
                  rate_hz: float | None = None, delay_samples: int | None = None, points: int = 80):
    """Stability measure on a ``points`` x ``points`` grid over two parameters.

    Returns (x_values, y_values, measure[len(y), len(x)]).
    """
    xs = np.linspace(x.low, x.high, points)
    ys = np.linspace(y.low, y.high, points)
    X, Y = np.meshgrid(xs, ys)
    values = {x.key: X.ravel(), y.key: Y.ravel()}
    return xs, ys, stability_measure(params, values, K, rate_hz, delay_samples).reshape(X.shape)


# ---------------------------------------------------------------------------- the as-run model
def as_run_stability_measure(params: Params, values: dict[str, np.ndarray], as_run,
                             progress: Callable | None = None) -> np.ndarray:
    """Per sample: spectral radius - 1 of the as-run closed loop with the plant of that sample.

    The firmware (blocks, PI gains, controller) stays as built in ``as_run``
    (:class:`~edubal_drake.analysis.models.as_run.AsRunModel`); only the rolling plant is rebuilt
    (the symbolic Jacobians of the URDF dynamics evaluated with the sample's parameters,
    :func:`~edubal_drake.analysis.models.as_run.rolling_plant_model`). Only :data:`AS_RUN_KEYS`
    enter; ValueError for any other key.
    """
    other = sorted(set(values) - set(AS_RUN_KEYS))
    if other:
        raise ValueError(f"uncertainty.{other[0]}: not a parameter of the as-run plant; use "
                         f"{', '.join(AS_RUN_KEYS)}")
    from ...progress import bar

    n = len(next(iter(values.values()))) if values else 1
    out = np.empty(n)
    for i in bar(range(n), desc="as-run plants", unit="plant"):
        p = copy_params(params, {k: float(v[i]) for k, v in values.items()})
        F = as_run.with_plant(p).closed_loop()
        out[i] = np.abs(np.linalg.eigvals(F)).max() - 1.0
        if progress is not None:
            progress(i + 1, n)
    return out


def as_run_box_check(params: Params, uncertain: list[Uncertain], as_run, random_samples: int = 16,
                     seed: int = 0) -> WorstCaseResult:
    """The as-run loop at every corner of the box of :data:`AS_RUN_KEYS`, its centre and
    ``random_samples`` uniform points: the least stable of them (a sampled check, not a search).
    Keys of the box outside :data:`AS_RUN_KEYS` are left at their nominal value."""
    import itertools

    box = [u for u in uncertain if u.key in AS_RUN_KEYS]
    keys = [u.key for u in box]
    lows = np.array([u.low for u in box])
    highs = np.array([u.high for u in box])
    corners = np.array(list(itertools.product(*zip(lows, highs)))) if keys else np.zeros((1, 0))
    rng = np.random.default_rng(seed)
    points = np.vstack([corners, 0.5 * (lows + highs)[None, :] if keys else np.zeros((0, 0)),
                        lows + (highs - lows) * rng.random((random_samples if keys else 0, len(keys)))])
    measure = as_run_stability_measure(params, {k: points[:, i] for i, k in enumerate(keys)}, as_run)
    worst = int(np.argmax(measure))
    return WorstCaseResult({k: float(points[worst, i]) for i, k in enumerate(keys)},
                           float(measure[worst]), bool(measure[worst] >= 0), len(points))


def as_run_monte_carlo(params: Params, uncertain: list[Uncertain], as_run, n: int = 200,
                       seed: int = 0, progress: Callable | None = None) -> MonteCarloResult:
    """Monte Carlo of the as-run loop: the firmware as built on ``n`` sampled plants.

    Only the keys of :data:`AS_RUN_KEYS` are sampled (their distributions as given); a few
    milliseconds a sample (the plant's generated Jacobians and the loop's eigenvalues).
    """
    rng = np.random.default_rng(seed)
    samples = {u.key: u.sample(rng, n) for u in uncertain if u.key in AS_RUN_KEYS}
    measure = as_run_stability_measure(params, samples, as_run, progress) if samples else \
        np.full(n, np.nan)
    return MonteCarloResult(samples, measure, n, seed)
