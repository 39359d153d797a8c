"""Discrete estimators of the firmware: body tilt from the IMU, wheel angle and speed from encoders.

Tilt from the accelerometer: the specific force in the body frame of a robot
at rest is R^T (0, 0, g) = (-g sin theta, 0, g cos theta), so
``theta_acc = atan2(-a_x, a_z)``; body accelerations corrupt it, which is why
it is fused with the gyro.

* :class:`ComplementaryFilter` — theta = a (theta + h w) + (1 - a) theta_acc
  with a = T / (T + h). No bias estimate: a gyro bias b leaves an offset b T.
* :class:`KalmanTiltFilter` — state (theta, gyro bias), steady-state gain
  from Drake's ``DiscreteTimeSteadyStateKalmanFilter``.
* :class:`WheelOdometry` — mean wheel angle and a filtered finite-difference
  speed and acceleration.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from pydrake.systems.framework import BasicVector

from .sampled import SampledBlock

__all__ = ["accel_tilt", "ComplementaryFilter", "KalmanTiltFilter", "kalman_tilt_gain",
           "WheelOdometry", "complementary_step", "kalman_step", "odometry_step", "odometry_output"]


@njit(cache=True)
def accel_tilt(accel: np.ndarray) -> float:
    """Body-axis pitch from the specific force in the body frame [rad]."""
    return math.atan2(-accel[0], accel[2])


@njit(cache=True)
def complementary_step(x, accel, w, h, a):
    """Complementary filter sample: state (theta, started, theta, theta_dot) from the gyro
    pitch rate ``w``; ``a = T / (T + h)``."""
    theta_acc = accel_tilt(accel)
    theta = theta_acc if x[1] == 0.0 else a * (x[0] + h * w) + (1 - a) * theta_acc
    return np.array([theta, 1.0, theta, w])


@njit(cache=True)
def kalman_step(x, accel, w, h, L0, L1):
    """Kalman tilt sample: state (theta, bias, started, theta, theta_dot)."""
    theta, bias = x[0], x[1]
    theta_acc = accel_tilt(accel)
    if x[2] == 0.0:
        theta = theta_acc
    else:
        theta_pred = theta + h * (w - bias)
        innovation = theta_acc - theta_pred
        theta = theta_pred + L0 * innovation
        bias = bias + L1 * innovation
    return np.array([theta, bias, 1.0, theta, w - bias])


@njit(cache=True)
def odometry_step(x, angle, h, beta):
    """Odometry sample: state (last angles [2], filtered speeds [2], filtered mean accel,
    started) from the encoder angles."""
    new = x.copy()
    if x[5] == 0.0:
        new[0], new[1], new[5] = angle[0], angle[1], 1.0
        return new
    s0 = beta * x[2] + (1 - beta) * (angle[0] - x[0]) / h
    s1 = beta * x[3] + (1 - beta) * (angle[1] - x[1]) / h
    accel_raw = 0.5 * ((s0 + s1) - (x[2] + x[3])) / h
    new[0], new[1], new[2], new[3] = angle[0], angle[1], s0, s1
    new[4] = beta * x[4] + (1 - beta) * accel_raw
    return new


@njit(cache=True)
def odometry_output(x, out):
    """The ``wheel`` port (6) of odometry state ``x`` into ``out``."""
    out[0] = 0.5 * (x[0] + x[1])
    out[1] = 0.5 * (x[2] + x[3])
    out[2] = x[4]
    out[3] = x[2]
    out[4] = x[3]
    out[5] = 0.0
    return out


class _TiltFilterBase(SampledBlock):
    """Common ports: inputs ``imu_accel`` [3], ``imu_gyro`` [3]; output ``tilt`` [2] = (theta, theta_dot).

    A zero-latency sampled block: the estimate of a sample is available to the
    controller at the same sample (:mod:`edubal_drake.systems.sampled`).
    """

    def __init__(self, period: float, state0: np.ndarray):
        # State: filter state, then the last (theta, theta_dot) estimate.
        self._n = len(state0)
        super().__init__(period, np.concatenate([state0, [state0[0], 0.0]]))
        self._h = period
        self._accel = self.DeclareVectorInputPort("imu_accel", 3)
        self._gyro = self.DeclareVectorInputPort("imu_gyro", 3)
        self.declare_sampled_output("tilt", 2, lambda x: x[self._n:])


class ComplementaryFilter(_TiltFilterBase):
    """Complementary filter of gyro rate and accelerometer tilt at ``period``.

    Parameters
    ----------
    period : float
        Sample time h [s].
    time_constant : float
        Cross-over time constant T [s].
    theta0 : float
        Initial estimate [rad]; the first sample replaces it by the
        accelerometer tilt.
    """

    def __init__(self, period: float, time_constant: float, theta0: float = 0.0):
        # State: theta, started flag.
        super().__init__(period, np.array([theta0, 0.0]))
        self._a = time_constant / (time_constant + period)
        # The blend a = T / (T + h) as a numeric parameter: retuned live by an on-board firmware.
        self._blend_index = self.DeclareNumericParameter(BasicVector(np.array([self._a])))

    def set_time_constant(self, context, time_constant: float) -> None:
        """Replace the cross-over time constant T [s] in ``context`` (this system's own)."""
        context.get_mutable_numeric_parameter(self._blend_index).SetAtIndex(
            0, time_constant / (time_constant + self._h))

    def _step(self, context, x):
        a = context.get_numeric_parameter(self._blend_index).GetAtIndex(0)
        return complementary_step(x, self._accel.Eval(context), self._gyro.Eval(context)[1],
                                  self._h, a)


def kalman_tilt_gain(period: float, gyro_noise: float, bias_walk: float,
                     accel_angle_noise: float) -> np.ndarray:
    """Steady-state Kalman gain L (2x1) for x = (theta, b), x+ = A x + h w_gyro, y = theta_acc.

    A = [[1, -h], [0, 1]]; process noise: gyro white noise enters theta as
    h * gyro_noise, the bias walks with bias_walk * sqrt(h); measurement noise
    accel_angle_noise. Drake's ``DiscreteTimeSteadyStateKalmanFilter`` gives
    the predictor-form gain A K; the filter corrects the prediction, so it
    needs K = A^-1 (A K), which is returned.
    """
    from pydrake.systems.estimators import DiscreteTimeSteadyStateKalmanFilter

    h = period
    A = np.array([[1.0, -h], [0.0, 1.0]])
    C = np.array([[1.0, 0.0]])
    W = np.diag([(h * gyro_noise) ** 2, bias_walk**2 * h])
    V = np.array([[accel_angle_noise**2]])
    return np.linalg.solve(A, np.asarray(DiscreteTimeSteadyStateKalmanFilter(A, C, W, V)))


class KalmanTiltFilter(_TiltFilterBase):
    """Kalman filter of tilt and gyro bias (steady-state gain) at ``period``.

    The predictor-corrector form: predict theta^- = theta + h (w - b), then
    correct both states with L (theta_acc - theta^-).
    """

    def __init__(self, period: float, gain: np.ndarray, theta0: float = 0.0):
        # State: theta, bias, started flag.
        super().__init__(period, np.array([theta0, 0.0, 0.0]))
        self._L = np.asarray(gain, dtype=float).reshape(2)

    def _step(self, context, x):
        return kalman_step(x, self._accel.Eval(context), self._gyro.Eval(context)[1], self._h,
                           self._L[0], self._L[1])


class WheelOdometry(SampledBlock):
    """Mean wheel angle, filtered speed and acceleration from the encoder angles.

    Input ports
    -----------
    wheel_angle : 2
        Encoder angles (left, right) [rad].

    Output ports
    ------------
    wheel : 6
        (phi, phi_dot, phi_ddot) of the mean and (phi_dot_left,
        phi_dot_right, unused 0) [rad, rad/s, rad/s^2].

    The speed is the finite difference through a first-order low-pass
    filter with cut-off ``cutoff_hz``; the acceleration is the filtered
    difference of that speed. A zero-latency sampled block
    (:mod:`edubal_drake.systems.sampled`).
    """

    def __init__(self, period: float, cutoff_hz: float):
        # State: last angles [2], filtered speeds [2], filtered mean accel, started.
        super().__init__(period, np.zeros(6))
        self._h = period
        self._beta = math.exp(-2 * math.pi * cutoff_hz * period)
        self._angle = self.DeclareVectorInputPort("wheel_angle", 2)
        self.declare_sampled_output("wheel", 6, lambda x: odometry_output(x, np.zeros(6)))

    def _step(self, context, x):
        return odometry_step(x, self._angle.Eval(context), self._h, self._beta)
