"""Describing functions against the first harmonic of the simulated nonlinearities."""

from __future__ import annotations

import numpy as np
import pytest

from edubal_drake.analysis.backlash import backlash_df, deadzone_df


def first_harmonic(u: np.ndarray, y: np.ndarray, t: np.ndarray, A: float) -> complex:
    """(b1 + j a1) / A of y over one period (the describing-function convention)."""
    b1 = np.trapezoid(y * np.sin(t), t) / np.pi
    a1 = np.trapezoid(y * np.cos(t), t) / np.pi
    return complex(b1, a1) / A


@pytest.mark.parametrize("A", [0.6, 1.0, 2.5, 10.0])
def test_deadzone(A):
    delta = 0.5
    t = np.linspace(0, 2 * np.pi, 200001)
    u = A * np.sin(t)
    y = u - np.clip(u, -delta, delta)
    assert deadzone_df(A, delta) == pytest.approx(first_harmonic(u, y, t, A), abs=1e-9)


@pytest.mark.parametrize("A", [0.6, 1.0, 2.5, 10.0])
def test_backlash(A):
    b = 0.5
    t = np.linspace(0, 4 * np.pi, 400001)
    u = A * np.sin(t)
    y, yk = np.empty_like(u), 0.0
    for i, ui in enumerate(u):  # the play operator
        yk = min(max(yk, ui - b), ui + b)
        y[i] = yk
    second = t >= 2 * np.pi  # the periodic part, after the first period
    got = first_harmonic(u[second], y[second], t[second] - 2 * np.pi, A)
    assert backlash_df(A, b) == pytest.approx(got, abs=1e-5)


def test_inside_the_gap_nothing_passes():
    assert deadzone_df(0.3, 0.5) == 0 and backlash_df(0.3, 0.5) == 0


# ------------------------------------------------------------------ the gear loop's limit cycles
from edubal_drake.analysis.backlash import (  # noqa: E402
    gear_loop,
    predict_limit_cycles,
    sampled_loop_matrix,
    simulate_gear_loop,
)
from edubal_drake.params import Params  # noqa: E402


def test_sampled_loop_matrix_reproduces_the_drake_simulation_without_gap():
    """The 8-state one-period map against the hybrid Drake loop (firmware systems), gap 0."""
    import dataclasses

    loop = dataclasses.replace(gear_loop(Params(), encoder="load"), half_gap=0.0)
    run = simulate_gear_loop(loop, duration=0.05, load_speed0=2.0, window=0.01, log_period=1e-3)
    T = sampled_loop_matrix(loop, loop.contact_stiffness)
    X = np.array([0.0, 0.0, 0.0, 2.0, 0.0, 0.0, 0.0, 0.0])  # last angle = y(0) = 0
    predicted = []
    for _ in range(len(run.t)):
        predicted.append(X[0] - X[2])
        X = T @ X
    # agreement to the integrator's accuracy (target 1e-6), over 50 controller periods
    assert np.max(np.abs(run.twist - predicted)) < 1e-4 * np.max(np.abs(run.twist))


def test_describing_function_predicts_the_simulated_cycle_of_a_load_side_encoder():
    """Non-collocated speed loop: one stable cycle; hybrid simulation within 10 %."""
    loop = gear_loop(Params(), encoder="load")
    cycles = predict_limit_cycles(loop)
    assert len(cycles) == 1 and cycles[0].stable
    run = simulate_gear_loop(loop, duration=3.0)
    assert run.frequency_hz == pytest.approx(cycles[0].frequency_hz, rel=0.10)
    assert run.twist_amplitude == pytest.approx(cycles[0].twist_amplitude, rel=0.10)
    assert run.twist_amplitude > loop.half_gap  # it really is in contact
    second, third = (run.t >= 1.0) & (run.t < 2.0), run.t >= 2.0
    peak2, peak3 = (np.max(np.abs(run.load_speed[m])) for m in (second, third))
    assert peak3 == pytest.approx(peak2, rel=0.05)  # sustained


def test_station_encoder_on_the_motor_side_has_no_cycle():
    """Collocated (the station's encoders): no cycle predicted; the motion dies out.

    The free load coasts across the gap and touches the flanks ever more gently.
    """
    loop = gear_loop(Params(), encoder="motor")
    assert predict_limit_cycles(loop) == []
    run = simulate_gear_loop(loop, duration=3.0, load_speed0=2.0)
    second, third = (run.t >= 1.0) & (run.t < 2.0), run.t >= 2.0
    peak2, peak3 = (np.max(np.abs(run.load_speed[m])) for m in (second, third))
    assert peak3 < peak2 < 0.01 * 2.0
