"""Parameters: defaults are the paper's, YAML round-trips, bad input names the key."""

from __future__ import annotations

import math

import pytest

from edubal_drake.params import Params, ParamsError, dump_params, load_params, params_from_yaml_text

from .conftest import run_cli


def test_defaults_are_the_papers_table():
    p = Params()
    # Paper Table 1 and Section 2.2.
    assert (p.robot.m, p.robot.r, p.robot.l) == (0.933, 0.04, 0.0857)
    assert (p.servo.K, p.servo.t_em) == (1.0, 0.0994)
    assert (p.motor.gain, p.motor.tau) == (2.6, 0.038)
    assert p.robot.equilibrium_tilt_deg == 10.5
    # The paper's Lagrangian implies a pitch inertia m l^2; its commented-out
    # table entry is 6.86e-3 kg m^2.
    assert p.robot.pitch_inertia == pytest.approx(6.86e-3, abs=1e-5)


def test_com_offset_gives_distance_l_and_tilt():
    rp = Params().robot
    x, _, z = rp.com_in_body
    assert math.hypot(x, z) == pytest.approx(rp.l, rel=1e-15)
    assert math.degrees(math.atan2(-x, z)) == pytest.approx(10.5, rel=1e-15)


def test_missing_keys_take_defaults(tmp_path):
    f = tmp_path / "p.yaml"
    f.write_text("robot: {m: 1.2}\n")
    p = load_params(f)
    assert p.robot.m == 1.2 and p.robot.l == 0.0857 and p.servo.t_em == 0.0994


def test_issue_example_yaml_loads():
    p = params_from_yaml_text("robot: {m: 0.933, r: 0.04, l: 0.0857, g: 9.81}\n"
                              "servo: {K: 1.0, t_em: 0.0994}\n")
    assert p == Params()


def test_yaml_round_trip():
    p = params_from_yaml_text("robot: {m: 1.1, Iyy: 0.01}\nservo: {K: 0.9}\n")
    assert params_from_yaml_text(dump_params(p)) == p


BAD_INPUTS = [
    ("robot: {mm: 2.0}\n", "robot.mm", "unknown key"),
    ("robt: {m: 2.0}\n", "robt", "unknown key"),
    ("robot: {m: abc}\n", "robot.m", "expected a number"),
    ("robot: {m: true}\n", "robot.m", "expected a number"),
    ("robot: {m: .nan}\n", "robot.m", "finite"),
    ("robot: {m: -0.5}\n", "robot.m", "[0.01, 100] kg"),
    ("robot: {m: 0}\n", "robot.m", "[0.01, 100] kg"),
    ("robot: {m: 1.0e-300}\n", "robot.m", "[0.01, 100] kg"),
    ("robot: {r: 0}\n", "robot.r", "m"),
    ("robot: {l: -0.01}\n", "robot.l", "m"),
    ("robot: {g: 1.0e+308}\n", "robot.g", "m/s^2"),
    ("servo: {t_em: -1}\n", "servo.t_em", "s"),
    ("servo: {t_em: 1.0e+308}\n", "servo.t_em", "[0.0001, 10] s"),
    ("sensors: {imu_rate_hz: 1.0e+308}\n", "sensors.imu_rate_hz", "Hz"),
    ("sensors: {noise_seed: 100000000000000000000}\n", "sensors.noise_seed", "9223372036854775807"),
    ("battery: {cells: 5}\n", "battery.cells", "[1, 4]"),
    ("battery: {initial_soc: 1.5}\n", "battery.initial_soc", "[0, 1]"),
    ("supervisor: {rearm_button: -1}\n", "supervisor.rearm_button", "[0, 3]"),
    ("servo: {K: .inf}\n", "servo.K", "finite"),
    ("robot: [1, 2]\n", "robot", "mapping"),
    ("- 1\n- 2\n", "top level", "mapping"),
    ("robot: {m: 2.0\n", "malformed YAML", "line"),
    ("robot: {Ixx: 0.001, Iyy: 0.01, Izz: 0.001}\n", "robot.Ixx/Iyy/Izz", "triangle"),
    ("robot: {equilibrium_tilt_deg: 80}\n", "robot.equilibrium_tilt_deg", "(-45, 45) deg"),
]


def test_every_number_of_params_has_a_range_that_holds_the_paper_robot():
    """Every float or int field of every section has its range and unit; the defaults (the
    paper's robot) lie inside; each section's docstring documents the field."""
    import dataclasses as dc

    from edubal_drake.params import Params, parameter_ranges

    ranges = parameter_ranges()
    params = Params()
    for section in dc.fields(params):
        values = getattr(params, section.name)
        for f in dc.fields(values):
            value = getattr(values, f.name)
            if isinstance(value, bool) or isinstance(value, (str, list)):
                continue
            key = f"{section.name}.{f.name}"
            assert key in ranges, f"{key} has no range"
            assert f.name in type(values).__doc__, f"{key} is not documented"
    params.validate()


def test_the_readme_documents_every_range():
    from edubal_drake.params import parameter_ranges

    from .conftest import REPO

    readme = (REPO / "README.md").read_text()
    for key, (interval, unit) in parameter_ranges().items():
        section, name = key.split(".")
        assert f"`{name}` {interval}" in readme, key


@pytest.mark.parametrize("text,key,what", BAD_INPUTS)
def test_bad_yaml_names_the_key(text, key, what):
    with pytest.raises(ParamsError) as err:
        params_from_yaml_text(text, source="p.yaml")
    message = str(err.value)
    assert message.startswith("p.yaml: ")
    assert key in message and what in message
    assert "\n" not in message


@pytest.mark.parametrize("text,key", [(t, k) for t, k, _ in BAD_INPUTS[::3]])
def test_cli_bad_yaml_exit_2_one_line(tmp_path, text, key):
    f = tmp_path / "bad.yaml"
    f.write_text(text)
    result = run_cli("paper", "--params", str(f))
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert key in lines[0] and "Traceback" not in result.stderr
    assert result.stdout == ""


def test_cli_missing_file_exit_2(tmp_path):
    result = run_cli("linearize", "--params", str(tmp_path / "nope.yaml"))
    assert result.returncode == 2
    assert len(result.stderr.strip().splitlines()) == 1
    assert "no such parameter file" in result.stderr


def test_empty_file_gives_defaults(tmp_path):
    f = tmp_path / "empty.yaml"
    f.write_text("")
    assert load_params(f) == Params()


def test_shipped_template_is_the_papers():
    from importlib import resources

    text = resources.files("edubal_drake.data").joinpath("paper.yaml").read_text()
    assert params_from_yaml_text(text) == Params()


def test_public_api_resolves():
    import edubal_drake

    for name in edubal_drake.__all__:
        assert getattr(edubal_drake, name) is not None, name
