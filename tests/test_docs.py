"""The docs: docs/controllers.md's commands and code blocks run as written; the result numbers of
README and docs/ are what the code computes (generated blocks, and the prose numbers checked here)."""

from __future__ import annotations

import math
import os
import re
import shlex
import subprocess
import sys

import pytest

from .conftest import REPO

BLOCK = re.compile(r"^```(\w+)([^\n]*)\n(.*?)^```", re.S | re.M)


def _blocks(path):
    return [(m.group(1), m.group(2).strip(), m.group(3)) for m in BLOCK.finditer(path.read_text())]


@pytest.mark.slow
def test_controllers_page_runs(tmp_path):
    (tmp_path / "examples").symlink_to(REPO / "examples")
    ran = 0
    for lang, info, body in _blocks(REPO / "docs" / "controllers.md"):
        if info.startswith("file="):
            (tmp_path / info[len("file="):]).write_text(body)
        elif lang == "python":
            out = subprocess.run([sys.executable, "-c", body], cwd=tmp_path, capture_output=True,
                                 text=True, timeout=600)
            assert out.returncode == 0, out.stderr
            ran += 1
        elif lang == "bash":
            for line in body.strip().splitlines():
                args = shlex.split(line)
                assert args[0] == "edubal"
                out = subprocess.run([sys.executable, "-m", "edubal_drake", *args[1:]], cwd=tmp_path,
                                     capture_output=True, text=True, timeout=900,
                                     env={**os.environ, "MPLBACKEND": "Agg"})
                assert out.returncode == 0, (line, out.stdout[-3000:], out.stderr[-3000:])
                ran += 1
    assert ran >= 6
    assert (tmp_path / "report" / "my-lqi.json").is_file()
    assert (tmp_path / "fig7.png").is_file()


def test_controllers_page_yaml_files_are_valid():
    import yaml

    for lang, info, body in _blocks(REPO / "docs" / "controllers.md"):
        if lang == "yaml":
            assert isinstance(yaml.safe_load(body), dict), info


def _docs_numbers():
    import importlib.util

    spec = importlib.util.spec_from_file_location("docs_numbers", REPO / "tools" /
                                                  "docs_numbers.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


#: The docs blocks checked together (the long ones apart, so that test workers share them;
#: those sharing a computation together).
_BLOCK_GROUPS = {"continuous regions of attraction": ("roa-box", "roa-bench"),
                 "sampled-data region of attraction": ("roa-sampled",),
                 "robust stability": ("robust-upper",)}


@pytest.mark.parametrize("group", [*_BLOCK_GROUPS, "the others"])
def test_the_docs_numbers_are_what_the_code_computes(group):
    """The generated blocks of docs/verification.md (the as-run model's validation numbers, the
    margin table and the numbers around it, the regions of attraction, the backlash limit
    cycles' prediction), docs/robustness.md, docs/modeling.md, docs/controllers.md and README.md
    (the reproduction table, the servo, the as-run summary) are the output of
    tools/docs_numbers.py (make docs checks them all at once)."""
    module = _docs_numbers()
    grouped = {name for names in _BLOCK_GROUPS.values() for name in names}
    every = [name for blocks in module.BLOCKS.values() for name in blocks]
    assert grouped <= set(every)
    names = _BLOCK_GROUPS.get(group) or [name for name in every if name not in grouped]
    assert module.stale_blocks(names) == [], "stale numbers: run python tools/docs_numbers.py"


def test_protocol_pages_hello_wait_is_the_emulators_budget():
    """docs/protocol.md's wait behind 64 recorded HELLOs a tick: the host's HELLO is one of 65
    first HELLOs, answered with chance cookies_per_tick / 65 at each of its HELLOs (every
    hello_period), so the answered one is geometric: its mean and the shares within 10 and 20."""
    import inspect

    from edubal_drake.hardware.emulator import RobotConfig
    from edubal_drake.hardware.host_link import HostLink

    text = " ".join((REPO / "docs" / "protocol.md").read_text().split())
    found = re.search(r"at 64 a tick, (\d+) in 65, so the host's answered HELLO is on average its "
                      r"([\d.]+)st \(65 / \d+\), ([\d.]+) s after its first at 10 a second; (\d+) % "
                      r"are answered within its first 10 HELLOs \(0.9 s\), (\d+) % within 20", text)
    assert found, "docs/protocol.md lost its HELLO-wait sentence"
    config = RobotConfig()
    period = inspect.signature(HostLink).parameters["hello_period"].default
    p = config.cookies_per_tick / 65
    assert int(found.group(1)) == config.cookies_per_tick
    assert float(found.group(2)) == pytest.approx(1 / p, abs=0.05)
    assert float(found.group(3)) == pytest.approx(period * (1 / p - 1), abs=0.005)
    assert round(1.0 / period) == 10
    assert int(found.group(4)) == round(100 * (1 - (1 - p) ** 10))
    assert int(found.group(5)) == round(100 * (1 - (1 - p) ** 20))


def _prose(path) -> str:
    """A docs page with its line breaks and indentation folded into single spaces."""
    return " ".join((REPO / path).read_text().split())


def test_modeling_pages_motor_and_inertia_numbers_are_the_models():
    """docs/modeling.md's motor (resistance, stall torque, no-load speed, the paper's 0.18 N m as
    a share of the stall torque), reflected rotor inertia (and the mass it acts like on `p`),
    pitch inertia and the Hall encoder's speed quantum, at their printed precision, from the
    motor model (`motor_constants`), the parameters and the firmware's rates."""
    from edubal_drake.params import Params
    from edubal_drake.systems.motor import motor_constants

    params = Params()
    robot, motor = params.robot, params.motor
    c = motor_constants(motor, robot.wheel_inertia)
    stall = c.torque(motor.voltage_limit, 0.0)
    text = _prose("docs/modeling.md")

    found = re.search(r"i\.e\. ([\d.]+) ohm; stall torque ([\d.]+) N m at ([\d.]+) V", text)
    assert found, "docs/modeling.md lost its motor-resistance sentence"
    assert float(found.group(1)) == round(c.R, 1)
    assert float(found.group(2)) == round(stall, 2)
    assert float(found.group(3)) == motor.voltage_limit
    found = re.search(r"([\d.]+) rad/s/V at ([\d.]+) V is (\d+) rad/s, ([\d.]+) m/s no-load", text)
    assert found, "docs/modeling.md lost its no-load-speed sentence"
    no_load = motor.gain * motor.voltage_limit
    assert (float(found.group(1)), float(found.group(2))) == (motor.gain, motor.voltage_limit)
    assert int(found.group(3)) == round(no_load)
    assert float(found.group(4)) == round(no_load * robot.r, 2)
    found = re.search(r"([\d.]+) N m is (\d+) % of our stall torque", text)
    assert found and int(found.group(2)) == round(100 * float(found.group(1)) / stall)

    found = re.search(r"`N\^2 J_rotor = ([\d.e-]+) kg m\^2` per wheel, which acts like ([\d.]+) kg "
                      r"on `p`", text)
    assert found, "docs/modeling.md lost its reflected-inertia sentence"
    assert float(found.group(1)) == float(f"{motor.reflected_inertia:.1g}")
    assert float(found.group(2)) == round(2 * motor.reflected_inertia / robot.r**2, 1)
    found = re.search(r"which is `m l\^2 = ([\d.e-]+)`", text)
    assert found and float(found.group(1)) == float(f"{robot.pitch_inertia:.4g}")
    found = re.search(r"With the (\d+) counts of a Hall encoder the 1 kHz finite-difference speed "
                      r"has a ([\d.]+) rad/s quantum", text)
    assert found, "docs/modeling.md lost its encoder-quantum sentence"
    assert params.firmware.pi_rate_hz == 1000
    assert float(found.group(2)) == round(2 * math.pi / int(found.group(1)) * params.firmware.pi_rate_hz, 1)


def test_saturation_and_gear_loop_numbers_are_the_models():
    """The wheel-speed saturation of the region of attraction (docs/verification.md and
    docs/modeling.md) is `wheel_speed_limit`'s; the gear loop's rotor and load inertias in
    docs/verification.md are `gear_loop`'s."""
    from edubal_drake.analysis.backlash import gear_loop
    from edubal_drake.analysis.roa.continuous import wheel_speed_limit
    from edubal_drake.params import Params

    params = Params()
    for page in ("docs/verification.md", "docs/modeling.md"):
        found = re.search(r"`motor\.gain \* motor\.voltage_limit` = ([\d.]+) rad/s", _prose(page))
        assert found, f"{page} lost its saturation sentence"
        assert float(found.group(1)) == round(wheel_speed_limit(params), 1)
    loop = gear_loop(params)
    found = re.search(r"reflected inertia `N\^2 J_rotor` = ([\d.e-]+) kg m\^2, .*? plant's mass "
                      r"matrix, ([\d.e-]+) kg m\^2\) through the gap", _prose("docs/verification.md"))
    assert found, "docs/verification.md lost its gear-loop inertias"
    assert float(found.group(1)) == float(f"{loop.J_motor:.1g}")
    assert float(found.group(2)) == float(f"{loop.J_load:.2g}")


def test_the_example_courses_hand_in_count():
    """README and docs/course.md count the example course's hand-ins (its students' specs)."""
    count = len(list((REPO / "examples" / "course" / "students").glob("*/spec.yaml")))
    found = re.search(r"the example course's (\d+) hand-ins", _prose("README.md"))
    assert found and int(found.group(1)) == count
    found = re.search(r"The example course verifies (\d+) hand-ins", _prose("docs/course.md"))
    assert found and int(found.group(1)) == count


def test_controllers_page_right_half_plane_zero_is_the_plants():
    """docs/controllers.md's right-half-plane zero of the plant (what limits the H-infinity
    example's position bandwidth) is the zero of the reproduction's G(s)."""
    import numpy as np

    from edubal_drake.analysis.reproduce import reproduce

    found = re.search(r"near the plant's right-half-plane zero \(([\d.]+) rad/s\)",
                      _prose("docs/controllers.md"))
    assert found, "docs/controllers.md lost its right-half-plane zero"
    zeros = np.asarray(reproduce().computation.G_zeros)
    assert float(found.group(1)) == round(float(zeros.real.max()), 1)


def test_verification_pages_sampled_box_search_is_the_codes():
    """docs/verification.md's sampled-data box search: its grid and the largest loop it takes
    are :func:`certify_sampled_roa`'s defaults and ``BOX_SEARCH_MAX_STATES``."""
    import inspect

    from edubal_drake.analysis.roa import sampled

    text = _prose("docs/verification.md")
    tilts, ratios = inspect.signature(sampled.certify_sampled_roa).parameters["grid"].default
    assert f"fixed grid ({tilts} tilts from 8 to 70 deg x {ratios} ratios)" in text
    assert f"Loops of more than {sampled.BOX_SEARCH_MAX_STATES} states" in text
