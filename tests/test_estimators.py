"""Tilt estimators and odometry against closed-form behaviour and the simulated truth."""

from __future__ import annotations

import math

import numpy as np
import pytest

from edubal_drake.systems.estimators import (
    ComplementaryFilter,
    KalmanTiltFilter,
    WheelOdometry,
    kalman_tilt_gain,
)

from .conftest import step

H = 1e-3
G = 9.81


def run_filter(system, theta: float, rate_bias: float, n: int, rng=None, noise=0.0):
    context = system.CreateDefaultContext()
    accel = np.array([-G * math.sin(theta), 0.0, G * math.cos(theta)])
    system.GetInputPort("imu_accel").FixValue(context, accel)
    out = []
    for _ in range(n):
        w = rate_bias + (rng.normal(0, noise) if rng is not None else 0.0)
        system.GetInputPort("imu_gyro").FixValue(context, [0.0, w, 0.0])
        step(system, context)
        out.append(system.GetOutputPort("tilt").Eval(context).copy())
    return np.array(out)


def test_complementary_filter_bias_offset_is_bias_times_time_constant():
    """Steady state of theta+ = a (theta + h b) + (1 - a) theta_acc:
    theta - theta_acc = a h b / (1 - a) = T b."""
    T, b, theta = 0.5, 0.02, 0.2
    out = run_filter(ComplementaryFilter(H, T, 0.0), theta, b, 8000)
    assert out[-1, 0] - theta == pytest.approx(T * b, rel=1e-3)


def test_kalman_filter_removes_the_bias():
    b, theta = 0.02, 0.2
    L = kalman_tilt_gain(H, 0.005, 0.002, 0.3)
    out = run_filter(KalmanTiltFilter(H, L, 0.0), theta, b, 30000)
    assert out[-1, 0] == pytest.approx(theta, abs=2e-4)
    assert out[-1, 1] == pytest.approx(0.0, abs=1e-4)  # rate with the bias removed


def test_kalman_gain_matches_scipy_riccati():
    from scipy.linalg import solve_discrete_are

    A = np.array([[1.0, -H], [0.0, 1.0]])
    C = np.array([[1.0, 0.0]])
    W = np.diag([(H * 0.005) ** 2, 0.002**2 * H])
    V = np.array([[0.3**2]])
    P = solve_discrete_are(A.T, C.T, W, V)
    L = P @ C.T @ np.linalg.inv(C @ P @ C.T + V)
    assert kalman_tilt_gain(H, 0.005, 0.002, 0.3).ravel() == pytest.approx(L.ravel(), rel=1e-6)


def test_odometry_speed_of_a_ramp():
    odo = WheelOdometry(H, 40.0)
    context = odo.CreateDefaultContext()
    speed = 3.0
    for k in range(400):
        odo.GetInputPort("wheel_angle").FixValue(context, [speed * k * H, speed * k * H])
        step(odo, context)
    phi, phi_dot, phi_ddot, left, right, _ = odo.get_output_port().Eval(context)
    assert phi == pytest.approx(speed * 399 * H)
    assert phi_dot == pytest.approx(speed, rel=1e-6) and left == pytest.approx(speed, rel=1e-6)
    assert phi_ddot == pytest.approx(0.0, abs=1e-6)


def test_estimator_rms_error_against_truth():
    """Balancing through a push with every sensor effect on (noise, bias, backlash vibration):
    the Kalman filter stays within 1 deg RMS of the true tilt and beats the complementary filter."""
    from edubal_drake.params import Params
    from edubal_drake.scenarios import run_scenario

    rms = {}
    for estimator in ("kalman", "complementary"):
        params = Params()
        params.firmware.estimator = estimator
        run = run_scenario("push", params=params)
        error = run.result.get("theta_hat") - run.result.get("theta")
        rms[estimator] = math.degrees(float(np.sqrt(np.mean(error**2))))
    assert rms["kalman"] < 1.0, rms
    assert rms["complementary"] < 2.0, rms
    assert rms["kalman"] < rms["complementary"], rms
