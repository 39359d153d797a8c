"""Every scenario of the registry passes its criteria (paper Sections 3-4)."""

from __future__ import annotations

import pytest

from edubal_drake.controllers import ControllerConfig
from edubal_drake.params import Params
from edubal_drake.scenarios import SCENARIOS, get_scenario, run_scenario


@pytest.mark.parametrize("name", list(SCENARIOS))
def test_scenario_passes(name):
    run = run_scenario(name)
    failed = [f"{c.name}: {c.detail}" for c in run.checks if not c.passed]
    assert not failed, failed
    assert len(run.checks) >= 3


def test_unknown_scenario_lists_the_valid_ones():
    with pytest.raises(ValueError, match="paper-fig7"):
        get_scenario("moonwalk")


def test_a_bad_controller_fails_fig7():
    """A too-weak tilt gain cannot recover the paper's initial state: the checks say so."""
    weak = ControllerConfig(type="lqr4", K=[-0.1, -2.0, -20.0, -3.0])
    run = run_scenario("paper-fig7", params=Params(), controller=weak, duration=3.0)
    assert not run.passed


def test_runs_do_not_depend_on_what_ran_before():
    """Sensor noise is seeded per run (not from Drake's process-wide seed counter)."""
    import numpy as np

    first = run_scenario("push").result
    run_scenario("fall")
    again = run_scenario("push").result
    assert np.array_equal(first.get("theta"), again.get("theta"))


def test_noise_seed_changes_the_noise():
    import numpy as np

    p = Params()
    p.sensors.noise_seed = 1
    other = run_scenario("push", params=p, duration=1.0).result
    base = run_scenario("push", duration=1.0).result
    assert not np.array_equal(base.get("theta_hat"), other.get("theta_hat"))


@pytest.mark.slow
@pytest.mark.parametrize("seed", [1, 2, 3])
@pytest.mark.parametrize("name", list(SCENARIOS))
def test_scenario_passes_for_other_noise_seeds(name, seed):
    params = Params()
    params.sensors.noise_seed = seed
    run = run_scenario(name, params=params)
    assert run.passed, [f"{c.name}: {c.detail}" for c in run.checks if not c.passed]


def test_compute_delay_enlarges_the_backlash_limit_cycle():
    """With the default 0.5 deg backlash, a one-sample (5 ms) compute delay enlarges the limit
    cycle (docs/modeling.md). With the firmware's stage-by-stage 1 ms delays removed (zero-latency
    sampled blocks) the robot still settles after the push, as on the real robot."""
    import numpy as np

    from edubal_drake.scenarios import limit_cycle

    now = run_scenario("push")
    late = run_scenario("push", controller=ControllerConfig(type="lqr4", delay_samples=1))
    amp_now, _ = limit_cycle(now.result, 3.0)
    amp_late, _ = limit_cycle(late.result, 3.0)
    assert now.passed and late.passed
    assert amp_late > 2 * amp_now
    assert np.isfinite(amp_late)


def test_csv_columns_follow_the_battery_cell_count(tmp_path):
    """A 2-cell battery logs 2 cell voltages, and the CSV header says so (names from ports)."""
    import csv

    from edubal_drake.closed_loop import build_closed_loop, simulate
    from edubal_drake.station import StationOptions

    params = Params()
    params.battery.cells = 2
    params.supervisor.start_armed = True
    result = simulate(build_closed_loop(params, ControllerConfig(type="lqr4"),
                                        StationOptions(plant="rolling")), 0.05)
    path = tmp_path / "run.csv"
    result.write_csv(path)
    with open(path) as f:
        rows = list(csv.reader(f))
    assert [c for c in rows[0] if c.startswith("battery_cell_voltage.")] == \
        ["battery_cell_voltage.cell_1", "battery_cell_voltage.cell_2"]
    assert all(len(r) == len(rows[0]) for r in rows)
