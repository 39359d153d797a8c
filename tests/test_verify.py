"""edubal verify: specs, requirements, reports (Markdown, HTML, JSON, JUnit), exit codes."""

from __future__ import annotations

import json
import math
import xml.etree.ElementTree as ET

import numpy as np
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
  phase_margin_deg: {min: 30, at: [plant_input], model: ideal}
  gain_margin_lower_db: {min: 3, model: both}
  stable_over_box: true
  min_stability_probability: 0.99
"""


def _ideal_upper_gain_margin() -> float:
    """The upper gain margin of the ideal sampled loop at the plant input, by bisection on the
    eigenvalues of the closed loop written out here: the discrete LQR with one sample of compute
    delay remembers its last output m (applied now, and fed back by the gain's fifth entry);
    the plant receives k m: x+ = Ad x + k Bd m, m+ = -K_x x - k_5 m."""
    from edubal_drake.controllers import ControllerConfig, design_controller
    from edubal_drake.design import zoh_discretize
    from edubal_drake.linearize import linearize_servo_plant
    from edubal_drake.params import Params

    model = linearize_servo_plant(Params())
    gains = design_controller(ControllerConfig(delay_samples=1), Params())
    Ad, Bd = zoh_discretize(model.A, model.B, gains.period)
    K = np.asarray(gains.state_feedback)
    assert K.size == 5

    def stable(k):
        top = np.hstack([Ad, k * Bd])
        bottom = np.concatenate([-K[:4], [-K[4]]]).reshape(1, 5)
        return np.max(np.abs(np.linalg.eigvals(np.vstack([top, bottom])))) < 1

    lo, hi = 1.0, 100.0
    assert stable(lo) and not stable(hi)
    for _ in range(60):
        mid = (lo * hi) ** 0.5
        lo, hi = (mid, hi) if stable(mid) else (lo, mid)
    return lo


def test_quick_spec_checks_each_point_and_model():
    result = run_verification(load_spec(text=QUICK))
    assert result.passed, [r.name for r in result.requirements if not r.passed]
    names = [r.name for r in result.requirements]
    assert names[:2] == ["nominal closed loop stable [as_run]", "nominal closed loop stable [ideal]"]
    assert "phase margin [ideal, plant input]" in names
    assert not any(n.startswith("phase margin [as_run") for n in names)
    lower = [n for n in names if n.startswith("lower gain margin")]
    assert len(lower) == 6 + 6  # every point of both models (the controller output in both)
    assert "lower gain margin (gain reduction tolerated) [as_run, controller output]" in lower


@pytest.mark.parametrize("offset_db,passes", [(-0.05, True), (0.05, False)])
def test_verdict_flips_at_the_true_margin(offset_db, passes):
    """A requirement just below the true upper gain margin passes, just above it fails."""
    true_db = 20 * math.log10(_ideal_upper_gain_margin())
    text = f"""
name: flip
controller: {{type: lqr4, rate_hz: 200, delay_samples: 1}}
requirements:
  gain_margin_upper_db: {{min: {true_db + offset_db}, at: [plant_input], model: ideal}}
"""
    result = run_verification(load_spec(text=text))
    check = next(r for r in result.requirements if r.name.startswith("upper gain margin"))
    assert check.passed is passes


def test_reports_are_well_formed(tmp_path):
    result = run_verification(load_spec(text=QUICK), out=tmp_path)
    junit = ET.fromstring(result.to_junit())
    suite = junit.find("testsuite")
    assert int(suite.get("tests")) == len(result.requirements)
    assert int(suite.get("failures")) == 0
    names = [case.get("name") for case in suite.findall("testcase")]
    assert "phase margin [ideal, plant input]" in names
    # Strict JSON (RFC 8259): json refuses NaN and Infinity with allow_nan=False.
    data = json.loads(json.dumps(result.to_json(), allow_nan=False))
    assert data["passed"] is True
    for model, first in (("ideal", "plant input"), ("as_run", "plant input")):
        loops = data["data"]["margins"][model]["loops"]
        assert loops[0]["loop"] == first
        for loop in loops:
            assert {"loop", "stable", "gain_margin_lower", "gain_margin_upper", "phase_margin_deg",
                    "delay_margin_s", "disk_margin"} <= set(loop)
    as_run = {lp["loop"] for lp in data["data"]["margins"]["as_run"]["loops"]}
    assert {"controller output", "sensor phi", "sensor phi_dot", "sensor theta",
            "sensor theta_dot"} <= as_run
    # The continuous-time sensor phi loop of the ideal model has no finite upper gain margin
    # only when unbounded; unbounded values are null, never Infinity.
    assert "Infinity" not in json.dumps(result.to_json())
    md = result.to_markdown()
    assert "| requirement |" in md and "ideal and as-run" in md
    html = result.to_html()
    assert "<table" in html and "id='matrix-as_run'" in html and "phase margin" in html
    for name in result.figures.values():
        assert (tmp_path / name).read_bytes()[:4] == b"\x89PNG"


def test_bad_controller_fails_with_exit_1(tmp_path):
    """The weak tilt gains: the ideal loop is unstable, so every ideal-model margin check fails
    with it (gated), and the as-run sensor-side phase margins fail on their own."""
    result = run_cli("verify", str(SPECS / "bad_weak_tilt_gain.yaml"), "--out", str(tmp_path),
                     "--junit", str(tmp_path / "j.xml"))
    assert result.returncode == 1, result.stdout + result.stderr
    assert "FAIL" in result.stdout
    suite = ET.parse(tmp_path / "j.xml").getroot().find("testsuite")
    failed = {case.get("name") for case in suite.findall("testcase")
              if case.find("failure") is not None}
    assert "nominal closed loop stable [ideal]" in failed
    assert "phase margin [as_run, sensor phi_dot]" in failed
    assert "stable over the uncertainty box (worst-case search, sampled) [ideal]" in failed
    assert "scenario paper-fig7" in failed


UNSTABLE = """
name: unstable
controller: {type: lqr4, K: [0.1, 2.0, 90.0, 15.0], rate_hz: 200, delay_samples: 0}
requirements:
  phase_margin_deg: {min: 0, model: both}
  gain_margin_upper_db: {min: 0, model: both}
"""


def test_an_unstable_controller_fails_every_margin_even_with_zero_limits():
    """Positive feedback (the paper's gains with the wrong sign): unstable on both models, and
    the margins (zero by the gate) cannot pass even a requirement of 0."""
    result = run_verification(load_spec(text=UNSTABLE))
    assert not result.passed
    by_name = {r.name: r for r in result.requirements}
    assert not by_name["nominal closed loop stable [as_run]"].passed
    assert not by_name["nominal closed loop stable [ideal]"].passed
    margins = [r for r in result.requirements if "margin" in r.name]
    assert margins and not any(r.passed for r in margins)


@pytest.mark.parametrize("text,key", [
    ("requirements: {phase_margin: 30}\n", "requirements.phase_margin"),
    ("uncertainty: [{key: robot.mass, low: 1, high: 2}]\n", "uncertainty[0]"),
    ("uncertainty: [{key: robot.l, low: 0.1, high: 0.05}]\n", "uncertainty[0]"),
    ("controller: {type: pidd}\n", "controller.type"),
    ("params: {robot: {m: -1}}\n", "robot.m"),
    ("requirements: {scenarios: [moonwalk]}\n", "requirements.scenarios"),
    ("requirements: {stable_over_box: true}\n", "stable_over_box"),
    ("name: x\nbogus: 1\n", "bogus"),
    ("requirements: {disk_skew: 2}\n", "disk_skew"),
    ("requirements: {phase_margin_deg: {min: 30, at: [wheel]}}\n", "phase_margin_deg.at"),
    ("requirements: {phase_margin_deg: {min: 30, at: ['sensor:psi'], model: ideal}}\n",
     "phase_margin_deg.at"),
    ("requirements: {phase_margin_deg: {min: 30, model: real}}\n", "phase_margin_deg.model"),
    ("requirements: {phase_margin_deg: {at: [plant_input]}}\n", "phase_margin_deg.min"),
    ("requirements: {disk_margin: {min: .nan}}\n", "disk_margin"),
    ("requirements: {gain_margin_upper_db: {min: 6, where: x}}\n", "gain_margin_upper_db.where"),
    ("controller: {type: lqr4, rate_hz: 300}\n", "controller.rate_hz"),
    ("params: {sensors: {imu_rate_hz: 500}}\n", "sensors.imu_rate_hz"),
    ("roa: {samples: 0}\n", "roa.samples"),
    ("roa: {saturate: true}\n", "roa.saturate"),
])
def test_bad_specs_name_the_key(text, key):
    with pytest.raises(ParamsError, match=key.replace("[", r"\[").replace("]", r"\]")):
        load_spec(text=text)


ROA_SPEC = """
name: roa
controller: {type: lqr4, design: continuous}
roa: {samples: 30, rays: 2, volume_samples: 32}
requirements: {min_certified_tilt_deg: LIMIT}
"""


def test_roa_requirement_against_the_simulated_boundary(tmp_path):
    """10 deg is certified; 40 deg cannot be: the simulated boundary from rest is below it."""
    ok = run_verification(load_spec(text=ROA_SPEC.replace("LIMIT", "10")), out=tmp_path)
    check = next(r for r in ok.requirements if r.name.startswith("certified tilt"))
    assert check.passed and "30/30 sampled states" in check.detail
    assert "falsification search found no counterexample" in check.detail
    data = ok.data["region_of_attraction"]
    assert data["certified_tilt_deg"] < data["simulated_tilt_deg"] < 40
    assert not data["falsification"]["counterexample"]
    assert data["volume"]["samples"] == 32 and data["volume"]["certified_diverging"] == 0
    assert (tmp_path / "roa_roa_slice.png").exists()
    # the sampled-data loop as the firmware samples it (200 Hz, no delay for this spec)
    sampled = next(r for r in ok.requirements if "sampled-data" in r.name)
    assert sampled.passed and "30/30 sampled states" in sampled.detail
    s_data = ok.data["region_of_attraction_sampled"]
    assert s_data["period_s"] == 0.005 and s_data["delay_samples"] == 0
    assert 10 <= s_data["certified_tilt_deg"] < s_data["simulated_tilt_deg"]
    assert not s_data["falsification"]["counterexample"]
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
def test_paper_lqr4_spec_fails_at_the_sensor_side_as_it_runs(tmp_path):
    """The finding of the as-run model: the paper's LQR-4 at 200 Hz with a sample of delay passes
    every ideal-model and robustness check, and fails the 30 deg phase margin at the wheel-speed
    sensor as the firmware runs it."""
    result = run_cli("verify", str(SPECS / "paper_lqr4.yaml"), "--out", str(tmp_path))
    assert result.returncode == 1, result.stdout + result.stderr
    data = json.loads((tmp_path / "paper-lqr4.json").read_text())
    checks = {r["name"]: r["passed"] for r in data["requirements"]}
    assert checks["phase margin [as_run, sensor phi_dot]"] is False
    assert all(passed for name, passed in checks.items() if "[ideal" in name)
    assert checks["scenario paper-fig7"] is True


@pytest.mark.slow
def test_paper_lqr4_ideal_spec_passes(tmp_path):
    result = run_cli("verify", str(SPECS / "paper_lqr4_ideal.yaml"), "--out", str(tmp_path))
    assert result.returncode == 0, result.stdout + result.stderr


def test_cli_dask_address_unreachable_exit_2(tmp_path):
    result = run_cli("verify", "--dask", "tcp://127.0.0.1:9", "--out", str(tmp_path))
    assert result.returncode == 2, result.stdout + result.stderr
    assert "--dask" in result.stderr and "Traceback" not in result.stderr


def test_every_example_spec_loads_and_broken_ones_have_a_twin():
    """examples/specs: valid specs (make controllers runs them: the twins pass, *_broken fail)."""
    from edubal_drake.verify import load_spec

    from .conftest import REPO

    specs = sorted((REPO / "examples" / "specs").glob("*.yaml"))
    names = {p.stem for p in specs}
    for path in specs:
        spec = load_spec(path)
        assert spec.name
        if path.stem.endswith("_broken"):
            assert path.stem[:-len("_broken")] in names


def test_every_point_of_both_models_can_be_required():
    """A requirement at any point of either model is checked there (none is missing)."""
    from edubal_drake.verify import POINTS, load_spec, run_verification

    points = sorted({p for model in POINTS.values() for p in model})
    at = ", ".join(f"'{p.replace(' ', '_') if not p.startswith('sensor') else p.replace(' ', ':')}'"
                   for p in points)
    spec = load_spec(text=f"name: all-points\ncontroller: {{type: lqr4, delay_samples: 1}}\n"
                          f"requirements: {{phase_margin_deg: {{min: 1, at: [{at}], model: both}}}}\n")
    result = run_verification(spec)
    names = [r.name for r in result.requirements if r.name.startswith("phase margin")]
    assert len(names) == sum(len(v) for v in POINTS.values())


def test_a_law_with_too_many_states_gets_the_continuous_row_not_checked():
    """The continuous certificate takes at most MAX_ROA_LAW_STATES law states: a 13-state law
    is said not checked before any solve (its child is never started)."""
    import yaml

    from edubal_drake.verify.checks import MAX_ROA_LAW_STATES, _start_continuous_certificate
    from edubal_drake.verify.spec import spec_params

    n = MAX_ROA_LAW_STATES + 1
    text = yaml.safe_dump({"name": "many", "controller": {
        "type": "state_space", "rate_hz": 200.0, "delay_samples": 1,
        "A": (0.1 * np.eye(n)).tolist(), "B": np.zeros((n, 4)).tolist(),
        "C": np.zeros((1, n)).tolist(), "D": [[0.9, 2.6, 104.0, 17.3]]}})
    spec = load_spec(text=text)

    class NoChildren:
        def submit(self, *args, **kwargs):
            raise AssertionError("no certificate is started for this law")

    kind, reason, law = _start_continuous_certificate(spec, spec_params(spec), spec.designed,
                                                      NoChildren())
    assert kind == "error" and law is None
    assert f"{n} states is not checked" in reason


def test_a_loop_too_large_for_the_region_of_attraction_is_not_checked_quickly():
    """20 samples of delay make a 44-state sampled loop (4 + 20 law memory + 20 delay): both
    rows say it is not checked instead of running their programs (which ran past 90 s)."""
    from edubal_drake.verify import load_spec, run_verification

    spec = load_spec(text="name: d20\ncontroller: {type: lqr4, rate_hz: 200, delay_samples: 20, "
                          "design: dlqr}\nrequirements: {min_certified_tilt_deg: 1}\n")
    result = run_verification(spec)
    rows = [r for r in result.requirements if r.key == "min_certified_tilt_deg"]
    assert len(rows) == 2 and not any(r.passed for r in rows)
    assert all("is not checked: the certificates take at most 16" in (r.detail + r.sentence) for r in rows)
