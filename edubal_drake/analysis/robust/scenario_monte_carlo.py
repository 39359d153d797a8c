"""Monte Carlo of the firmware as it runs: a scenario on many robots drawn from an uncertainty box.

Every sample is a whole nonlinear simulation of the closed loop (station and
firmware, fused where they can be: :func:`edubal_drake.closed_loop.build_closed_loop`)
of one scenario, judged by the scenario's own pass criteria. The firmware (its
controller, PI gains, filters and supervisor constants) is built once for the
nominal robot and runs unchanged on every sampled robot, as it would on a
batch of real ones. Each sample also gets its own sensor-noise seed.

A sample depends only on (seed, its index): its parameters are drawn from a
generator seeded by both, so the results are the same, bit for bit, whether
the runs go through a process pool, a Dask cluster or one process, in any
order. The success probability is reported with its Wilson score interval.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ...params import Params, copy_params
from .sampled import AS_RUN_KEYS, Uncertain

__all__ = ["FULL_LOOP_KEYS", "ScenarioMonteCarloResult", "wilson_interval", "sample_values",
           "scenario_monte_carlo", "process_pool", "check_box_against_scenario"]

#: Uncertain keys the full loop varies (its physical robot parameters). The servo keys
#: describe the ideal model's first-order servo, which the full loop does not have (its servo
#: is the firmware's PI on the motor model).
FULL_LOOP_KEYS = AS_RUN_KEYS


def wilson_interval(successes: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion (z = 1.96: 95 %)."""
    if n <= 0:
        return 0.0, 1.0
    p = successes / n
    den = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return max(0.0, centre - half), min(1.0, centre + half)


@dataclass
class ScenarioMonteCarloResult:
    """Outcome of :func:`scenario_monte_carlo`.

    Attributes
    ----------
    scenario : str
    n, seed : int
    values : dict of str -> array (n,)
        The sampled parameters.
    passed : array of bool (n,)
        Whether each run passed every check of the scenario.
    failed_checks : list of tuple of str
        The names of the checks each run failed.
    max_tilt : array (n,)
        Largest |theta - theta_eq| of each run [rad] (the trajectories themselves stay in
        the workers; NaN for a run that failed to build or simulate).
    ignored_keys : list of str
        Uncertain keys of the box the full loop does not vary.
    """

    scenario: str
    n: int
    seed: int
    values: dict
    passed: np.ndarray
    failed_checks: list = field(default_factory=list)
    ignored_keys: list = field(default_factory=list)
    max_tilt: np.ndarray = field(default_factory=lambda: np.zeros(0))

    @property
    def success_probability(self) -> float:
        return float(np.mean(self.passed)) if self.n else math.nan

    def interval(self, z: float = 1.96) -> tuple[float, float]:
        """Wilson score interval of the success probability."""
        return wilson_interval(int(np.sum(self.passed)), self.n, z)

    def to_dict(self) -> dict:
        lo, hi = self.interval()
        counts: dict[str, int] = {}
        for names in self.failed_checks:
            for name in names:
                counts[name] = counts.get(name, 0) + 1
        return {"scenario": self.scenario, "samples": self.n, "seed": self.seed,
                "success_probability": self.success_probability,
                "wilson_interval_95": [lo, hi], "failures": int(np.sum(~self.passed)),
                "failed_checks": counts, "ignored_keys": list(self.ignored_keys)}


def sample_values(uncertain: list[Uncertain], n: int, seed: int) -> tuple[dict, np.ndarray]:
    """The parameters and sensor-noise seeds of samples 0..n-1: sample i from a generator
    seeded by (seed, i) alone."""
    box = [u for u in uncertain if u.key in FULL_LOOP_KEYS]
    values = {u.key: np.empty(n) for u in box}
    noise = np.empty(n, dtype=np.int64)
    for i in range(n):
        rng = np.random.default_rng([seed, i])
        for u in box:
            values[u.key][i] = u.sample(rng, 1)[0]
        noise[i] = rng.integers(0, 2**31 - 1)
    return values, noise


_DESIGNED: dict = {}


def _designed(controller, params: Params):
    """The controller designed on the nominal robot, once per process (workers reuse it)."""
    from ...controllers import DesignedController, design_controller

    if isinstance(controller, DesignedController):
        return controller
    key = (repr(controller), str(getattr(controller, "base_dir", "")), repr(params))
    if key not in _DESIGNED:
        _DESIGNED.clear()
        _DESIGNED[key] = design_controller(controller, params)
    return _DESIGNED[key]


def _run(job) -> tuple[bool, tuple, float]:
    """One sample (a top-level function, so process pools and Dask can ship it). A sample that
    cannot be built or simulated (say, a sampled robot outside the physical ranges) counts as
    failed, with the reason as its failed check."""
    from ...scenarios import get_scenario, run_scenario

    scenario, params, controller, overrides, noise_seed, duration = job
    nominal = get_scenario(scenario).configured(params)  # designed as run_scenario would
    designed = _designed(controller, nominal)  # a design failure is the caller's error
    try:
        robot = copy_params(params, overrides)
        robot.sensors.noise_seed = noise_seed
        # The firmware as built for the nominal robot, on the sampled one.
        run = run_scenario(scenario, robot, designed, duration=duration, firmware_params=params)
    except (ValueError, RuntimeError, ArithmeticError, np.linalg.LinAlgError) as err:
        reason = str(err).splitlines()[0] if str(err) else err.__class__.__name__
        return False, (f"run failed: {reason}",), math.nan
    tilt = float(np.max(np.abs(run.result.get("theta") - run.params.robot.equilibrium_tilt)))
    return run.passed, tuple(c.name for c in run.checks if not c.passed), tilt


def check_box_against_scenario(scenario, uncertain: list[Uncertain]) -> None:
    """ParamsError when the box varies, in the full loop (:data:`FULL_LOOP_KEYS`), a parameter
    the scenario fixes (its ``params``): every sample would run with the scenario's value."""
    from ...params import ParamsError

    fixed = sorted({u.key for u in uncertain} & set(scenario.params) & set(FULL_LOOP_KEYS))
    if fixed:
        raise ParamsError(f"uncertainty: {', '.join(fixed)} is fixed by scenario "
                          f"{scenario.name} (its params); leave it out of the box or the scenario")


def scenario_monte_carlo(params: Params, controller, scenario, uncertain: list[Uncertain],
                         n: int = 400, seed: int = 0, executor=None,
                         duration: float | None = None) -> ScenarioMonteCarloResult:
    """Run ``scenario`` on ``n`` robots sampled from ``uncertain`` (see the module docstring).

    Parameters
    ----------
    params : Params
        The nominal robot (the controller is designed on it).
    controller : controller configuration or DesignedController
        A configuration is designed in each worker process (picklable); a designed controller
        runs in this process only (``executor`` must then be None).
    scenario : str, Path or Scenario
        A built-in scenario's name (:data:`edubal_drake.scenarios.SCENARIOS`), a scenario file
        or a loaded :class:`~edubal_drake.scenarios.Scenario` (shipped to the workers whole).
    uncertain : list of Uncertain
        The box; keys outside :data:`FULL_LOOP_KEYS` are reported in ``ignored_keys``.
    n, seed : int
        Number of runs and the seed of their parameters and noise.
    executor : concurrent.futures.Executor, optional
        Runs the samples (a process pool, a Dask client's executor); in this process if None.
    duration : float, optional
        Simulated time of each run [s] (default: the scenario's).
    """
    from ...controllers import DesignedController
    from ...progress import bar
    from ...scenarios import get_scenario

    scenario = get_scenario(scenario)  # a bad name or file fails before any run
    scenario.configured(params)
    check_box_against_scenario(scenario, uncertain)
    if not 1 <= n <= 100_000:
        raise ValueError(f"samples: {n} runs; use 1 .. 100000")
    if executor is not None and isinstance(controller, DesignedController):
        raise ValueError("controller: pass the configuration, not a designed controller, to run "
                         "on an executor (each worker designs it)")
    values, noise = sample_values(uncertain, n, seed)
    ignored = sorted({u.key for u in uncertain} - set(FULL_LOOP_KEYS))
    jobs = [(scenario, params, controller, {k: float(v[i]) for k, v in values.items()},
             int(noise[i]), duration) for i in range(n)]
    if executor is None:
        outcomes = [_run(job) for job in bar(jobs, desc=f"Monte Carlo ({scenario.name})", unit="run")]
    else:
        chunk = {"chunksize": max(1, n // 64)} if _takes_chunksize(executor) else {}
        outcomes = list(bar(executor.map(_run, jobs, **chunk), total=n,
                            desc=f"Monte Carlo ({scenario.name})", unit="run"))
    passed = np.array([ok for ok, _, _ in outcomes], dtype=bool)
    return ScenarioMonteCarloResult(scenario.name, n, seed, values, passed,
                                    [names for _, names, _ in outcomes], ignored,
                                    np.array([tilt for _, _, tilt in outcomes]))


def _takes_chunksize(executor) -> bool:
    from concurrent.futures import ProcessPoolExecutor

    return isinstance(executor, ProcessPoolExecutor)


def process_pool(workers: int | None = None):
    """A process pool for :func:`scenario_monte_carlo` (fresh interpreters: ``spawn``)."""
    import multiprocessing
    import os
    from concurrent.futures import ProcessPoolExecutor

    return ProcessPoolExecutor(max_workers=workers or os.cpu_count() or 1,
                               mp_context=multiprocessing.get_context("spawn"))
