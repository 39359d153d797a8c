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
