"""Scenario files: the built-in ones are files, a course writes its own, bad ones are refused.

The criteria themselves are exercised by every built-in scenario (tests/test_scenarios.py);
here: the registry, the vocabulary, bad files (one line naming the key), a user's file from
the CLI, and the disturbance and sensor-fault machinery against closed forms.
"""

from __future__ import annotations

import dataclasses as dc
import math
from pathlib import Path

import numpy as np
import pytest

from edubal_drake.criteria import CRITERIA, Criterion
from edubal_drake.params import Params, ParamsError
from edubal_drake.scenarios import (
    BUILT_IN,
    SCENARIO_DIR,
    SCENARIOS,
    get_scenario,
    run_scenario,
    scenario_from_yaml_text,
)

from .conftest import run_cli

ROOT = Path(__file__).resolve().parents[1]


def test_the_built_in_scenarios_are_the_files_in_the_package():
    assert sorted(p.stem for p in SCENARIO_DIR.glob("*.yaml")) == sorted(BUILT_IN)
    for name in BUILT_IN:
        scenario = SCENARIOS[name]
        assert scenario.name == name and scenario.description and scenario.criteria


def test_the_vocabulary_is_one_table_and_documented():
    assert [f.name for f in dc.fields(Criterion)] == list(CRITERIA)
    docs = (ROOT / "docs" / "scenarios.md").read_text()
    for key, cls in CRITERIA.items():
        assert cls.__doc__ and f"| `{key}: {{" in docs, key  # its row in the table
    for key in ("initial", "ground", "disturbances", "sensor_faults", "commands", "params"):
        assert f"`{key}`" in docs, key


CRIT = "criteria: [no_trip: {}]\n"
BAD = [
    ("duration: 1.0e+308\n" + CRIT, "duration"),
    ("duration: .nan\n" + CRIT, "duration"),
    ("name: ../x\n" + CRIT, "name"),
    ("name: ''\n" + CRIT, "name"),
    ("plant: water\n" + CRIT, "plant"),
    ("", "criteria"),
    ("criteria: []\n", "criteria"),
    ("criteria: [fly: {}]\n", "criteria[0].fly"),
    ("criteria: [{no_trip: {}, settles: {}}]\n", "criteria[0]"),
    ("criteria: [no_trip: {faults: [boredom]}]\n", "criteria[0].no_trip.faults[0]"),
    ("criteria: [settles: {within_deg: .nan}]\n", "criteria[0].settles.within_deg"),
    ("criteria: [settles: {within_deg: -1}]\n", "criteria[0].settles.within_deg"),
    ("criteria: [max_tilt: {after: 3, before: 1}]\n", "criteria[0].max_tilt.before"),
    ("criteria: [trips: {fault: angle, within: 0.1}]\n", "criteria[0].trips"),
    ("criteria: [trips: {fault: angle, within: 0.1, of: lunch}]\n", "criteria[0].trips.of"),
    ("criteria: [final_tilt: {}]\n", "criteria[0].final_tilt"),
    ("criteria: [nonminimum_phase_undershoot: {}]\n", "criteria[0].nonminimum_phase_undershoot"),
    ("commands: [{at: 1, position: 1}]\ncriteria: [matches_linear_model: {}]\n",
     "criteria[0].matches_linear_model"),
    ("criteria: [tilt_beside_flat_floor: {}]\nplant: contact\n", "tilt_beside_flat_floor"),
    (CRIT + "commands: [{at: -1}]\n", "commands[0].at"),
    (CRIT + "commands: [{at: 1, velocity: 1.0e+9}]\n", "commands[0].velocity"),
    (CRIT + "commands: [{at: 1, speed: 1}]\n", "commands[0].speed"),
    (CRIT + "initial: {tilt_deg: 400}\n", "initial.tilt_deg"),
    (CRIT + "disturbances: [push: {force: [1, 2]}]\n", "disturbances[0].push.force"),
    (CRIT + "disturbances: [push: {duration: 0}]\n", "disturbances[0].push.duration"),
    (CRIT + "disturbances: [{}]\n", "disturbances[0]"),
    (CRIT + "disturbances: [hand_lift: {}]\n", "disturbances[0]"),  # rolling plant
    (CRIT + "plant: contact\ndisturbances: [hand_lift: {grab: 2, lifted: 1}]\n",
     "disturbances[0].hand_lift"),
    (CRIT + "ground: {friction: 0.1}\n", "ground.friction"),  # rolling plant
    (CRIT + "plant: contact\nground: {friction: 0}\n", "ground.friction"),
    (CRIT + "plant: contact\nground: {bumps: [{height: 1}]}\n", "ground.bumps[0].height"),
    (CRIT + "sensor_faults: [{sensor: lidar}]\n", "sensor_faults[0].sensor"),
    (CRIT + "sensor_faults: [{kind: melted}]\n", "sensor_faults[0].kind"),
    (CRIT + "sensor_faults: [{sensor: gyro, channel: w}]\n", "sensor_faults[0].channel"),
    (CRIT + "sensor_faults: [{start: 2, end: 1}]\n", "sensor_faults[0].end"),
    (CRIT + "sensor_faults: [{value: .inf}]\n", "sensor_faults[0].value"),
    (CRIT + "params: {robot.mass: 1}\n", "params.robot.mass"),
    (CRIT + "params: {robot: {m: 1}}\n", "params.robot"),
    (CRIT + "params: {firmware.estimator: 1}\n", "params.firmware.estimator"),
    (CRIT + "params: {battery.cells: 2.5}\n", "params.battery.cells"),
    (CRIT + "controller: {type: warp}\n", "controller"),
    (CRIT + "params: {1: 2}\n", "params"),
    (CRIT + "params: {battery.cells: .inf}\n", "params.battery.cells"),
    (CRIT + "commands: [{at: 1, position: 1}, {at: 1, position: 2}]\n", "commands"),
    ("criteria: [no_trip: {faults: []}]\n", "criteria[0].no_trip.faults"),
    ("criteria: [final_tilt: {min_deg: 10, max_deg: 5}]\n", "criteria[0].final_tilt"),
    ("commands: [{at: 0, position: 0.1}, {at: 1, position: 0.3}]\n"
     "criteria: [nonminimum_phase_undershoot: {}]\n", "criteria[0].nonminimum_phase_undershoot"),
    ("- a list\n", "mapping"),
    ("criteria: [no_trip: {}\n", "malformed YAML"),
]


@pytest.mark.parametrize("text, key", BAD, ids=[k for _, k in BAD])
def test_a_bad_scenario_file_is_refused_naming_the_key(text, key):
    with pytest.raises(ParamsError) as err:
        scenario_from_yaml_text(text if text.startswith(("-", "name:")) else "name: t\n" + text,
                                "t.yaml")
    message = str(err.value)
    assert "\n" not in message and message.startswith("t.yaml: ") and key in message, message


def test_the_documented_examples_load():
    """The scenario files shown in docs/scenarios.md and in the module's docstring."""
    import re

    import edubal_drake.scenarios as module

    docs = (ROOT / "docs" / "scenarios.md").read_text()
    blocks = [b for b in re.findall(r"```yaml\n(.*?)```", docs, re.S) if "criteria:" in b]
    docstring = module.__doc__.split("::\n\n", 1)[1].split("\n\n")[0]
    blocks.append("\n".join(line[4:] for line in docstring.splitlines()))
    assert len(blocks) >= 2
    for text in blocks:
        scenario = scenario_from_yaml_text(text, "example.yaml")
        assert scenario.criteria


def test_parameter_changes_that_break_the_robot_are_refused_before_running():
    scenario = scenario_from_yaml_text("name: t\n" + CRIT + "params: {robot.m: -1}\n")
    with pytest.raises(ParamsError, match="robot.m"):
        scenario.configured(Params())


def test_a_course_writes_a_scenario_file_and_simulate_judges_it(tmp_path):
    """A file with a push, a drive command and criteria passes from the CLI; the same run
    judged by a criterion it cannot meet fails with exit 1 and says which."""
    text = """description: pushed while driving slowly
duration: 4.0
disturbances:
  - push: {start: 1.0, duration: 0.1, force: [3.0, 0, 0], height: 0.1}
commands:
  - {at: 0.5, velocity: 0.1}
criteria:
  - tilt_reaches: {deg: 0.5, after: 1.0, before: 2.0}
  - no_trip: {}
  - settles: {within_deg: 2.0, by: 3.0}
  - travels: {at_least: 0.1}
"""
    (tmp_path / "drive_push.yaml").write_text(text)
    ok = run_cli("simulate", "--scenario", "drive_push.yaml", cwd=tmp_path)
    assert ok.returncode == 0, ok.stdout + ok.stderr
    assert "scenario drive_push: pushed while driving slowly" in ok.stdout
    assert ok.stdout.strip().splitlines()[-1] == "PASS"
    (tmp_path / "strict.yaml").write_text(text + "  - max_tilt: {deg: 0.01}\n")
    strict = run_cli("simulate", "--scenario", "strict.yaml", cwd=tmp_path)
    assert strict.returncode == 1, strict.stdout + strict.stderr
    assert "[FAIL] |tilt| at most 0.01 deg during the run" in strict.stdout


def test_an_encoder_bias_moves_the_wheels_by_minus_the_bias():
    """Closed form: the firmware regulates the measured wheel angle to its reference, so a
    bias c on both encoders settles the true wheel angle at -c (beside the same run without
    the fault), the body upright. The position loop is slow (about 10 s), hence 30 s."""
    bias = 0.5
    scenario = scenario_from_yaml_text(f"""name: encoder-bias
duration: 30.0
params: {{motor.backlash_deg: 0.0, sensors.gyro_noise_std: 0.0, sensors.accel_noise_std: 0.0}}
sensor_faults:
  - {{sensor: encoders, kind: bias, value: {bias}, start: 1.0}}
criteria: [no_trip: {{}}]
""")
    run = run_scenario(scenario)
    assert run.passed, [c for c in run.checks if not c.passed]
    reference = run_scenario(dc.replace(scenario, sensor_faults=[])).result
    t = run.result.time

    def wheel(result):
        return 0.5 * (result.get("phi_left") + result.get("phi_right"))

    shift = wheel(run.result) - wheel(reference)
    assert abs(shift[t < 1.0]).max() == 0.0
    assert abs(shift[-1] + bias) < 0.05 * bias
    assert np.all(np.diff(shift[t > 3.0]) < 1e-4)  # approaching -c, no overshoot
    tilt = run.result.get("theta") - run.params.robot.equilibrium_tilt
    assert abs(tilt[t > 4.0]).max() < math.radians(0.5)


def test_each_fault_kind_acts_on_its_channels_inside_its_window_only():
    """The injector against values worked out by hand: a 3-channel port reading (1, 2, 3)."""
    from pydrake.systems.framework import InputPort  # noqa: F401 (pydrake loaded)

    from edubal_drake.systems.sensor_faults import SensorFault, SensorFaultInjector

    faults = [([0], SensorFault(sensor="gyro", kind="bias", value=0.5, start=1.0, end=2.0)),
              ([1], SensorFault(sensor="gyro", kind="scale", value=-2.0, start=1.5)),
              ([2], SensorFault(sensor="gyro", kind="stuck", value=7.0, start=3.0, end=4.0)),
              ([0, 1, 2], SensorFault(sensor="gyro", kind="dead", start=5.0, end=6.0))]
    injector = SensorFaultInjector(3, faults)
    context = injector.CreateDefaultContext()
    injector.get_input_port().FixValue(context, [1.0, 2.0, 3.0])
    expected = {0.5: [1, 2, 3], 1.0: [1.5, 2, 3], 1.7: [1.5, -4, 3], 2.0: [1, -4, 3],
                3.5: [1, -4, 7], 4.0: [1, -4, 3], 6.5: [1, -4, 3]}
    for t, values in expected.items():
        context.SetTime(t)
        assert list(injector.get_output_port().Eval(context)) == values, t
    context.SetTime(5.5)
    assert np.isnan(injector.get_output_port().Eval(context)).all()


def test_two_pushes_at_one_point_are_one_push_of_their_sum():
    """The sum of several disturbances (about the body origin) against one push of the summed
    force at the same point (the station applies it there): the same trajectory."""
    point = "height: 0.12, start: 1.0, duration: 0.1"
    # without backlash: its limit cycle is chaotic and would amplify the last bit
    setup = f"duration: 3.0\nparams: {{motor.backlash_deg: 0.0}}\n{CRIT}disturbances:\n"
    one = scenario_from_yaml_text(f"name: one\n{setup}"
                                  f"  - push: {{force: [4.0, 0, 0], {point}}}\n")
    two = scenario_from_yaml_text(f"name: two\n{setup}"
                                  f"  - push: {{force: [1.5, 0, 0], {point}}}\n"
                                  f"  - push: {{force: [2.5, 0, 0], {point}}}\n")
    a, b = run_scenario(one).result, run_scenario(two).result
    theta_a, theta_b = a.get("theta"), b.get("theta")
    assert np.ptp(theta_a) > math.radians(1.0)  # the push acted
    # The rolling plant holds a disturbance's sample for 1 ms: the sum's moment is taken at
    # the sample's pose, the single push's at the pose of each integration step. A wrong moment
    # (0.48 N m of the 4 N at 12 cm) would differ by the push's whole effect.
    assert np.abs(theta_a - theta_b).max() < 1e-3 * np.ptp(theta_a)


def test_montecarlo_runs_a_scenario_file(tmp_path):
    (tmp_path / "nudge.yaml").write_text(
        "duration: 1.5\ndisturbances: [push: {force: [2.0, 0, 0], start: 0.5}]\n" + CRIT)
    result = run_cli("montecarlo", "--scenario", "nudge.yaml", "--samples", "2",
                     "--workers", "1", cwd=tmp_path)
    assert result.returncode == 0, result.stdout + result.stderr
    assert "montecarlo nudge: 2/2 runs passed" in result.stdout


def test_a_spec_names_scenario_files_beside_it(tmp_path):
    from edubal_drake.verify import load_spec

    (tmp_path / "course").mkdir()
    (tmp_path / "course" / "nudge.yaml").write_text("disturbances: [push: {}]\n" + CRIT)
    spec_path = tmp_path / "course" / "spec.yaml"
    spec_path.write_text("name: s\ncontroller: {type: lqr4}\n"
                         "requirements: {scenarios: [push, nudge.yaml]}\n")
    spec = load_spec(spec_path)
    assert [s.name for s in spec.loaded_scenarios] == ["push", "nudge"]


def test_a_scenario_is_returned_as_it_is_and_a_name_is_never_a_path():
    push = get_scenario("push")
    assert get_scenario(push) is push
    with pytest.raises(ParamsError, match="unknown scenario"):
        get_scenario("push.json")  # neither a name nor a .yaml file
