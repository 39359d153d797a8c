"""The EduBal wire protocol, version 1 (normative description: docs/protocol.md).

A frame (little-endian)::

    offset size field
    0      2    magic 0xBAED (bytes ED BA)
    2      1    version (1)
    3      1    message type (MsgType)
    4      1    flags (bit 0: signed)
    5      2    robot id
    7      4    sequence number (per sender, +1 per frame, wraps)
    11     8    device timestamp [us]
    19     2    payload length n (<= MAX_PAYLOAD)
    21     n    payload
    21+n   8    signature, if signed: HMAC-SHA256(key, bytes 0 .. 21+n-1), first 8 bytes
    ...    4    CRC-32 (IEEE 802.3, as zlib.crc32) of every byte before it

UDP carries one frame per datagram; a serial line carries COBS-encoded
frames, each followed by a zero byte (:func:`cobs_encode`).

:class:`Receiver` applies the acceptance rules and counts every drop by
reason: malformed (length, magic, version, type, payload size), bad CRC,
wrong robot id, missing or bad signature (when a key is configured),
stale sequence number (duplicates and late, reordered frames), unexpected
source.
"""

from __future__ import annotations

import enum
import hashlib
import hmac
import struct
import zlib
from dataclasses import dataclass, field, fields

__all__ = ["MAGIC", "VERSION", "MAX_PAYLOAD", "SIGNATURE_BYTES", "MsgType", "ProtocolError",
           "Frame", "encode_frame", "decode_frame", "Telemetry", "MotorCommand", "Setpoint",
           "ParamSet", "ParamGet", "ParamValue", "Heartbeat", "Arm", "PARAMS", "Receiver",
           "LinkCounters", "cobs_encode", "cobs_decode", "payload_class"]

MAGIC = 0xBAED
VERSION = 1
MAX_PAYLOAD = 255
SIGNATURE_BYTES = 8
FLAG_SIGNED = 0x01
_HEADER = struct.Struct("<HBBBHIQH")
_CRC = struct.Struct("<I")
HEADER_BYTES = _HEADER.size  # 21


class MsgType(enum.IntEnum):
    TELEMETRY = 1
    MOTOR_COMMAND = 2
    SETPOINT = 3
    PARAM_SET = 4
    PARAM_GET = 5
    PARAM_VALUE = 6
    HEARTBEAT = 7
    ARM = 8


class ProtocolError(ValueError):
    """A frame that must be dropped; ``reason`` is the counter it goes to."""

    def __init__(self, reason: str, message: str):
        super().__init__(f"{reason}: {message}")
        self.reason = reason


# ----------------------------------------------------------------------------- payloads
class _Payload:
    """Fixed-layout payloads: ``FORMAT`` (struct) over the dataclass fields, flattened."""

    FORMAT: struct.Struct
    TYPE: MsgType

    def pack(self) -> bytes:
        values = []
        for f in fields(self):
            v = getattr(self, f.name)
            values.extend(v if isinstance(v, (tuple, list)) else [v])
        return self.FORMAT.pack(*values)

    @classmethod
    def unpack(cls, payload: bytes):
        if len(payload) != cls.FORMAT.size:
            raise ProtocolError("payload", f"{cls.TYPE.name} payload has {len(payload)} bytes, "
                                f"expected {cls.FORMAT.size}")
        values = list(cls.FORMAT.unpack(payload))
        out = {}
        for f in fields(cls):
            n = _ARRAY_SIZES.get((cls.__name__, f.name), 0)
            if n:
                out[f.name], values = tuple(values[:n]), values[n:]
            else:
                out[f.name], values = values[0], values[1:]
        return cls(**out)


_ARRAY_SIZES = {("Telemetry", "wheel_angle"): 2, ("Telemetry", "accel"): 3,
                ("Telemetry", "gyro"): 3, ("Telemetry", "cell_voltage"): 4,
                ("Telemetry", "motor_current"): 2, ("MotorCommand", "voltage"): 2}

#: Telemetry ``status`` bits.
STATUS_ARMED, STATUS_COMMAND_TIMEOUT, STATUS_FAULT = 0x01, 0x02, 0x04


@dataclass
class Telemetry(_Payload):
    """Robot -> host, every telemetry period (67 bytes).

    wheel_angle [rad] (encoders, left/right), accel [m/s^2] and gyro [rad/s]
    (IMU, body frame), cell_voltage [V] (``cells`` of 4 slots used),
    motor_current [A], buttons (bit i: button i pressed), status (bit 0
    armed, bit 1 command timeout, bit 2 fault), loop_time_us and
    loop_time_max_us (firmware loop timing), ack_seq (sequence number of the
    last motor command applied).
    """

    wheel_angle: tuple = (0.0, 0.0)
    accel: tuple = (0.0, 0.0, 0.0)
    gyro: tuple = (0.0, 0.0, 0.0)
    cell_voltage: tuple = (0.0, 0.0, 0.0, 0.0)
    motor_current: tuple = (0.0, 0.0)
    buttons: int = 0
    status: int = 0
    cells: int = 3
    loop_time_us: int = 0
    loop_time_max_us: int = 0
    ack_seq: int = 0
    FORMAT = struct.Struct("<2f3f3f4f2fBBBHHI")
    TYPE = MsgType.TELEMETRY


@dataclass
class MotorCommand(_Payload):
    """Host -> robot: armature voltages (left, right) [V] (8 bytes)."""

    voltage: tuple = (0.0, 0.0)
    FORMAT = struct.Struct("<2f")
    TYPE = MsgType.MOTOR_COMMAND


@dataclass
class Setpoint(_Payload):
    """Host -> robot, for on-board controllers: theta_ref [rad], mode (0 position [m],
    1 velocity [m/s]) with its value, yaw rate [rad/s] (13 bytes)."""

    theta_ref: float = 0.0
    mode: int = 0
    value: float = 0.0
    yaw_rate: float = 0.0
    FORMAT = struct.Struct("<fBff")
    TYPE = MsgType.SETPOINT


@dataclass
class ParamSet(_Payload):
    """Host -> robot: set parameter ``id`` (see :data:`PARAMS`) to ``value`` (6 bytes)."""

    id: int = 0
    value: float = 0.0
    FORMAT = struct.Struct("<Hf")
    TYPE = MsgType.PARAM_SET


@dataclass
class ParamGet(_Payload):
    """Host -> robot: ask for parameter ``id`` (2 bytes)."""

    id: int = 0
    FORMAT = struct.Struct("<H")
    TYPE = MsgType.PARAM_GET


@dataclass
class ParamValue(_Payload):
    """Robot -> host: the value of parameter ``id`` after a set or get; ok = 0 for an
    unknown id or a rejected value (7 bytes)."""

    id: int = 0
    value: float = 0.0
    ok: int = 1
    FORMAT = struct.Struct("<HfB")
    TYPE = MsgType.PARAM_VALUE


@dataclass
class Heartbeat(_Payload):
    """Either way: the sender's clock [us]; the robot echoes the host's heartbeats (8 bytes)."""

    time_us: int = 0
    FORMAT = struct.Struct("<Q")
    TYPE = MsgType.HEARTBEAT


@dataclass
class Arm(_Payload):
    """Host -> robot: 1 arms the motors, 0 disarms them (1 byte)."""

    arm: int = 0
    FORMAT = struct.Struct("<B")
    TYPE = MsgType.ARM


_PAYLOADS = {cls.TYPE: cls for cls in (Telemetry, MotorCommand, Setpoint, ParamSet, ParamGet,
                                        ParamValue, Heartbeat, Arm)}

#: Robot-side parameters (id: (name, unit, low, high)).
PARAMS = {1: ("command_timeout_ms", "ms", 5.0, 1000.0),
          2: ("telemetry_period_us", "us", 500.0, 100000.0),
          3: ("voltage_limit", "V", 0.0, 12.0)}


def payload_class(msg_type: int):
    """The payload dataclass of a message type."""
    return _PAYLOADS[MsgType(msg_type)]


# ----------------------------------------------------------------------------- frames
@dataclass
class Frame:
    """A decoded frame."""

    type: MsgType
    robot_id: int
    seq: int
    timestamp_us: int
    payload: bytes
    signed: bool = False

    def message(self):
        """The payload as its dataclass (:class:`ProtocolError` on a wrong size)."""
        return payload_class(self.type).unpack(self.payload)


def _signature(key: bytes, data: bytes) -> bytes:
    return hmac.new(key, data, hashlib.sha256).digest()[:SIGNATURE_BYTES]


def encode_frame(message, robot_id: int, seq: int, timestamp_us: int,
                 key: bytes | None = None) -> bytes:
    """Encode a payload dataclass (or ``(MsgType, bytes)``) as a frame, signed when ``key``."""
    if isinstance(message, tuple):
        msg_type, payload = message
    else:
        msg_type, payload = message.TYPE, message.pack()
    if len(payload) > MAX_PAYLOAD:
        raise ValueError(f"payload of {len(payload)} bytes exceeds {MAX_PAYLOAD}")
    flags = FLAG_SIGNED if key else 0
    body = _HEADER.pack(MAGIC, VERSION, int(msg_type), flags, robot_id & 0xFFFF,
                        seq & 0xFFFFFFFF, timestamp_us & 0xFFFFFFFFFFFFFFFF, len(payload)) + payload
    if key:
        body += _signature(key, body)
    return body + _CRC.pack(zlib.crc32(body))


def decode_frame(data: bytes, key: bytes | None = None) -> Frame:
    """Decode and check one frame; raise :class:`ProtocolError` (with a drop reason).

    With a ``key``, unsigned frames are rejected (reason ``unsigned``).
    """
    data = bytes(data)
    if len(data) < HEADER_BYTES + _CRC.size:
        raise ProtocolError("length", f"{len(data)} bytes is shorter than a frame")
    magic, version, msg_type, flags, robot_id, seq, stamp, n = _HEADER.unpack_from(data)
    if magic != MAGIC:
        raise ProtocolError("magic", f"magic 0x{magic:04X}")
    signed = bool(flags & FLAG_SIGNED)
    expected = HEADER_BYTES + n + (SIGNATURE_BYTES if signed else 0) + _CRC.size
    if n > MAX_PAYLOAD or len(data) != expected:
        raise ProtocolError("length", f"{len(data)} bytes, header says {expected}")
    (crc,) = _CRC.unpack_from(data, len(data) - _CRC.size)
    if crc != zlib.crc32(data[:-_CRC.size]):
        raise ProtocolError("crc", "CRC mismatch")
    if version != VERSION:
        raise ProtocolError("version", f"version {version}, this is {VERSION}")
    if flags & ~FLAG_SIGNED:
        raise ProtocolError("flags", f"unknown flags 0x{flags:02X}")
    end = HEADER_BYTES + n
    if key:
        if not signed:
            raise ProtocolError("unsigned", "unsigned frame where a key is configured")
        if not hmac.compare_digest(data[end:end + SIGNATURE_BYTES], _signature(key, data[:end])):
            raise ProtocolError("signature", "bad signature")
    try:
        kind = MsgType(msg_type)
    except ValueError:
        raise ProtocolError("type", f"unknown message type {msg_type}") from None
    payload = data[HEADER_BYTES:end]
    if len(payload) != _PAYLOADS[kind].FORMAT.size:
        raise ProtocolError("payload", f"{kind.name} payload has {len(payload)} bytes")
    return Frame(kind, robot_id, seq, stamp, payload, signed)


# ----------------------------------------------------------------------------- receiving
@dataclass
class LinkCounters:
    """Frames accepted and dropped, by reason."""

    accepted: int = 0
    dropped: dict = field(default_factory=dict)

    def drop(self, reason: str) -> None:
        self.dropped[reason] = self.dropped.get(reason, 0) + 1

    @property
    def dropped_total(self) -> int:
        return sum(self.dropped.values())


def _newer(seq: int, last: int) -> bool:
    """Serial-number arithmetic (RFC 1982) on 32 bits: is ``seq`` after ``last``?"""
    d = (seq - last) & 0xFFFFFFFF
    return 0 < d < 0x80000000


class Receiver:
    """Acceptance rules of one end of the link (see the module docstring).

    Parameters
    ----------
    robot_id : int
        The robot this link talks to; other ids are dropped.
    key : bytes, optional
        Per-robot key: frames must be signed with it.
    source : hashable, optional
        The only accepted source address; ``lock_source`` takes the first
        accepted frame's source instead.
    resync_after_us : int
        After this long without an accepted frame, the next valid frame
        restarts the sequence (a rebooted peer starts again at 0).
    """

    def __init__(self, robot_id: int, key: bytes | None = None, source=None,
                 lock_source: bool = False, resync_after_us: int = 1_000_000):
        self.robot_id, self.key, self.source = robot_id, key, source
        self.lock_source = lock_source
        self.resync_after_us = resync_after_us
        self.counters = LinkCounters()
        self.last_seq: int | None = None
        self.last_accept_us: int | None = None

    def accept(self, data: bytes, source=None, now_us: int = 0) -> Frame | None:
        """The frame if it passes every rule, else None (and the drop is counted)."""
        try:
            frame = decode_frame(data, self.key)
        except ProtocolError as err:
            self.counters.drop(err.reason)
            return None
        if frame.robot_id != self.robot_id:
            self.counters.drop("robot_id")
            return None
        if self.source is not None and source != self.source:
            self.counters.drop("source")
            return None
        resync = (self.last_accept_us is not None
                  and now_us - self.last_accept_us >= self.resync_after_us)
        if self.last_seq is not None and not resync and not _newer(frame.seq, self.last_seq):
            self.counters.drop("stale")
            return None
        if self.source is None and self.lock_source:
            self.source = source
        self.last_seq, self.last_accept_us = frame.seq, now_us
        self.counters.accepted += 1
        return frame


# ----------------------------------------------------------------------------- COBS
def cobs_encode(data: bytes) -> bytes:
    """Consistent Overhead Byte Stuffing; the result has no zero byte (append 0 to frame it)."""
    out, block = bytearray(), bytearray()
    for byte in data:
        if byte == 0:
            out += bytes([len(block) + 1]) + block
            block.clear()
        else:
            block.append(byte)
            if len(block) == 254:
                out += b"\xff" + block
                block.clear()
    out += bytes([len(block) + 1]) + block
    return bytes(out)


def cobs_decode(data: bytes) -> bytes:
    """Inverse of :func:`cobs_encode` (without the terminating zero); ValueError if invalid."""
    out, i, n = bytearray(), 0, len(data)
    while i < n:
        code = data[i]
        end = i + code
        if code == 0 or end > n:
            raise ValueError("COBS: a zero code or a block that runs past the end")
        block = data[i + 1:end]
        if 0 in block:
            raise ValueError("COBS: zero byte inside a block")
        out += block
        i = end
        if code != 0xFF and i < n:
            out.append(0)
    return bytes(out)
