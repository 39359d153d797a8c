"""Stability margins against closed forms, python-control and closed-loop eigenvalues."""

from __future__ import annotations

import math

import control
import numpy as np
import pytest

from edubal_drake.analysis.margins import (
    analyse_margins,
    closed_loop_stable,
    frequency_grid,
    loop_margins,
)
from edubal_drake.controllers import ControllerConfig, design_controller
from edubal_drake.design import delay_augment, design_lqr4, zoh_discretize
from edubal_drake.linearize import linearize_servo_plant
from edubal_drake.params import Params

MODEL = linearize_servo_plant(Params())
K4 = design_lqr4(MODEL)


@pytest.fixture(scope="module")
def continuous():
    return analyse_margins(MODEL, K4)


def test_first_order_unstable_loop_closed_form():
    """L = k / (s - a): stable iff k > a; lower GM a/k, no upper GM;
    crossover w = sqrt(k^2 - a^2), PM = atan(w / a), delay margin PM / w."""
    a, k = 2.0, 5.0
    m = loop_margins("test", np.array([[a]]), np.array([[1.0]]), np.array([[k]]), 0.0)
    w = math.sqrt(k**2 - a**2)
    assert m.gain_margin_lower == pytest.approx(a / k, rel=1e-4)
    assert math.isinf(m.gain_margin_upper)
    assert m.phase_margin_deg == pytest.approx(math.degrees(math.atan(w / a)), abs=0.05)
    assert m.phase_crossover_frequency == pytest.approx(w, rel=1e-3)
    assert m.delay_margin_s == pytest.approx(math.atan(w / a) / w, rel=2e-3)


def test_plant_input_matches_python_control(continuous):
    gm, pm, _sm, _wpc, wgc, _ = control.stability_margins(control.ss(MODEL.A, MODEL.B, K4, 0))
    loop = continuous.loops[0]
    assert loop.loop == "plant input"
    assert loop.gain_margin_lower == pytest.approx(gm, rel=1e-3)  # the lower margin of this loop
    assert loop.phase_margin_deg == pytest.approx(pm, abs=0.05)
    assert loop.phase_crossover_frequency == pytest.approx(wgc, rel=1e-3)


def test_disk_based_margins_never_exceed_the_classical_ones(continuous):
    """A disk of complex gains contains its real interval: the disk-based gain interval lies
    inside the classical one (python-control's disk margin is compared in test_as_run)."""
    for loop in continuous.loops:
        assert loop.disk_gain_margin_lower >= loop.gain_margin_lower - 1e-9
        assert loop.disk_gain_margin_upper <= loop.gain_margin_upper + 1e-9


@pytest.mark.parametrize("index", range(5))
def test_gain_interval_edges_by_eigenvalues(continuous, index):
    """Just inside the reported gain interval the loop is stable, just outside it is not."""
    from edubal_drake.analysis.margins import ideal_loops

    loop = ideal_loops(MODEL, K4, None, 0)[index]
    A, B, K = loop.A, loop.B, -loop.C  # the loop K (sI - A)^-1 B, closed by u = -gain K x
    m = continuous.loops[index]
    assert m.loop == loop.name
    if m.gain_margin_lower > 0:
        assert closed_loop_stable(A, B, K, 0.0, m.gain_margin_lower * 1.01)
        assert not closed_loop_stable(A, B, K, 0.0, m.gain_margin_lower * 0.99)
    if math.isfinite(m.gain_margin_upper):
        assert closed_loop_stable(A, B, K, 0.0, m.gain_margin_upper * 0.99)
        assert not closed_loop_stable(A, B, K, 0.0, m.gain_margin_upper * 1.01)


@pytest.mark.parametrize("delay", [0, 1])
def test_sampled_delay_margin_is_a_lower_bound(delay):
    """Add whole samples of delay at the plant input until the loop goes unstable."""
    gains = design_controller(ControllerConfig(delay_samples=delay), Params())
    h = gains.period
    report = analyse_margins(MODEL, gains.state_feedback, h, delay)
    bound = report.loops[0].delay_margin_samples
    Ad, Bd = zoh_discretize(MODEL.A, MODEL.B, h)
    for _ in range(delay):
        Ad, Bd = delay_augment(Ad, Bd)
    K = gains.state_feedback
    K = np.concatenate([K, np.zeros(Ad.shape[0] - len(K))]).reshape(1, -1)
    extra = 0
    while True:
        A_e, B_e = Ad, Bd
        for _ in range(extra):
            A_e, B_e = delay_augment(A_e, B_e)
        K_e = np.hstack([K, np.zeros((1, A_e.shape[0] - K.shape[1]))])
        # The extra delay sits between the controller and the plant input: feed the
        # controller's output into the first delay state, the plant reads the last.
        if not closed_loop_stable(A_e, B_e, K_e, h):
            break
        extra += 1
    assert bound <= extra + 1e-9
    assert bound > extra - 1.5  # and it is not far off (a single dominant crossover)


def test_unstable_controller_gives_zero_margins():
    """Positive feedback: every loop reports unstable and no margin at all, not healthy numbers."""
    report = analyse_margins(MODEL, -K4)
    for loop in report.loops:
        assert not loop.stable
        assert (loop.gain_margin_lower, loop.gain_margin_upper) == (1.0, 1.0)
        assert loop.phase_margin_deg == 0.0 and loop.delay_margin_s == 0.0
        assert loop.disk_margin == 0.0
    assert report.multiloop_disk_margin == 0.0


def test_multiloop_disk_margin_is_a_lower_bound_for_simultaneous_perturbations(continuous):
    """Every measured state perturbed at once by its own gain in the disk of size 0.98 alpha
    (random complex gains, sampled): the closed loop stays stable, by its eigenvalues."""
    alpha = continuous.multiloop_disk_margin
    assert alpha > 0
    rng = np.random.default_rng(1)
    for _ in range(300):
        delta = 0.98 * alpha * np.sqrt(rng.random(4)) * np.exp(2j * np.pi * rng.random(4))
        c = (1 + delta / 2) / (1 - delta / 2)  # balanced disk (skew 0)
        A_cl = MODEL.A - MODEL.B @ (K4 * c.reshape(1, 4))
        assert np.max(np.linalg.eigvals(A_cl).real) < 0


def test_sampling_costs_margin(continuous):
    K = design_controller(ControllerConfig(delay_samples=1), Params()).state_feedback
    sampled = analyse_margins(MODEL, K, 0.005, 1)
    assert sampled.loops[0].phase_margin_deg < continuous.loops[0].phase_margin_deg
    assert math.isfinite(sampled.loops[0].gain_margin_upper)  # sampling bounds the upper GM
    assert math.isinf(continuous.loops[0].gain_margin_upper)


def test_disk_margin_with_skew_one_is_the_inverse_sensitivity_peak():
    """sigma = 1: alpha = 1 / sup_w |S(j w)|, S = 1 / (1 + L), computed here independently on
    a grid and at infinity (L strictly proper: S -> 1; here |S| approaches 1 from below, so
    the supremum is that limit, not the grid's maximum)."""
    report = analyse_margins(MODEL, K4, skew=1.0)
    omega = frequency_grid(MODEL.A, 0.0)
    L = np.array([(K4 @ np.linalg.solve(1j * w * np.eye(4) - MODEL.A, MODEL.B))[0, 0] for w in omega])
    peak = max(np.max(np.abs(1 / (1 + L))), 1.0)
    assert report.loops[0].disk_margin == pytest.approx(1 / peak, rel=1e-9)


@pytest.mark.parametrize("config", [ControllerConfig(type="lqr4", delay_samples=1),
                                    ControllerConfig(type="lqr3_siso")])
def test_delay_margin_in_seconds_agrees_with_the_delay_line(config):
    """At every single-rate cut of both models the delay margin in seconds (the lag phi / omega
    at the unit-gain crossings of the frequency response) lies between the whole samples the
    delay line tolerates and one more (closed-loop eigenvalues of the delay line, exact)."""
    from edubal_drake.analysis.margins import IDEAL_POINTS, broken_loop_margins
    from edubal_drake.analysis.models.as_run import as_run_model, ideal_model

    params = Params()
    controller = design_controller(config, params)
    checked = 0
    for model, points in ((ideal_model(params, controller), IDEAL_POINTS),
                          (as_run_model(params, controller), None)):
        for point in points or model.points:
            loop = model.broken(point)
            if loop.samples != 1:
                continue
            m = broken_loop_margins(loop)
            if not math.isfinite(m.delay_margin_samples):
                continue
            T = loop.sample_period or loop.dt
            assert m.delay_margin_samples * T <= m.delay_margin_s + 1e-12, point
            assert m.delay_margin_s < (m.delay_margin_samples + 1) * T + 1e-12, point
            checked += 1
    assert checked >= 6


# ------------------------------------------------------------------ peers' published cases
# Through the public API (edubal_drake.lti_margins: any python-control LTI loop, negative
# feedback). Sources: [SPG] P. Seiler, A. Packard, P. Gahinet, "An Introduction to Disk
# Margins", IEEE Control Systems Magazine 40(5), 2020; [PC] python-control 0.10,
# control/tests/margin_test.py (test_siso_disk_margin, test_mimo_disk_margin); [ROC]
# RobustAndOptimalControl.jl, test/test_diskmargin.jl; [MW] MathWorks, diskmargin
# documentation, "Disk Margins of SISO Loop".
def test_published_siso_disk_margin():
    """L = 25 / (s^3 + 10 s^2 + 10 s + 10) [SPG, PC, ROC, MW]: alpha 0.46 at 1.94 rad/s, disk
    gain margin [0.63, 1.59] (4.05 dB), disk phase margin 25.8 deg; with skew 1 it is the
    distance of the Nyquist curve from -1 (python-control's stability_margins)."""
    from edubal_drake import lti_margins

    L = control.tf(25, [1, 10, 10, 10])
    loop = lti_margins(L).loops[0]
    assert loop.disk_margin == pytest.approx(0.46, abs=0.005)
    assert loop.disk_margin_frequency == pytest.approx(1.94, abs=0.02)
    assert loop.disk_gain_margin_lower == pytest.approx(0.63, abs=0.005)
    assert loop.disk_gain_margin_upper == pytest.approx(1.59, abs=0.005)
    assert 20 * math.log10(loop.disk_gain_margin_upper) == pytest.approx(4.05, abs=0.01)
    assert loop.disk_phase_margin_deg == pytest.approx(25.8, abs=0.05)
    sm = control.stability_margins(L)[2]
    assert lti_margins(L, skew=1.0).loops[0].disk_margin == pytest.approx(sm, rel=1e-4)


SATELLITE = control.ss([[0, 10], [-10, 0]], np.eye(2), [[1, 10], [-10, 1]], 0)


def test_spinning_satellite_loop_at_a_time_and_multiloop():
    """The spinning satellite with K = I [SPG, ROC]: each channel alone has alpha 2 (the
    limit at infinite frequency: an unbounded upper gain margin, 90 deg), all channels at
    once only 0.0998, at 0.05 rad/s (below the 0.1 rad/s where a grid from the poles
    starts); the same as python-control's mu-based disk_margins on a dense grid."""
    from edubal_drake import lti_margins

    L = control.ss([], [], [], np.eye(2)) * SATELLITE
    report = lti_margins(L)
    for loop in report.loops:
        assert loop.disk_margin == pytest.approx(2.0, abs=1e-9)
        assert loop.disk_margin_frequency == math.inf
        assert loop.disk_gain_margin_upper > 1e10 and loop.disk_gain_margin_lower == 0.0
        assert loop.disk_phase_margin_deg == pytest.approx(90.0, abs=1e-6)
    assert report.multiloop_disk_margin == pytest.approx(0.0998, abs=0.002)
    omega = np.concatenate([[0.0], np.geomspace(1e-4, 1e2, 4001)])
    peer = control.disk_margins(L, omega, skew=0.0, returnall=True)[0]
    assert report.multiloop_disk_margin == pytest.approx(peer.min(), rel=1e-4)
    assert report.multiloop_disk_margin <= peer.min() * (1 + 1e-9)  # never above the peer's
    assert report.multiloop_disk_margin_frequency == pytest.approx(
        omega[np.argmin(peer)], rel=0.01)


@pytest.mark.parametrize("at", ["input", "output"])
def test_satellite_multiloop_minimum_at_frequency_zero(at):
    """The satellite with K = [[1, -2], [0, 1]] [PC]: 0.3754 at the plant input and output
    (python-control's test, to 0.1). The worst case is at frequency 0, which the grid now
    holds: python-control's value there, to 1e-6."""
    from edubal_drake import lti_margins

    K = control.ss([], [], [], [[1, -2], [0, 1]])
    L = K * SATELLITE if at == "input" else SATELLITE * K
    report = lti_margins(L)
    assert report.multiloop_disk_margin == pytest.approx(0.3754, abs=0.1)
    at_zero = control.disk_margins(L, np.array([0.0, 1e-3, 1e-2]), skew=0.0,
                                   returnall=True)[0][0]
    assert report.multiloop_disk_margin == pytest.approx(at_zero, rel=1e-6)
    assert report.multiloop_disk_margin_frequency == 0.0
    assert report.to_dict()["multiloop_disk_margin_frequency"] == 0.0


@pytest.mark.parametrize("k", [0.2, 0.5, 0.9])
def test_the_disk_margin_at_infinite_frequency_and_the_clamped_lower_gain(k):
    """Closed form: L = k / (s + 1), 0 < k < 1 has Re L > 0, so alpha(omega) = 2 |1 + L| /
    |1 - L| > 2 at every finite frequency and tends to 2 as omega -> inf: the disk margin is
    exactly 2, at infinity (a grid that stops anywhere reports more). The disk then reaches 0:
    the lower gain margin is 0 (not negative), the upper one unbounded, the phase 90 deg."""
    from edubal_drake import lti_margins

    loop = lti_margins(control.tf(k, [1, 1])).loops[0]
    assert loop.disk_margin == 2.0 and loop.disk_margin_frequency == math.inf
    assert loop.disk_gain_margin_lower == 0.0 and loop.disk_gain_margin_upper == math.inf
    assert loop.disk_phase_margin_deg == pytest.approx(90.0)
    assert loop.to_dict()["disk_margin_frequency"] is None  # JSON: the limit at infinity


@pytest.mark.parametrize("a", [0.3, 0.5, 0.8])
def test_a_sampled_loops_worst_case_at_the_nyquist_frequency(a):
    """Closed form: L(z) = a / z (0 < a < 1, dt = 10 ms): |1 + a e^-jw| / |1 - a e^-jw| is
    smallest at the Nyquist frequency, alpha = 2 (1 - a) / (1 + a) exactly there."""
    from edubal_drake import lti_margins

    loop = lti_margins(control.tf([a], [1, 0], 0.01)).loops[0]
    assert loop.disk_margin == pytest.approx(2 * (1 - a) / (1 + a), rel=1e-12)
    assert loop.disk_margin_frequency == pytest.approx(math.pi / 0.01, rel=1e-12)


@pytest.mark.parametrize("skew", [-1.0, -0.5, 0.0, 0.5])
def test_disk_gain_margins_are_never_negative(skew):
    """Random stable loops at every skew: the disk's lower gain margin is in [0, 1] and the
    disk margin never above the peer's (python-control, SISO, on a dense grid with 0)."""
    from edubal_drake import lti_margins

    rng = np.random.default_rng(4)
    omega = np.concatenate([[0.0], np.geomspace(1e-3, 1e4, 20001)])
    checked = 0
    for _ in range(40):
        L = control.tf([rng.uniform(0.05, 3.0)], np.poly(-rng.uniform(0.2, 5.0, 3)))
        loop = lti_margins(L, skew=skew).loops[0]
        if not loop.stable:
            continue
        checked += 1
        assert 0.0 <= loop.disk_gain_margin_lower <= 1.0
        peer = control.disk_margins(L, omega, skew=skew)[0]
        assert loop.disk_margin <= peer * (1 + 1e-9) + 1e-12
        assert loop.disk_margin == pytest.approx(peer, rel=1e-3)
    assert checked >= 20


def test_lti_margins_bad_input():
    from edubal_drake import lti_margins

    with pytest.raises(ValueError, match="square"):
        lti_margins(control.ss(np.eye(2), np.ones((2, 1)), np.eye(2), np.zeros((2, 1))))
    with pytest.raises(ValueError, match="sample time"):
        lti_margins(control.tf([0.5], [1, 0], True))
