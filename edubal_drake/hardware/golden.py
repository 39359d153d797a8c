"""Golden byte vectors of protocol v3 (normative; docs/protocol.md lists the same bytes).

Both implementations are checked against them: the Python reference
(tests/test_protocol.py, which also rebuilds vectors by hand from the
documented layout) and the C header (compiled with the system C compiler by
tests/test_protocol_c.py). HELLO, COOKIE and WELCOME are signed with the long-term key
``GOLDEN_KEY``; the other signed vectors with the session key of
``GOLDEN_HOST_NONCE``, ``GOLDEN_ROBOT_NONCE`` and ``GOLDEN_SESSION``.
"""

from __future__ import annotations

from dataclasses import dataclass

from .protocol import (
    Arm,
    Cookie,
    Heartbeat,
    Hello,
    MotorCommand,
    ParamGet,
    ParamSet,
    ParamValue,
    RobotState,
    Setpoint,
    Telemetry,
    Welcome,
    session_key,
)

__all__ = ["GoldenVector", "GOLDEN", "GOLDEN_KEY", "GOLDEN_HOST_NONCE", "GOLDEN_ROBOT_NONCE",
           "GOLDEN_SESSION", "GOLDEN_SESSION_KEY"]


@dataclass(frozen=True)
class GoldenVector:
    """``key``: None (unsigned), "long" (the long-term key) or "session" (the session key)."""

    name: str
    message: object
    robot_id: int
    session: int
    seq: int
    timestamp_us: int
    key: str | None
    frame: bytes

    @property
    def signed(self) -> bool:
        return self.key is not None

    @property
    def key_bytes(self) -> bytes | None:
        return {None: None, "long": GOLDEN_KEY, "session": GOLDEN_SESSION_KEY}[self.key]


GOLDEN_KEY = b'edubal-lab-key-07'
GOLDEN_HOST_NONCE = bytes(range(16))
GOLDEN_ROBOT_NONCE = bytes(range(0xA0, 0xB0))
GOLDEN_SESSION = 0x5EED0007
GOLDEN_SESSION_KEY = session_key(GOLDEN_KEY, GOLDEN_HOST_NONCE, GOLDEN_ROBOT_NONCE, GOLDEN_SESSION)
GOLDEN = [
    GoldenVector('hello', Hello(host_nonce=bytes(range(16))),
                 robot_id=7, session=0x00000000, seq=0, timestamp_us=1234000, key='long',
                 frame=bytes.fromhex(
                     'edba0309010700000000000000000050d41200000000002000000102030405060708090a0b0c'
                     '0d0e0f00000000000000000000000000000000e74031e601ea7e7d40df8484')),
    GoldenVector('cookie', Cookie(host_nonce=bytes(range(16)), cookie=bytes(range(0xC0, 0xD0))),
                 robot_id=7, session=0x00000000, seq=0, timestamp_us=1400, key='long',
                 frame=bytes.fromhex(
                     'edba030c010700000000000000000078050000000000002000000102030405060708090a0b0c'
                     '0d0e0fc0c1c2c3c4c5c6c7c8c9cacbcccdcecff6cfcef40137ad6c651293af')),
    GoldenVector('hello_cookie', Hello(host_nonce=bytes(range(16)),
                                       cookie=bytes(range(0xC0, 0xD0))),
                 robot_id=7, session=0x00000000, seq=0, timestamp_us=1235000, key='long',
                 frame=bytes.fromhex(
                     'edba0309010700000000000000000038d81200000000002000000102030405060708090a0b0c'
                     '0d0e0fc0c1c2c3c4c5c6c7c8c9cacbcccdcecf92635dfe8a203bc30371b5b2')),
    GoldenVector('welcome', Welcome(host_nonce=bytes(range(16)),
                                    robot_nonce=bytes(range(0xA0, 0xB0)), loop=1),
                 robot_id=7, session=0x5EED0007, seq=0, timestamp_us=1500, key='long',
                 frame=bytes.fromhex(
                     'edba030a0107000700ed5e00000000dc050000000000002100000102030405060708090a0b0c'
                     '0d0e0fa0a1a2a3a4a5a6a7a8a9aaabacadaeaf01c579fa92b31101b10597b91a')),
    GoldenVector('motor_command', MotorCommand(voltage=(1.5, -2.25)),
                 robot_id=7, session=0x5EED0007, seq=42, timestamp_us=1234567, key=None,
                 frame=bytes.fromhex(
                     'edba03020007000700ed5e2a00000087d612000000000008000000c03f000010c072d0e84b')),
    GoldenVector('motor_command_signed', MotorCommand(voltage=(1.5, -2.25)),
                 robot_id=7, session=0x5EED0007, seq=43, timestamp_us=1235567, key='session',
                 frame=bytes.fromhex(
                     'edba03020107000700ed5e2b0000006fda12000000000008000000c03f000010c0a4013a59d4'
                     'f1c4834e39e00c')),
    GoldenVector('telemetry', Telemetry(
        wheel_angle=(0.5, -0.25), accel=(0.0, 0.0, 9.8125), gyro=(0.001953125, 0.0, -0.5),
        cell_voltage=(4.0, 3.90625, 3.875, 0.0), motor_current=(0.25, -0.125), buttons=5,
        status=1, cells=3, loop_time_us=412, loop_time_max_us=980, ack_seq=42),
                 robot_id=7, session=0x5EED0007, seq=1000, timestamp_us=1240000, key=None,
                 frame=bytes.fromhex(
                     'edba03010007000700ed5ee8030000c0eb12000000000043000000003f000080be0000000000'
                     '00000000001d410000003b00000000000000bf0000804000007a400000784000000000000080'
                     '3e000000be0501039c01d4032a0000009b08fe30')),
    GoldenVector('state', RobotState(
        estimated_state=(0.5, -0.25, 0.0078125, 0.125), tilt=(0.1875, 0.125),
        motor_voltage=(1.5, 1.25), wheel_speed_ref=-2.5, command=(0.0, 0.0, 0.25, -0.5), mode=1,
        supervisor_flags=1, enable_scale=1.0, cell_voltage=(4.0, 3.90625, 3.875, 0.0),
        motor_current=(0.25, -0.125), cells=3, status=1, loop_time_us=312, loop_time_max_us=850,
        ack_seq=44),
                 robot_id=7, session=0x5EED0007, seq=1002, timestamp_us=1260000, key='session',
                 frame=bytes.fromhex(
                     'edba030b0107000700ed5eea030000e0391300000000005c000000003f000080be0000003c00'
                     '00003e0000403e0000003e0000c03f0000a03f000020c000000000000000000000803e000000'
                     'bf01010000803f0000804000007a4000007840000000000000803e000000be0301380152032c'
                     '000000a84b57b76a648b1fde586c2b')),
    GoldenVector('setpoint', Setpoint(theta_ref=0.0, position_ref=0.0, velocity_ref=0.25, yaw_rate=-0.5),
                 robot_id=7, session=0x5EED0007, seq=44, timestamp_us=0, key='session',
                 frame=bytes.fromhex(
                     'edba03030107000700ed5e2c0000000000000000000000100000000000000000000000803e00'
                     '0000bf28074edaf9868bc20b9c1bdf')),
    GoldenVector('param_set', ParamSet(id=32, value=0.5),
                 robot_id=7, session=0x5EED0007, seq=45, timestamp_us=0, key='session',
                 frame=bytes.fromhex(
                     'edba03040107000700ed5e2d0000000000000000000000060020000000003fffbad3bb99c5f7'
                     'c8f03a0d85')),
    GoldenVector('param_get', ParamGet(id=3),
                 robot_id=7, session=0x5EED0007, seq=46, timestamp_us=0, key=None,
                 frame=bytes.fromhex(
                     'edba03050007000700ed5e2e000000000000000000000002000300b73a9a3e')),
    GoldenVector('param_value', ParamValue(id=32, value=0.5, result=0, request_seq=45),
                 robot_id=7, session=0x5EED0007, seq=1001, timestamp_us=1250000, key='session',
                 frame=bytes.fromhex(
                     'edba03060107000700ed5ee9030000d0121300000000000b0020000000003f002d0000007fbd'
                     'a3bb73c6a6e7b083dc84')),
    GoldenVector('heartbeat', Heartbeat(time_us=987654321),
                 robot_id=7, session=0x5EED0007, seq=47, timestamp_us=987654321, key=None,
                 frame=bytes.fromhex(
                     'edba03070007000700ed5e2f000000b168de3a000000000800b168de3a000000000e74d78e')),
    GoldenVector('arm', Arm(arm=1),
                 robot_id=7, session=0x5EED0007, seq=48, timestamp_us=0, key='session',
                 frame=bytes.fromhex(
                     'edba03080107000700ed5e300000000000000000000000010001238b40b8e0c9f1859af45c79')),
]


def markdown() -> str:
    """The golden vectors as docs/protocol.md lists them (between its ``golden-vectors``
    markers; ``python -m edubal_drake.hardware.golden docs/protocol.md`` rewrites them)."""
    keys = {None: "unsigned", "long": "signed with the long-term key",
            "session": "signed with the session key"}
    parts = []
    for g in GOLDEN:
        hexed = g.frame.hex()
        rows = "\n".join(hexed[i:i + 64] for i in range(0, len(hexed), 64))
        parts.append(f"**{g.name}**: `{g.message!r}`, robot id {g.robot_id}, session "
                     f"0x{g.session:08X}, seq {g.seq}, timestamp {g.timestamp_us} us, "
                     f"{keys[g.key]} ({len(g.frame)} bytes)\n\n```\n{rows}\n```\n")
    return "\n".join(parts)


MARKERS = ("<!-- golden-vectors -->\n", "<!-- /golden-vectors -->")


def _rewrite(path: str) -> None:
    import re
    from pathlib import Path

    text = Path(path).read_text()
    start, end = (re.escape(m) for m in MARKERS)
    new, n = re.subn(f"{start}.*?{end}", lambda _: MARKERS[0] + "\n" + markdown() + "\n"
                     + MARKERS[1], text, flags=re.S)
    if n != 1:
        raise SystemExit(f"{path}: no golden-vectors markers")
    Path(path).write_text(new)


if __name__ == "__main__":
    import sys

    _rewrite(sys.argv[1])
