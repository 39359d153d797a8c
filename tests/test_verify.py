"""edubal verify: specs, requirements, reports (Markdown, HTML, JSON, JUnit), exit codes."""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET

import pytest

from edubal_drake.params import ParamsError
from edubal_drake.verify import load_spec, run_verification

from .conftest import REPO, run_cli

SPECS = REPO / "examples" / "specs"

QUICK = """
name: quick
controller: {type: lqr4, rate_hz: 200, delay_samples: 1}
uncertainty:
  - {key: robot.l, low: 0.08, high: 0.09}
monte_carlo: {samples: 500, seed: 3}
requirements:
  phase_margin_deg: 30
  gain_margin_lower_db: 3
  stable_over_box: true
  min_stability_probability: 0.99
"""


def test_quick_spec_passes_with_values_from_the_margin_analysis():
    from edubal_drake.analysis.design import controller_gains
    from edubal_drake.analysis.linearize import linearize_servo_plant
    from edubal_drake.analysis.margins import analyse_margins
    from edubal_drake.params import ControllerConfig, Params

    result = run_verification(load_spec(text=QUICK))
    assert result.passed
    names = [r.name for r in result.requirements]
    assert names[0].startswith("nominal closed loop stable")
    assert {"phase margin", "stability probability (Monte Carlo)"} <= set(names)
    model = linearize_servo_plant(Params())
    gains = controller_gains(ControllerConfig(delay_samples=1), model)
    pm = analyse_margins(model, gains.K, gains.period, 1).loops[0].phase_margin_deg
    reported = next(r for r in result.requirements if r.name == "phase margin")
    assert float(reported.value.split()[0]) == pytest.approx(pm, rel=1e-3)


def test_reports_are_well_formed(tmp_path):
    result = run_verification(load_spec(text=QUICK), out=tmp_path)
    junit = ET.fromstring(result.to_junit())
    suite = junit.find("testsuite")
    assert int(suite.get("tests")) == len(result.requirements)
    assert int(suite.get("failures")) == 0
    data = json.loads(json.dumps(result.to_json(), default=float))
    assert data["passed"] is True and data["data"]["margins"]["loops"][0]["loop"] == "plant input"
    md = result.to_markdown()
    assert "| requirement |" in md and "Margins at every loop-breaking point" in md
    assert "<table>" in result.to_html()
    for name in result.figures.values():
        assert (tmp_path / name).read_bytes()[:4] == b"\x89PNG"


def test_bad_controller_fails_with_exit_1(tmp_path):
    result = run_cli("verify", str(SPECS / "bad_weak_tilt_gain.yaml"), "--out", str(tmp_path),
                     "--junit", str(tmp_path / "j.xml"))
    assert result.returncode == 1, result.stdout + result.stderr
    assert "FAIL" in result.stdout
    suite = ET.parse(tmp_path / "j.xml").getroot().find("testsuite")
    assert int(suite.get("failures")) >= 3


@pytest.mark.parametrize("text,key", [
    ("requirements: {phase_margin: 30}\n", "requirements.phase_margin"),
    ("uncertainty: [{key: robot.mass, low: 1, high: 2}]\n", "uncertainty[0]"),
    ("uncertainty: [{key: robot.l, low: 0.1, high: 0.05}]\n", "uncertainty[0]"),
    ("controller: {type: pid}\n", "controller.type"),
    ("params: {robot: {m: -1}}\n", "robot.m"),
    ("requirements: {scenarios: [moonwalk]}\n", "requirements.scenarios"),
    ("requirements: {stable_over_box: true}\n", "stable_over_box"),
    ("name: x\nbogus: 1\n", "bogus"),
    ("requirements: {disk_skew: 2}\n", "disk_skew"),
    ("roa: {samples: 0}\n", "roa.samples"),
    ("roa: {saturate: true}\n", "roa.saturate"),
])
def test_bad_specs_name_the_key(text, key):
    with pytest.raises(ParamsError, match=key.replace("[", r"\[").replace("]", r"\]")):
        load_spec(text=text)


ROA_SPEC = """
name: roa
controller: {type: lqr4, design: continuous}
roa: {samples: 30, rays: 2}
requirements: {min_certified_tilt_deg: LIMIT}
"""


def test_roa_requirement_against_the_simulated_boundary(tmp_path):
    """10 deg is certified; 40 deg cannot be: the simulated boundary from rest is below it."""
    ok = run_verification(load_spec(text=ROA_SPEC.replace("LIMIT", "10")), out=tmp_path)
    check = next(r for r in ok.requirements if r.name.startswith("certified tilt"))
    assert check.passed and "30/30 sampled states" in check.detail
    data = ok.data["region_of_attraction"]
    assert data["certified_tilt_deg"] < data["simulated_tilt_deg"] < 40
    assert (tmp_path / "roa_roa_slice.png").exists()
    too_much = run_verification(load_spec(text=ROA_SPEC.replace("LIMIT", "40")))
    assert not too_much.passed


def test_cli_bad_spec_exit_2(tmp_path):
    spec = tmp_path / "s.yaml"
    spec.write_text("requirements: {phase_margin: 30}\n")
    result = run_cli("verify", str(spec), "--out", str(tmp_path))
    assert result.returncode == 2
    assert len(result.stderr.strip().splitlines()) == 1 and "Traceback" not in result.stderr
    missing = run_cli("verify", str(tmp_path / "missing.yaml"))
    assert missing.returncode == 2 and "no such spec" in missing.stderr


@pytest.mark.slow
@pytest.mark.parametrize("name", ["paper_lqr4", "paper_siso"])
def test_paper_specs_pass(tmp_path, name):
    result = run_cli("verify", str(SPECS / f"{name}.yaml"), "--out", str(tmp_path))
    assert result.returncode == 0, result.stdout + result.stderr


def test_cli_dask_address_unreachable_exit_2(tmp_path):
    result = run_cli("verify", "--dask", "tcp://127.0.0.1:9", "--out", str(tmp_path))
    assert result.returncode == 2, result.stdout + result.stderr
    assert "--dask" in result.stderr and "Traceback" not in result.stderr
