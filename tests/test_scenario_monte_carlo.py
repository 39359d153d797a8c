"""Monte Carlo of the full firmware loop: the interval, the sampling, and the executors."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from edubal_drake.analysis.robust.sampled import Uncertain
from edubal_drake.analysis.robust.scenario_monte_carlo import (
    process_pool,
    sample_values,
    scenario_monte_carlo,
    wilson_interval,
)
from edubal_drake.controllers import Lqr
from edubal_drake.params import Params
from tests.conftest import run_cli

BOX = [Uncertain("robot.m", 0.8, 1.1), Uncertain("robot.l", 0.07, 0.10),
       Uncertain("servo.t_em", 0.08, 0.12)]


@pytest.mark.parametrize("k, n", [(0, 10), (7, 10), (400, 400), (391, 400), (1, 1)])
def test_wilson_interval_matches_scipy(k, n):
    ci = stats.binomtest(k, n).proportion_ci(confidence_level=0.95, method="wilson")
    assert wilson_interval(k, n) == pytest.approx((ci.low, ci.high), abs=1e-4)


def test_each_sample_depends_only_on_the_seed_and_its_index():
    (few, few_noise), (many, many_noise) = sample_values(BOX, 5, 11), sample_values(BOX, 50, 11)
    assert set(few) == {"robot.m", "robot.l"}  # the servo key is not a full-loop parameter
    np.testing.assert_array_equal(few_noise, many_noise[:5])
    for key, values in few.items():
        np.testing.assert_array_equal(values, many[key][:5])
        box = next(u for u in BOX if u.key == key)
        assert np.all((many[key] >= box.low) & (many[key] <= box.high))
    assert not np.array_equal(sample_values(BOX, 5, 12)[0]["robot.m"], few["robot.m"])


def _short(executor=None, n=4):
    return scenario_monte_carlo(Params(), Lqr(type="lqr4"), "push", BOX, n=n, seed=5,
                                executor=executor, duration=1.6)


def test_results_are_bit_identical_in_process_in_a_pool_and_on_dask():
    """The same samples, verdicts and peak tilts, to the last bit, whatever runs them: one
    process, a process pool, and a local Dask cluster of worker processes."""
    distributed = pytest.importorskip("distributed")
    serial = _short()
    assert serial.ignored_keys == ["servo.t_em"]
    assert np.all(serial.max_tilt > 0)
    with process_pool(2) as pool:
        pooled = _short(pool)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster, \
            distributed.Client(cluster) as client:
        on_dask = _short(client.get_executor())
    for other in (pooled, on_dask):
        np.testing.assert_array_equal(other.passed, serial.passed)
        np.testing.assert_array_equal(other.max_tilt, serial.max_tilt)
        assert other.failed_checks == serial.failed_checks
        for key in serial.values:
            np.testing.assert_array_equal(other.values[key], serial.values[key])


def test_the_robots_differ_and_a_run_does_not_depend_on_how_many_there_are():
    three, six = _short(n=3), _short(n=6)
    assert len(set(three.max_tilt)) == 3
    np.testing.assert_array_equal(six.max_tilt[:3], three.max_tilt)
    np.testing.assert_array_equal(six.passed[:3], three.passed)


def test_verify_requirement_and_its_bad_inputs(tmp_path):
    spec = tmp_path / "spec.yaml"
    base = ("name: mc\ncontroller: {type: lqr4}\nuncertainty:\n"
            "  - {key: robot.m, low: 0.9, high: 1.0}\nrequirements:\n")
    spec.write_text(base + "  scenario_success_probability: {scenario: push, min: 0.5, "
                    "samples: 4, duration: 3.6}\n")
    result = run_cli("verify", str(spec), "--out", str(tmp_path / "out"))
    assert result.returncode == 0, result.stdout + result.stderr
    assert "success probability of scenario push" in result.stdout
    for bad, words in (("{scenario: nowhere}", "scenario: unknown"), ("{min: 1.5}", ".min:"),
                       ("{samples: 0}", ".samples:"), ("{duration: -1}", ".duration:")):
        spec.write_text(base + f"  scenario_success_probability: {bad}\n")
        result = run_cli("verify", str(spec), "--out", str(tmp_path / "out"))
        assert result.returncode == 2, bad
        assert words in result.stderr and "Traceback" not in result.stderr, result.stderr


@pytest.mark.parametrize("args, words", [
    (["--scenario", "nowhere"], "--scenario"), (["--scenario", "push", "--samples", "0"], "--samples"),
    (["--scenario", "push", "--duration", "nan"], "--duration"),
    (["--scenario", "push", "--workers", "0"], "--workers"),
])
def test_montecarlo_command_rejects_bad_flags(args, words):
    result = run_cli("montecarlo", *args)
    assert result.returncode == 2
    assert words in result.stderr and "Traceback" not in result.stderr


def test_montecarlo_command_runs_and_writes_json(tmp_path):
    import json

    out = tmp_path / "mc.json"
    result = run_cli("montecarlo", "--scenario", "push", "--samples", "3", "--duration", "2",
                     "--workers", "1", "--json", str(out))
    assert result.returncode == 0, result.stderr
    data = json.loads(out.read_text())
    assert data["samples"] == 3 and len(data["passed"]) == 3
