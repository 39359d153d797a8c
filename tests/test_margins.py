"""Stability margins against closed forms, python-control and closed-loop eigenvalues."""

from __future__ import annotations

import math

import control
import numpy as np
import pytest

from edubal_drake.analysis.design import delay_augment, design_lqr4, zoh_discretize
from edubal_drake.analysis.linearize import linearize_servo_plant
from edubal_drake.analysis.margins import (
    analyse_margins,
    closed_loop_stable,
    frequency_grid,
    loop_margins,
)
from edubal_drake.controllers import ControllerConfig, design_controller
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
    """sigma = 1: alpha = 1 / max_w |S(j w)|, S = 1 / (1 + L), computed here independently."""
    report = analyse_margins(MODEL, K4, skew=1.0)
    omega = frequency_grid(MODEL.A, 0.0)
    L = np.array([(K4 @ np.linalg.solve(1j * w * np.eye(4) - MODEL.A, MODEL.B))[0, 0] for w in omega])
    assert report.loops[0].disk_margin == pytest.approx(1 / np.max(np.abs(1 / (1 + L))), rel=1e-9)


@pytest.mark.parametrize("config", [ControllerConfig(type="lqr4", delay_samples=1),
                                    ControllerConfig(type="lqr3_siso")])
def test_delay_margin_in_seconds_agrees_with_the_delay_line(config):
    """At every single-rate cut of both models the delay margin in seconds (the lag phi / omega
    at the unit-gain crossings of the frequency response) lies between the whole samples the
    delay line tolerates and one more (closed-loop eigenvalues of the delay line, exact)."""
    from edubal_drake.analysis.as_run import as_run_model, ideal_model
    from edubal_drake.analysis.margins import IDEAL_POINTS, broken_loop_margins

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
