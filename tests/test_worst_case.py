"""Worst-case disk margins with bounds (edubal_drake.analysis.robust.worst_case) against the
margins module's broken loops (another formulation: the paper's closed-form model and the
project's frequency-domain disk margin), the disk's closed forms, dense sampling inside a
certified box, and the loop closed with the reported destabilizing factor."""

from __future__ import annotations

import math

import numpy as np
import pytest

from edubal_drake.analysis.margins import _closed, broken_loop_margins
from edubal_drake.analysis.models.as_run import IdealModel
from edubal_drake.analysis.robust.families import IdealFamily
from edubal_drake.analysis.robust.sampled import Uncertain, _as_law
from edubal_drake.analysis.robust.worst_case import (
    disk_gain_phase,
    disk_margins_at,
    worst_case_disk_margin,
)
from edubal_drake.controllers import Lqr, design_controller
from edubal_drake.linearize import closed_form_model
from edubal_drake.params import Params, copy_params

from .conftest import REPO

PARAMS = Params()
BOX = [Uncertain("robot.l", 0.075, 0.095), Uncertain("robot.m", 0.85, 1.05),
       Uncertain("servo.t_em", 0.085, 0.115), Uncertain("servo.K", 0.9, 1.1)]


@pytest.fixture(scope="module")
def paper_law():
    return design_controller(Lqr(type="lqr4", rate_hz=200, delay_samples=1, design="dlqr"), PARAMS)


def _margins_module_loop(designed, values: dict, point: str = "plant input"):
    """The loop of the robot ``values`` broken at ``point`` through the margins module: the
    paper's closed-form model and the law as IdealModel builds them (not the family's)."""
    law, rate, delay = _as_law(designed, None, None)
    model = closed_form_model(copy_params(PARAMS, values))
    return IdealModel(model.A, model.B, law, delay).broken(point)


POINTS = ("plant input", "sensor phi", "sensor phi_dot", "sensor theta", "sensor theta_dot")


@pytest.mark.parametrize("skew", [0.0, 0.5, -0.5])
@pytest.mark.parametrize("point", POINTS)
def test_the_disk_margin_at_a_point_is_the_margins_modules(paper_law, skew, point):
    family = IdealFamily(PARAMS, BOX, paper_law)
    points = np.array([family.centre, family.centre - family.half_width,
                       family.centre + np.array([1, -1, 1, -1]) * family.half_width])
    ours = disk_margins_at(family, points, skew, point=point)
    for values, alpha in zip(points, ours):
        loop = _margins_module_loop(paper_law, dict(zip(family.keys, values)), point)
        assert alpha == pytest.approx(broken_loop_margins(loop, skew).disk_margin, rel=1e-4)


@pytest.mark.parametrize("point", POINTS)
def test_without_a_delay_and_with_law_states_the_points_are_the_margins_modules(point):
    """A dynamic law (LQG: observer states) without a compute delay: b depends on the robot."""
    from edubal_drake.controllers import load_controller

    text = (REPO / "examples" / "controllers" / "lqg_observer.yaml").read_text()
    designed = design_controller(load_controller(text=text.replace("delay_samples: 1",
                                                                   "delay_samples: 0")), PARAMS)
    assert designed.delay_samples == 0 and designed.linear_law().states > 0
    family = IdealFamily(PARAMS, BOX, designed)
    values = family.centre + np.array([0.7, -0.3, 0.5, -1.0]) * family.half_width
    ours = disk_margins_at(family, values[None], point=point)[0]
    loop = _margins_module_loop(designed, dict(zip(family.keys, values)), point)
    assert ours == pytest.approx(broken_loop_margins(loop).disk_margin, rel=1e-4)


def test_a_sensor_point_is_bounded_on_a_small_box(paper_law):
    family = IdealFamily(PARAMS, BOX, paper_law)
    result = worst_case_disk_margin(family, scale=0.02, seconds=600, max_boxes=1500,
                                    point="sensor theta")
    assert 0 < result.lower <= result.upper and result.at == "sensor theta"
    loop = _margins_module_loop(paper_law, result.point, "sensor theta")
    assert broken_loop_margins(loop).disk_margin == pytest.approx(result.upper, rel=1e-4)
    samples = family.centre + 0.02 * family.half_width * np.random.default_rng(5).uniform(-1, 1, (100, 4))
    assert disk_margins_at(family, samples, point="sensor theta").min() >= result.lower


@pytest.mark.parametrize("alpha", [0.2, 0.6, 1.2, 1.9])
def test_the_balanced_disk_gives_the_closed_form_gain_and_phase_margins(alpha):
    """Seiler, Packard and Gahinet (2020), skew 0: gains (1 -+ a/2) / (1 +- a/2), phase
    2 atan(a/2)."""
    lo, hi, phase = disk_gain_phase(alpha, 0.0)
    assert lo == pytest.approx((1 - alpha / 2) / (1 + alpha / 2), rel=1e-12)
    assert hi == pytest.approx((1 + alpha / 2) / (1 - alpha / 2), rel=1e-12)
    assert phase == pytest.approx(2 * math.atan(alpha / 2), rel=1e-12)


def test_a_skewed_disk_has_its_closed_form_gain_limits():
    """Skew 1: f = 1 / (1 - delta), |delta| <= a, so the real points 1 / (1 + a), 1 / (1 - a)."""
    lo, hi, _ = disk_gain_phase(0.5, 1.0)
    assert (lo, hi) == pytest.approx((1 / 1.5, 2.0), rel=1e-12)


class _DelayedScalarLoop:
    """x+ = a x + u_delayed, u = -k x one sample late, a in [0.9, 1.0]: L(z) = k / (z (z - a)).
    A family outside EduBal's model (the test's own matrices and derivatives)."""

    keys, discrete, rate_hz, max_scale = ("a",), True, 1.0, 2.0
    k = 0.2

    def __init__(self):
        self.centre, self.half_width = np.array([0.95]), np.array([0.05])

    def matrices(self, points):
        a = np.atleast_2d(points)[:, 0]
        F = np.zeros((len(a), 2, 2))
        F[:, 0, 0], F[:, 0, 1], F[:, 1, 0] = a, 1.0, -self.k
        return F

    def centred(self, lo, hi):
        from edubal_drake.analysis.robust.interval import IntervalMatrix

        lo = np.atleast_2d(lo)
        dF = np.zeros((len(lo), 2, 2))
        dF[:, 0, 0] = 1.0
        return IntervalMatrix(self.matrices(0.5 * (lo + np.atleast_2d(hi)))), [IntervalMatrix(dF)]

    def loop_point(self, lo, hi, point="plant input"):
        from edubal_drake.analysis.robust.interval import IntervalMatrix

        assert point == "plant input"
        b = np.zeros((len(np.atleast_2d(lo)), 2, 1))
        b[:, 1, 0] = 1.0
        return IntervalMatrix(b), np.array([-self.k, 0.0])


def test_a_family_outside_edubal_is_bounded_around_its_sensitivity_peak():
    """The worst disk margin of the scalar loop, min over a of 1 / max |S - 1/2| with
    S = z (z - a) / (z (z - a) + k) on dense grids of a and z, lies between the bounds."""
    family = _DelayedScalarLoop()
    result = worst_case_disk_margin(family, seconds=600, max_boxes=2000, tolerance=0.02)
    z = np.exp(1j * np.linspace(0, np.pi, 20001))
    worst = min(1 / np.max(np.abs(z * (z - a) / (z * (z - a) + family.k) - 0.5))
                for a in np.linspace(0.9, 1.0, 201))
    assert result.lower <= worst * (1 + 1e-9)
    assert result.upper == pytest.approx(worst, rel=1e-4)
    assert result.lower >= worst / 1.03


@pytest.fixture(scope="module")
def small_box_result(paper_law):
    family = IdealFamily(PARAMS, BOX, paper_law)
    return family, worst_case_disk_margin(family, scale=0.05, seconds=600, max_boxes=3000,
                                          tolerance=0.05)


def test_a_small_box_is_bounded_and_the_bounds_hold_for_dense_samples(small_box_result):
    family, result = small_box_result
    assert 0 < result.lower <= result.upper
    assert result.lower > 0.5 * result.upper        # the proof gets near the attained value
    rng = np.random.default_rng(7)
    lo = family.centre - 0.05 * family.half_width
    hi = family.centre + 0.05 * family.half_width
    points = lo + (hi - lo) * rng.random((300, len(lo)))
    alphas = disk_margins_at(family, points)
    assert alphas.min() >= result.lower
    # the attained value is not beaten by much by any sample (the search found the worst)
    assert alphas.min() >= result.upper * (1 - 1e-3)


def test_the_upper_bound_is_attained_and_its_factor_destabilizes_the_loop(paper_law, small_box_result):
    """At the reported point, the margins module's loop has the reported disk margin, and
    closing it with the reported gain-phase factor puts an eigenvalue on the unit circle at
    the reported frequency."""
    _family, result = small_box_result
    loop = _margins_module_loop(paper_law, result.point)
    assert broken_loop_margins(loop).disk_margin == pytest.approx(result.upper, rel=1e-4)
    f = result.destabilizing_gain * np.exp(1j * math.radians(result.destabilizing_phase_deg))
    eig = np.linalg.eigvals(_closed(loop, f))
    k = int(np.argmax(np.abs(eig)))
    assert abs(eig[k]) == pytest.approx(1.0, abs=1e-6)
    assert abs(np.angle(eig[k])) * 200.0 == pytest.approx(result.frequency_rad_s, rel=1e-3)
    # the factor lies on the boundary of the disk D(upper, 0): |delta| = 1 for
    # f = (1 + delta a / 2) / (1 - delta a / 2)
    delta = 2 * (f - 1) / (result.upper * (f + 1))
    assert abs(delta) == pytest.approx(1.0, rel=1e-6)


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_the_lower_bound_never_exceeds_the_upper_on_random_boxes_and_laws(seed):
    rng = np.random.default_rng(seed)
    Q = np.diag(10.0 ** rng.uniform(-2, 2, 4))
    designed = design_controller(Lqr(type="lqr4", rate_hz=float(rng.choice([100, 200, 400])),
                                     delay_samples=int(rng.integers(0, 2)), Q=Q.tolist(),
                                     R=[[float(10.0 ** rng.uniform(0, 3))]]), PARAMS)
    widths = rng.uniform(0.002, 0.03, 4)
    box = [Uncertain(u.key, c * (1 - w), c * (1 + w)) for u, w in zip(BOX, widths)
           for c in [0.5 * (u.low + u.high)]]
    family = IdealFamily(PARAMS, box, designed)
    result = worst_case_disk_margin(family, seconds=600, max_boxes=300, seed=seed)
    assert 0 <= result.lower <= result.upper
    samples = family.centre + family.half_width * rng.uniform(-1, 1, (60, 4))
    assert disk_margins_at(family, samples).min() >= result.lower


def test_a_continuous_law_is_bounded_over_the_whole_axis():
    """The paper's continuous LQR row (u = -K x, no rate): the imaginary axis to infinity."""
    from edubal_drake.design import design_lqr4

    box = [Uncertain("robot.m", 0.94, 0.96)]
    family = IdealFamily(PARAMS, box, design_lqr4(closed_form_model(PARAMS)).ravel())
    result = worst_case_disk_margin(family, seconds=600, max_boxes=1000)
    assert not result.discrete and 0 < result.lower <= result.upper
    samples = family.centre + family.half_width * np.linspace(-1, 1, 41)[:, None]
    assert disk_margins_at(family, samples).min() >= result.lower


def test_bad_arguments_are_named(paper_law):
    family = IdealFamily(PARAMS, BOX, paper_law)
    with pytest.raises(ValueError, match="scale"):
        worst_case_disk_margin(family, scale=0.0)
    with pytest.raises(ValueError, match="skew"):
        worst_case_disk_margin(family, skew=2.0)


SPEC = """name: wc-disk
controller: {type: lqr4, rate_hz: 200, delay_samples: 1, design: dlqr}
uncertainty:
  - {key: robot.l, low: 0.075, high: 0.095}
  - {key: robot.m, low: 0.85, high: 1.05}
  - {key: servo.t_em, low: 0.085, high: 0.115}
  - {key: servo.K, low: 0.9, high: 1.1}
requirements:
  worst_case_disk_margin: {WC}
"""


@pytest.mark.parametrize("wc, passes", [("{min: 0.4, scale: 0.01, seconds: 600, max_boxes: 600}", True),
                                        ("{min: 0.7, scale: 0.05, seconds: 600, max_boxes: 300}", False),
                                        ("{min: 0.3, at: 'sensor:theta', scale: 0.02, seconds: 600, "
                                         "max_boxes: 1500}",
                                         True)])
def test_verify_judges_the_certified_lower_bound(wc, passes):
    """(The effort is bounded by sub-boxes, not seconds, so the result does not depend on the
    machine.) 0.4 is proved on the box scaled by 0.01; 0.7 is above the nominal margin (0.632, the margins
    module), so the attained bound fails it and the sentence names the worst robot."""
    from edubal_drake.verify import load_spec, run_verification

    result = run_verification(load_spec(text=SPEC.replace("{WC}", wc)))
    (req,) = [r for r in result.requirements if r.key == "worst_case_disk_margin"]
    entry = result.data["worst_case_disk_margin"]["ideal"]
    assert req.passed is passes and req.model == "ideal"
    assert entry["lower"] <= entry["upper"]
    if passes:
        assert entry["lower"] >= 0.4
    else:
        assert entry["upper"] < 0.7 and "falls to" in req.sentence


@pytest.mark.parametrize("wc, field", [
    ("{min: 0.3, model: as_run}", "requirements.worst_case_disk_margin.model"),
    ("{min: 0.3, at: 'controller output'}", "requirements.worst_case_disk_margin.at"),
    ("{min: 0.3, at: '../x'}", "requirements.worst_case_disk_margin.at"),
    ("{min: -1}", "requirements.worst_case_disk_margin.min"),
    ("{min: 0.3, seconds: 1e9}", "requirements.worst_case_disk_margin.seconds"),
    ("{min: 0.3, max_boxes: 0}", "requirements.worst_case_disk_margin.max_boxes"),
    # robot.m's box 0.85 .. 1.05 scaled by 60 would reach negative masses
    ("{min: 0.3, scale: 60}", "requirements.worst_case_disk_margin.scale"),
])
def test_bad_worst_case_fields_are_named(wc, field):
    from edubal_drake.params import ParamsError
    from edubal_drake.verify import load_spec

    with pytest.raises(ParamsError) as err:
        load_spec(text=SPEC.replace("{WC}", wc))
    assert field in str(err.value) and "\n" not in str(err.value)


def test_a_disk_within_ulps_of_a_singular_point_is_never_passed():
    """z I - [[0, -1], [-1, 0]] = [[z, 1], [1, z]] is singular at z = 1; a z disk about 1 whose
    radius is a few ulps short of 1 holds z = 1 (found by review: the reciprocal of a pivot
    accepted within ulps of 0 had a negative radius, and both tests then passed it)."""
    from edubal_drake.analysis.robust.interval import IntervalMatrix
    from edubal_drake.analysis.robust.worst_case import _solve
    from edubal_drake.analysis.robust.zero_exclusion import nonsingular_on_cells

    XT = IntervalMatrix(np.eye(2))
    A = IntervalMatrix(np.array([[0.0, -1.0], [-1.0, 0.0]]))
    u = 2.0**-53
    radii = np.array([1 - k * u for k in range(0, 200)])
    centres = np.ones(len(radii), dtype=complex)
    assert not nonsingular_on_cells(XT, A, centres, radii).any()
    ok, _yc, yr = _solve(XT, A, IntervalMatrix(np.array([[1.0], [0.0]])), centres, radii)
    assert not np.any(ok & np.all(np.isfinite(yr) & (yr >= 0), axis=1))
    # 1 / z on the disk: no finite bound is claimed where the disk nearly reaches 0
    ok1, _c, r1 = _solve(IntervalMatrix(np.eye(1)), IntervalMatrix(np.zeros((1, 1))),
                         IntervalMatrix(np.ones((1, 1))), centres, radii)
    assert np.all(~ok1 | (r1[:, 0] >= 0))
    assert np.all(~ok1 | (r1[:, 0] >= 1.0 / (1 - radii) - 1.0 - 1e-6))


@pytest.mark.parametrize("how", ["script", "module"])
def test_the_study_writes_its_table_figure_and_json(tmp_path, how):
    """(0.001 of the box is proved by one sub-box in a few seconds: 120 s is never binding.)"""
    import json
    import subprocess
    import sys

    from .conftest import REPO

    run = [str(REPO / "analysis" / "worst_case_disk.py")] if how == "script" else \
        ["-m", "edubal_drake.studies.worst_case_disk"]
    bad = subprocess.run([sys.executable, *run, "--scales", "0.1,x", "--out", str(tmp_path)],
                         capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert bad.returncode == 2 and bad.stderr.count("\n") == 1 and "--scales" in bad.stderr
    done = subprocess.run([sys.executable, *run, "--scales", "0.001", "--seconds", "120", "--out",
                           str(tmp_path)], capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    data = json.loads((tmp_path / "worst_case_disk.json").read_text())
    (entry,) = data["results"]
    assert 0 < entry["lower"] <= entry["upper"] and "| 0.001 |" in done.stdout
    assert (tmp_path / "worst_case_disk.png").stat().st_size > 10_000


def test_a_box_holding_an_unstable_robot_has_no_margin_and_says_so(paper_law):
    """The paper LQR's ideal loop is unstable at 4.72 box half-widths (docs/robustness.md's
    upper bound of the stability margin): at 5 there is a robot without a disk margin."""
    family = IdealFamily(PARAMS, BOX, paper_law)
    result = worst_case_disk_margin(family, scale=min(5.0, family.max_scale), seconds=600,
                                    max_boxes=50)
    assert result.upper == 0 and result.lower == 0
    assert "unstable" in result.statement() and "nan" not in result.statement()
    loop = _margins_module_loop(paper_law, result.point)
    assert np.max(np.abs(np.linalg.eigvals(loop.A + loop.B @ np.linalg.solve(
        np.eye(loop.D.shape[0]) - loop.D, loop.C)))) > 1.0


def test_the_docs_numbers_of_the_paper_box_are_the_codes(paper_law):
    """docs/robustness.md's nominal disk margin and the margins of the whole box's worst robot
    (its upper bound, which does not depend on the effort: seeded points, a fixed search)."""
    text = (REPO / "docs" / "robustness.md").read_text()
    family = IdealFamily(PARAMS, BOX, paper_law)
    nominal = disk_margins_at(family, family.centre[None])[0]
    assert f"The nominal robot's disk margin is {nominal:.3f}" in text
    upper = worst_case_disk_margin(family, seconds=600, max_boxes=1).upper
    lo, hi, phase = disk_gain_phase(upper)
    assert f"keeps {upper:.3f}: gains within\n[{lo:.3f}, {hi:.2f}] and {math.degrees(phase):.1f} deg" in text
