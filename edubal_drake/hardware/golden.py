"""Golden byte vectors of protocol v1 (normative; docs/protocol.md lists the same bytes).

Both implementations are checked against them: the Python reference
(tests/test_protocol.py, which also rebuilds one vector by hand from the
documented layout) and the C header (compiled with the system compiler by
tests/test_protocol_c.py).
"""

from __future__ import annotations

from dataclasses import dataclass

from .protocol import (
    Arm,
    Heartbeat,
    MotorCommand,
    ParamGet,
    ParamSet,
    ParamValue,
    Setpoint,
    Telemetry,
)

__all__ = ["GoldenVector", "GOLDEN", "GOLDEN_KEY"]


@dataclass(frozen=True)
class GoldenVector:
    name: str
    message: object
    robot_id: int
    seq: int
    timestamp_us: int
    signed: bool
    frame: bytes


GOLDEN_KEY = b'edubal-lab-key-07'
GOLDEN = [
    GoldenVector('motor_command', MotorCommand(voltage=(1.5, -2.25)),
                 robot_id=7, seq=42, timestamp_us=1234567, signed=False,
                 frame=bytes.fromhex(
                     'edba01020007002a00000087d612000000000008000000c03f000010c0fcc6dff9')),
    GoldenVector('motor_command_signed', MotorCommand(voltage=(1.5, -2.25)),
                 robot_id=7, seq=43, timestamp_us=1235567, signed=True,
                 frame=bytes.fromhex(
                     'edba01020107002b0000006fda12000000000008000000c03f000010c02e7b1bd018b4ef37b16a7681')),
    GoldenVector('telemetry', Telemetry(
        wheel_angle=(0.5, -0.25), accel=(0.0, 0.0, 9.8125), gyro=(0.001953125, 0.0, -0.5),
        cell_voltage=(4.0, 3.90625, 3.875, 0.0), motor_current=(0.25, -0.125), buttons=5,
        status=1, cells=3, loop_time_us=412, loop_time_max_us=980, ack_seq=42),
                 robot_id=7, seq=1000, timestamp_us=1240000, signed=False,
                 frame=bytes.fromhex(
                     'edba0101000700e8030000c0eb12000000000043000000003f000080be000000000000000000001d410000003b00000000000000bf0000804000007a4000007840000000000000803e000000be0501039c01d4032a000000d3c1769f')),
    GoldenVector('setpoint', Setpoint(theta_ref=0.0, mode=1, value=0.25, yaw_rate=-0.5),
                 robot_id=7, seq=44, timestamp_us=0, signed=False,
                 frame=bytes.fromhex(
                     'edba01030007002c00000000000000000000000d0000000000010000803e000000bfb7cc9954')),
    GoldenVector('param_set', ParamSet(id=1, value=100.0),
                 robot_id=7, seq=45, timestamp_us=0, signed=False,
                 frame=bytes.fromhex(
                     'edba01040007002d0000000000000000000000060001000000c8429bdd53f3')),
    GoldenVector('param_get', ParamGet(id=3),
                 robot_id=7, seq=46, timestamp_us=0, signed=False,
                 frame=bytes.fromhex(
                     'edba01050007002e0000000000000000000000020003005b32fcff')),
    GoldenVector('param_value', ParamValue(id=3, value=12.0, ok=1),
                 robot_id=7, seq=1001, timestamp_us=1250000, signed=False,
                 frame=bytes.fromhex(
                     'edba0106000700e9030000d0121300000000000700030000004041014fbca3a9')),
    GoldenVector('heartbeat', Heartbeat(time_us=987654321),
                 robot_id=7, seq=47, timestamp_us=987654321, signed=False,
                 frame=bytes.fromhex(
                     'edba01070007002f000000b168de3a000000000800b168de3a00000000e13d8a3c')),
    GoldenVector('arm', Arm(arm=1),
                 robot_id=7, seq=48, timestamp_us=0, signed=True,
                 frame=bytes.fromhex(
                     'edba0108010700300000000000000000000000010001a4f50e4c462f93bf7edf1ee4')),
]
