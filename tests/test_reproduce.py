"""The paper's Sections 2-3 reproduced, checked against the printed numbers."""

from __future__ import annotations

import control
import numpy as np
import pytest

from edubal_drake import paper
from edubal_drake.analysis.reproduce import reproduce, routh_critical_gain_quartic
from edubal_drake.design import design_motor_pi
from edubal_drake.params import Params, replace


def test_no_row_disagrees(paper_reproduction):
    bad = [r for r in paper_reproduction.rows if r.verdict in ("MISMATCH", "FAILS")]
    assert not bad, bad
    assert paper_reproduction.ok


def test_printed_values_at_printed_precision_with_unrounded_l():
    """The paper's numbers are all reproduced at printed precision for l = 0.08575 m,
    inside the rounding interval of the printed l = 8.57e-2 m (docs/modeling.md)."""
    params = replace(Params(), **{"robot.l": 0.08575})
    result = reproduce(params, rounding_check=False)
    values = result.computation.printed_counterparts()
    for pv in paper.PRINTED:
        if pv.key == "servo_t_em":
            continue  # a documented deviation, tested below
        assert abs(values[pv.key] - pv.value) <= pv.half_unit, (pv.key, values[pv.key], pv.value)


@pytest.mark.parametrize("key", [pv.key for pv in paper.PRINTED if pv.key != "servo_t_em"])
def test_printed_parameters_within_rounding(paper_reproduction, key):
    """With the printed parameters, each printed number is either reproduced at its printed
    precision or lies in the range spanned by the parameters' rounding intervals."""
    pv = paper.printed(key)
    lo, hi = paper_reproduction.rounding_ranges[key]
    assert lo - pv.half_unit <= pv.value <= hi + pv.half_unit
    computed = paper_reproduction.computation.printed_counterparts()[key]
    assert abs(computed - pv.value) / abs(pv.value) < 2e-3


def test_open_loop_unstable_and_controllable(paper_reproduction):
    c = paper_reproduction.computation
    assert np.sum(c.eigenvalues.real > 1e-9) == 1
    assert c.controllability_rank == 4


def test_siso_plant_integrator_and_nonminimum_phase_zero(paper_reproduction):
    c = paper_reproduction.computation
    assert np.min(np.abs(c.G_poles)) < 1e-9
    # Zeros of the printed numerator -27.96 s^2 + 1297: +-sqrt(1297 / 27.96).
    z = np.sqrt(1297 / 27.96)
    assert np.sort(c.G_zeros.real) == pytest.approx([-z, z], rel=1e-3)


def test_kp_058_stabilizes_and_nyquist_agrees(paper_reproduction):
    c = paper_reproduction.computation
    assert np.all(c.closed_loop_poles_kp.real < 0)
    # Nyquist criterion as a second method: L = 0.58 G has no RHP pole (the
    # integrator is indented), so a stable loop needs zero net encirclements.
    response = control.nyquist_response(paper.KP_NYQUIST * c.G)
    assert response.count == 0


def test_critical_gain_matches_routh_on_printed_G(paper_reproduction):
    printed = routh_critical_gain_quartic((-27.96, 1297.0), (22.11, 157.6, 365.3))
    assert paper_reproduction.computation.critical_gain == pytest.approx(printed, rel=2e-3)
    # and the same test on our own G: Routh (closed form) against python-control's margin.
    num, den = paper_reproduction.computation.G_num, paper_reproduction.computation.G_den
    ours = routh_critical_gain_quartic((num[0], num[2]), (den[1], den[2], den[3]))
    assert paper_reproduction.computation.critical_gain == pytest.approx(ours, rel=1e-6)


def test_lqr_against_scipy_riccati(paper_reproduction):
    """Drake's LinearQuadraticRegulator against scipy's Riccati solver."""
    from scipy.linalg import solve_continuous_are

    c = paper_reproduction.computation
    A, B = c.model.A, c.model.B
    Q, R = np.diag([1, 1e-2, 1, 1e-2]), np.array([[100.0]])
    P = solve_continuous_are(A, B, Q, R)
    assert c.K4 == pytest.approx(np.linalg.solve(R, B.T @ P), rel=1e-8)


def test_motor_pi_pole_placement():
    p = Params()
    d = design_motor_pi(p.motor, p.pi_design)
    C = control.tf([d.kp, d.ki], [1, 0])
    G = control.tf([2.6], [0.038, 1])  # paper Eq. 5
    cl = control.feedback(C * G, 1)
    poles = np.sort(control.poles(cl).real)
    assert poles == pytest.approx(np.sort(d.poles), rel=1e-9)
    # Dominant pole: settled in 0.5 s read as five time constants (1/p1 = 0.1 s, the paper's
    # t_EM = 0.0994 s to 0.6 %); natural frequency at the 30 rad/s bound.
    assert -max(poles) == pytest.approx(5 / 0.5, rel=1e-9)
    assert np.sqrt(np.prod(poles)) == pytest.approx(30.0, rel=1e-9)
    assert control.zeros(cl).real == pytest.approx([-d.ki / d.kp])
    assert d.dc_gain == pytest.approx(1.0, abs=1e-12)  # the paper's K = 1
    step = control.step_response(cl, T=np.linspace(0, 0.5, 501))
    # The slow pole-zero doublet has settled by t_s = 0.5 s.
    assert abs(step.outputs[-1] - 1) < 0.02


def test_reported_servo_deviation_is_flagged(paper_reproduction):
    rows = {r.quantity: r for r in paper_reproduction.rows}
    t_em_rows = [r for q, r in rows.items() if "t_EM" in q]
    assert t_em_rows and all(r.verdict == "deviation (documented)" for r in t_em_rows)
