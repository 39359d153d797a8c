"""verify's requirement robust_stability_margin: spec checks, a proved box, an unstable box."""

from __future__ import annotations

import json

import numpy as np
import pytest

from edubal_drake.params import ParamsError
from edubal_drake.verify import load_spec, run_verification

SPEC = """
name: robust
controller: {{type: lqr4, rate_hz: 200, delay_samples: 1, design: dlqr}}
uncertainty:
  - {{key: robot.l, low: {l_lo}, high: {l_hi}}}
  - {{key: robot.m, low: 0.93, high: 0.936}}
requirements:
  robust_stability_margin: {rm}
"""


def _spec(tmp_path, rm="{min: 1, model: ideal, seconds: 4}", l_lo=0.0855, l_hi=0.0859):
    path = tmp_path / "robust.yaml"
    path.write_text(SPEC.format(rm=rm, l_lo=l_lo, l_hi=l_hi))
    return path


@pytest.mark.parametrize("rm, key", [
    ("{min: -1}", "robust_stability_margin.min"),
    ("{min: .nan}", "robust_stability_margin.min"),
    ("{seconds: 0}", "robust_stability_margin.seconds"),
    ("{max_boxes: 0}", "robust_stability_margin.max_boxes"),
    ("{model: sampled}", "robust_stability_margin.model"),
    ("{tolerance: 2}", "robust_stability_margin.tolerance"),
])
def test_bad_robust_margin_settings_name_the_key(tmp_path, rm, key):
    with pytest.raises(ParamsError, match=key.replace(".", r"\.")):
        load_spec(_spec(tmp_path, rm))


def test_needs_an_uncertainty_box(tmp_path):
    path = tmp_path / "s.yaml"
    path.write_text("name: s\ncontroller: {type: lqr4, rate_hz: 200}\n"
                    "requirements:\n  robust_stability_margin: {min: 1}\n")
    with pytest.raises(ParamsError, match="needs an uncertainty list"):
        load_spec(path)


def test_a_proved_box_passes_and_dense_sampling_agrees(tmp_path):
    from edubal_drake.analysis.robust.sampled import stability_measure
    from edubal_drake.controllers import design_controller
    from edubal_drake.verify.spec import spec_params

    spec = load_spec(_spec(tmp_path))
    result = run_verification(spec)
    row = next(r for r in result.requirements if r.key == "robust_stability_margin")
    assert row.passed and row.model == "ideal" and "Proved" in row.detail
    entry = result.data["robust_stability_margin"]["ideal"]
    json.dumps(entry, allow_nan=False)
    assert entry["lower"] >= 1
    # The Monte Carlo's own model finds no unstable loop in the proved box.
    rng = np.random.default_rng(0)
    centre = np.array([0.0857, 0.933])
    half = np.array([0.0002, 0.003])
    pts = centre + entry["lower"] * half * rng.uniform(-1, 1, (20000, 2))
    params = spec_params(spec)
    designed = design_controller(spec.controller, params)
    law = designed.linear_law()
    measure = stability_measure(params, {"robot.l": pts[:, 0], "robot.m": pts[:, 1]}, law,
                                1.0 / designed.period, designed.delay_samples)
    assert measure.max() < 0


def test_a_box_holding_an_unstable_robot_fails_naming_the_point(tmp_path):
    spec = load_spec(_spec(tmp_path, "{min: 1, model: ideal, seconds: 3}", 0.1, 0.3))
    result = run_verification(spec)
    row = next(r for r in result.requirements if r.key == "robust_stability_margin")
    assert not row.passed
    entry = result.data["robust_stability_margin"]["ideal"]
    assert entry["upper"] < 1 and entry["lower"] <= entry["upper"]
    assert "unstable at" in row.sentence and "robot.l" in row.sentence
    assert 0.1 <= entry["destabilizing"]["values"]["robot.l"] <= 0.3
