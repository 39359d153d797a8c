"""Sensors of EduBal: quantized motor-shaft encoders and the IMU.

The IMU's ideal signals (specific force and angular velocity of the sensor
frame, in the sensor frame) come from Drake's ``Accelerometer`` and
``Gyroscope`` or the rolling dynamics; :func:`add_imu` adds white noise
(:class:`ImuNoise`, a counter-based generator seeded by ``sensors.noise_seed``,
the same numbers the fused station draws) and a constant gyro bias.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit
from pydrake.systems.framework import LeafSystem

from ..params import SensorParams

__all__ = ["EncoderQuantizer", "ImuPorts", "ImuNoise", "add_imu", "quantize", "gaussian"]


@njit(cache=True)
def _splitmix(z):
    z = (z + np.uint64(0x9E3779B97F4A7C15))
    z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    return z ^ (z >> np.uint64(31))


@njit(cache=True)
def gaussian(seed, index, channel):
    """A standard normal number that depends only on (seed, index, channel): a counter-based
    generator (splitmix64 hashes, Box-Muller), so a noise sample never depends on the ones
    before it and a run is reproducible from its seed alone."""
    key = _splitmix(np.uint64(seed) * np.uint64(0x100000001B3) + np.uint64(index) * np.uint64(16)
                    + np.uint64(channel))
    a = _splitmix(key)
    b = _splitmix(a)
    u1 = ((a >> np.uint64(11)) + np.uint64(1)) * (1.0 / 9007199254740993.0)
    u2 = (b >> np.uint64(11)) * (1.0 / 9007199254740992.0)
    return math.sqrt(-2.0 * math.log(u1)) * math.cos(2.0 * math.pi * u2)


@njit(cache=True)
def imu_noise(seed, index, accel_std, gyro_std, out):
    """The IMU's noise of sample ``index`` into ``out`` (accelerometer 3, gyro 3)."""
    for j in range(3):
        out[j] = accel_std * gaussian(seed, index, j)
        out[3 + j] = gyro_std * gaussian(seed, index, 3 + j)
    return out


@njit(cache=True)
def quantize(angle: float, step: float) -> float:
    """The encoder's reading of the motor-side ``angle``: whole counts of ``step`` below it [rad]."""
    return math.floor(angle / step) * step


class EncoderQuantizer(LeafSystem):
    """Magnetic encoders on the motor shafts, reported as wheel angles.

    Input ports
    -----------
    wheel_angle : 2
        True wheel angles relative to the body (left, right) [rad].
    gearbox_offset : 2
        Gearbox output minus wheel angle (backlash gap position) [rad]; the
        encoder sits on the motor side.

    Output ports
    ------------
    wheel_angle_measured : 2
        ``floor((phi + g) / q) * q`` with q = 2 pi / counts per revolution [rad].
    """

    def __init__(self, counts_per_rev: float):
        super().__init__()
        self._q = 2 * np.pi / counts_per_rev
        self._angle = self.DeclareVectorInputPort("wheel_angle", 2)
        self._offset = self.DeclareVectorInputPort("gearbox_offset", 2)
        self.DeclareVectorOutputPort("wheel_angle_measured", 2, self._calc)

    def _calc(self, context, output):
        motor_side = self._angle.Eval(context) + self._offset.Eval(context)
        output.SetFromVector([quantize(motor_side[0], self._q), quantize(motor_side[1], self._q)])


class ImuNoise(LeafSystem):
    """White noise of the IMU, one sample per IMU period: output (accelerometer [3] m/s^2,
    gyro [3] rad/s) of sample k = :func:`imu_noise` (seed, k), held over the period.

    State: the present sample and its index (the first, index 0, at t = 0; the update at the
    k-th IMU instant draws sample k + 1).
    """

    def __init__(self, period: float, accel_std: float, gyro_std: float, seed: int):
        super().__init__()
        from pydrake.systems.framework import BasicVector

        self._seed, self._std = int(seed), (float(accel_std), float(gyro_std))
        x0 = np.append(imu_noise(self._seed, 0, *self._std, np.zeros(6)), 0.0)
        self._state = self.DeclareDiscreteState(BasicVector(x0))
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)
        self.DeclareVectorOutputPort("noise", 6, self._calc,
                                     prerequisites_of_calc={self.xd_ticket()})

    def _update(self, context, state):
        k = int(context.get_discrete_state(self._state).get_value()[6]) + 1
        state.get_mutable_vector(self._state).SetFromVector(
            np.append(imu_noise(self._seed, k, *self._std, np.zeros(6)), float(k)))

    def _calc(self, context, output):
        output.SetFromVector(context.get_discrete_state(self._state).get_value()[:6])


@dataclass
class ImuPorts:
    """Output ports of the IMU subsystem: ``accel`` [3] m/s^2 and ``gyro`` [3] rad/s."""

    accel: object
    gyro: object


def add_imu(builder, accel_port, gyro_port, sensors: SensorParams) -> ImuPorts:
    """Add the IMU's noise, bias and accelerometer filter to the ideal IMU signals.

    ``accel_port`` is the specific force at the IMU in its frame (Drake's
    ``Accelerometer`` on the contact plant, the rolling dynamics' own output
    otherwise), ``gyro_port`` its angular velocity.
    The accelerometer passes the IMU's digital low-pass filter (first order
    at ``sensors.accel_filter_hz``, sampled at the IMU rate), as configured on
    MEMS IMUs against vibration; the gyro is not filtered (its lag would
    cost phase margin in the balance loop).
    The accelerometer reports specific force (acceleration minus gravity), so
    body accelerations corrupt a tilt estimate from it, as on the robot.
    """
    from pydrake.systems.primitives import (
        Adder,
        ConstantVectorSource,
        Demultiplexer,
        LinearSystem,
    )

    period = 1.0 / sensors.imu_rate_hz
    noise = builder.AddNamedSystem("imu_noise", ImuNoise(
        period, sensors.accel_noise_std, sensors.gyro_noise_std, sensors.noise_seed))
    split = builder.AddNamedSystem("imu_noise_split", Demultiplexer([3, 3]))
    builder.Connect(noise.get_output_port(), split.get_input_port())
    bias = builder.AddNamedSystem("gyro_bias", ConstantVectorSource(
        np.asarray(sensors.gyro_bias, dtype=float)))
    accel_sum = builder.AddNamedSystem("imu_accel_sum", Adder(2, 3))
    gyro_sum = builder.AddNamedSystem("imu_gyro_sum", Adder(3, 3))
    builder.Connect(accel_port, accel_sum.get_input_port(0))
    builder.Connect(split.get_output_port(0), accel_sum.get_input_port(1))
    # The accelerometer's digital low-pass filter (first order, at the IMU rate).
    beta = math.exp(-2 * math.pi * sensors.accel_filter_hz * period)
    dlpf = builder.AddNamedSystem("imu_accel_dlpf", LinearSystem(
        beta * np.eye(3), (1 - beta) * np.eye(3), np.eye(3), np.zeros((3, 3)), period))
    builder.Connect(gyro_port, gyro_sum.get_input_port(0))
    builder.Connect(split.get_output_port(1), gyro_sum.get_input_port(1))
    builder.Connect(bias.get_output_port(), gyro_sum.get_input_port(2))
    builder.Connect(accel_sum.get_output_port(), dlpf.get_input_port())
    return ImuPorts(dlpf.get_output_port(), gyro_sum.get_output_port())
