"""First-order identification (the paper's motor identification procedure) on noisy data."""

from __future__ import annotations

import numpy as np
import pytest

from edubal_drake.identify import identify_first_order, simulate_first_order


def _step_sequence(t: np.ndarray) -> np.ndarray:
    levels = np.array([0.0, 3.0, 6.0, -4.0, 9.0, 0.0, 12.0, 2.0])
    return levels[np.minimum((t / 0.25).astype(int), len(levels) - 1)]


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_recovers_gain_and_time_constant_from_noisy_steps(seed):
    rng = np.random.default_rng(seed)
    t = np.arange(0, 2.0, 1e-3)
    u = _step_sequence(t)
    y_true = simulate_first_order(t, u, 2.6, 0.038)
    y = y_true + rng.normal(0, 0.5, size=t.shape)  # 0.5 rad/s measurement noise
    fit = identify_first_order(t, u, y)
    assert fit.gain == pytest.approx(2.6, rel=0.01)
    assert fit.tau == pytest.approx(0.038, rel=0.03)
    assert fit.rms_residual == pytest.approx(0.5, rel=0.1)


def test_simulation_is_exact_for_a_step():
    t = np.linspace(0, 0.2, 201)
    y = simulate_first_order(t, np.ones_like(t), 2.0, 0.05)
    assert y == pytest.approx(2.0 * (1 - np.exp(-t / 0.05)), abs=1e-12)


def test_bad_records_rejected():
    with pytest.raises(ValueError, match="t: sample times"):
        identify_first_order(np.array([0, 1, 1.0]), np.zeros(3), np.zeros(3))
    with pytest.raises(ValueError, match="equal length"):
        identify_first_order(np.zeros(3), np.zeros(4), np.zeros(3))
