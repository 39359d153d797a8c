"""Sensors of EduBal: quantized motor-shaft encoders and the IMU.

The IMU's ideal signals (specific force and angular velocity of the sensor
frame, in the sensor frame) come from Drake's ``Accelerometer`` and
``Gyroscope`` or the rolling dynamics; :func:`add_imu` adds white noise from
``RandomSource`` and a constant gyro bias with C++ primitives, so nothing
here runs Python on the simulation's hot path except the encoder
quantization.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit
from pydrake.systems.framework import LeafSystem

from ..params import SensorParams

__all__ = ["EncoderQuantizer", "ImuPorts", "add_imu", "quantize"]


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
    from pydrake.common import RandomDistribution
    from pydrake.systems.primitives import (
        Adder,
        ConstantVectorSource,
        Demultiplexer,
        Gain,
        LinearSystem,
        RandomSource,
    )

    period = 1.0 / sensors.imu_rate_hz
    noise = builder.AddNamedSystem(
        "imu_noise", RandomSource(RandomDistribution.kGaussian, 6, period))
    scale = builder.AddNamedSystem("imu_noise_scale", Gain(np.array(
        [sensors.accel_noise_std] * 3 + [sensors.gyro_noise_std] * 3)))
    builder.Connect(noise.get_output_port(), scale.get_input_port())
    split = builder.AddNamedSystem("imu_noise_split", Demultiplexer([3, 3]))
    builder.Connect(scale.get_output_port(), split.get_input_port())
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
