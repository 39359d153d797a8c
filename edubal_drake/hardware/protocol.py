"""The EduBal wire protocol, version 3 (normative description: docs/protocol.md).

A frame (little-endian)::

    offset size field
    0      2    magic 0xBAED (bytes ED BA)
    2      1    version (3)
    3      1    message type (MsgType)
    4      1    flags (bit 0: signed)
    5      2    robot id
    7      4    session id (0 in HELLO)
    11     4    sequence number (per sender and session, 1, 2, ...; 0 outside a session)
    15     8    sender's timestamp [us]
    23     2    payload length n (= the type's payload size)
    25     n    payload
    25+n   8    tag, if signed: HMAC-SHA256(K, bytes 0 .. 25+n-1), first 8 bytes
    ...    4    CRC-32 (IEEE 802.3, as zlib.crc32) of every byte before it

K is the robot's long-term key for HELLO, COOKIE and WELCOME and the session key
(:func:`session_key`, from both sides' nonces) for every other frame, so a
frame recorded in one session is never valid in another. Within a session,
:class:`ReplayWindow` accepts each sequence number once (a 64-frame reorder
window).

The session handshake (:class:`HostEndpoint`, :class:`RobotEndpoint`)::

    host  -> robot  HELLO(host_nonce, 0)                    session 0, long-term key
    robot -> host   COOKIE(host_nonce, cookie)              session 0, long-term key
    host  -> robot  HELLO(host_nonce, cookie)               session 0, long-term key
    robot -> host   WELCOME(host_nonce, robot_nonce, loop)  new session id, long-term key
    host  -> robot  any frame of the new session            session key: the robot switches

The COOKIE is stateless (DTLS's HelloVerifyRequest, RFC 6347 4.2.1): a MAC
of the robot's clock (about 1 s epochs, the current or the previous one
accepted; on an unsigned link of the source address and host nonce too) under
a secret the robot draws at boot. The robot remembers nothing for it and
answers every authentic first HELLO (no budget a recording could use up: its
cost is two HMACs, bounded by the robot's read budget a tick); only a HELLO
with a valid cookie, i.e. sent by a key holder within the last one to two
seconds, is charged to the session budget and remembered. A robot keeps its
current session until a frame of a new one proves the host has the key.

Cheap checks come first (length, magic, version, robot id, session id,
payload size, CRC) and the HMAC last, so a flood of foreign datagrams costs
a few comparisons each.
"""

from __future__ import annotations

import enum
import hashlib
import hmac
import os
import struct
import zlib
from collections import deque
from dataclasses import dataclass, field, fields

__all__ = ["MAGIC", "VERSION", "MAX_PAYLOAD", "SIGNATURE_BYTES", "NONCE_BYTES", "MIN_KEY_BYTES",
           "MsgType",
           "ProtocolError", "Frame", "encode_frame", "decode_frame", "Telemetry", "MotorCommand",
           "Setpoint", "ParamSet", "ParamGet", "ParamValue", "Heartbeat", "Arm", "Hello",
           "Cookie", "COOKIE_BYTES", "Welcome", "RobotState", "LINK_PARAMS", "PARAM_RESULTS",
           "LOOP_HOST", "LOOP_ROBOT",
           "ReplayWindow", "session_key", "HostEndpoint", "RobotEndpoint", "LinkCounters",
           "cobs_encode", "cobs_decode", "payload_class", "layout_error", "header_session_seq"]

MAGIC = 0xBAED
VERSION = 3
MAX_PAYLOAD = 255
SIGNATURE_BYTES = 8
NONCE_BYTES = 16
#: A COOKIE's cookie [bytes]; a first HELLO carries zeros.
COOKIE_BYTES = 16
#: The shortest long-term key an endpoint takes [bytes] (edubal key writes 64: 256 random bits).
MIN_KEY_BYTES = 16
FLAG_SIGNED = 0x01
_HEADER = struct.Struct("<HBBBHIIQH")
_CRC = struct.Struct("<I")
HEADER_BYTES = _HEADER.size  # 25
_PREFIX = struct.pack("<HB", MAGIC, VERSION)
#: Where the loop runs (WELCOME's ``loop``): the firmware diagram on the host, motor
#: commands over the link; or the firmware on the robot, setpoints and parameters over it.
LOOP_HOST, LOOP_ROBOT = 0, 1


class MsgType(enum.IntEnum):
    TELEMETRY = 1
    MOTOR_COMMAND = 2
    SETPOINT = 3
    PARAM_SET = 4
    PARAM_GET = 5
    PARAM_VALUE = 6
    HEARTBEAT = 7
    ARM = 8
    HELLO = 9
    WELCOME = 10
    STATE = 11
    COOKIE = 12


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
    ARRAYS: dict = {}

    def pack(self) -> bytes:
        values = []
        for f in fields(self):
            v = getattr(self, f.name)
            values.extend(v if f.name in self.ARRAYS else [v])
        return self.FORMAT.pack(*values)

    @classmethod
    def unpack(cls, payload: bytes):
        if len(payload) != cls.FORMAT.size:
            raise ProtocolError("payload", f"{cls.TYPE.name} payload has {len(payload)} bytes, "
                                f"expected {cls.FORMAT.size}")
        values = list(cls.FORMAT.unpack(payload))
        out = {}
        for f in fields(cls):
            n = cls.ARRAYS.get(f.name, 0)
            if n:
                out[f.name], values = tuple(values[:n]), values[n:]
            else:
                out[f.name], values = values[0], values[1:]
        return cls(**out)


#: TELEMETRY and STATE ``status`` bits (the robot's link state; bit 2 is reserved).
STATUS_ARMED, STATUS_COMMAND_TIMEOUT, STATUS_HOST_LOST = 0x01, 0x02, 0x08


@dataclass
class Telemetry(_Payload):
    """Robot -> host, raw sensors for a firmware on the host (``loop`` host; 67 bytes).

    wheel_angle [rad] (encoders, left/right), accel [m/s^2] and gyro [rad/s]
    (IMU, body frame), cell_voltage [V] (``cells`` of 4 slots used),
    motor_current [A], buttons (bit i: button i pressed), status (STATUS_*
    bits: 0 armed, 1 command timeout, 3 host lost), loop_time_us and
    loop_time_max_us (the robot loop's work per tick), ack_seq (sequence
    number of the last motor command applied).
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
    ARRAYS = {"wheel_angle": 2, "accel": 3, "gyro": 3, "cell_voltage": 4, "motor_current": 2}


@dataclass
class RobotState(_Payload):
    """Robot -> host, the on-board firmware's signals (``loop`` robot; 92 bytes).

    estimated_state (phi, phi_dot, theta - theta_eq, theta_dot), tilt (theta,
    theta_dot) [rad, rad/s], motor_voltage [V], wheel_speed_ref [rad/s], the
    command the firmware runs (theta_ref, position_ref, velocity_ref,
    yaw_rate), the supervisor (mode, flags: bit 0 enabled, bits 1-4 faults
    angle, slip, battery, sensor, bit 5 battery warning; enable_scale),
    cell_voltage [V], motor_current [A], cells, status (STATUS_* bits),
    loop_time_us / loop_time_max_us, ack_seq (the last setpoint applied).
    """

    estimated_state: tuple = (0.0, 0.0, 0.0, 0.0)
    tilt: tuple = (0.0, 0.0)
    motor_voltage: tuple = (0.0, 0.0)
    wheel_speed_ref: float = 0.0
    command: tuple = (0.0, 0.0, 0.0, 0.0)
    mode: int = 0
    supervisor_flags: int = 0
    enable_scale: float = 0.0
    cell_voltage: tuple = (0.0, 0.0, 0.0, 0.0)
    motor_current: tuple = (0.0, 0.0)
    cells: int = 3
    status: int = 0
    loop_time_us: int = 0
    loop_time_max_us: int = 0
    ack_seq: int = 0
    FORMAT = struct.Struct("<4f2f2ff4fBBf4f2fBBHHI")
    TYPE = MsgType.STATE
    ARRAYS = {"estimated_state": 4, "tilt": 2, "motor_voltage": 2, "command": 4,
              "cell_voltage": 4, "motor_current": 2}


@dataclass
class MotorCommand(_Payload):
    """Host -> robot (``loop`` host): armature voltages (left, right) [V] (8 bytes)."""

    voltage: tuple = (0.0, 0.0)
    FORMAT = struct.Struct("<2f")
    TYPE = MsgType.MOTOR_COMMAND
    ARRAYS = {"voltage": 2}


@dataclass
class Setpoint(_Payload):
    """Host -> robot (``loop`` robot): the firmware's command input (16 bytes).

    theta_ref [rad], position_ref [m], velocity_ref [m/s], yaw_rate [rad/s].
    """

    theta_ref: float = 0.0
    position_ref: float = 0.0
    velocity_ref: float = 0.0
    yaw_rate: float = 0.0
    FORMAT = struct.Struct("<4f")
    TYPE = MsgType.SETPOINT


@dataclass
class ParamSet(_Payload):
    """Host -> robot: set parameter ``id`` to ``value`` (6 bytes); answered by PARAM_VALUE."""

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
    """Robot -> host: the value of parameter ``id`` after a set or get (11 bytes).

    ``result`` (:data:`PARAM_RESULTS`): 0 applied / read; otherwise why the
    request was refused, and ``value`` is the parameter's current value (NaN
    for an unknown id). ``request_seq`` is the request's sequence number.
    """

    id: int = 0
    value: float = 0.0
    result: int = 0
    request_seq: int = 0
    FORMAT = struct.Struct("<HfBI")
    TYPE = MsgType.PARAM_VALUE


#: PARAM_VALUE ``result`` codes.
PARAM_RESULTS = {0: "ok", 1: "unknown parameter id", 2: "value out of range",
                 3: "not a finite number", 4: "not available in this loop mode or controller"}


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


@dataclass
class Hello(_Payload):
    """Host -> robot: open a session with a fresh ``host_nonce`` (16 random bytes) and the
    robot's ``cookie`` for it (zeros in the first HELLO, then the COOKIE's) (32 bytes)."""

    host_nonce: bytes = bytes(NONCE_BYTES)
    cookie: bytes = bytes(COOKIE_BYTES)
    FORMAT = struct.Struct(f"<{NONCE_BYTES}s{COOKIE_BYTES}s")
    TYPE = MsgType.HELLO


@dataclass
class Cookie(_Payload):
    """Robot -> host: the answer to a HELLO without a valid cookie: its nonce echoed and the
    cookie to send back in a second HELLO with that nonce (32 bytes)."""

    host_nonce: bytes = bytes(NONCE_BYTES)
    cookie: bytes = bytes(COOKIE_BYTES)
    FORMAT = struct.Struct(f"<{NONCE_BYTES}s{COOKIE_BYTES}s")
    TYPE = MsgType.COOKIE


@dataclass
class Welcome(_Payload):
    """Robot -> host: the host's nonce echoed, the robot's fresh nonce, where the loop runs
    (:data:`LOOP_HOST` or :data:`LOOP_ROBOT`) (33 bytes). The frame's session field is the new
    session's id."""

    host_nonce: bytes = bytes(NONCE_BYTES)
    robot_nonce: bytes = bytes(NONCE_BYTES)
    loop: int = LOOP_HOST
    FORMAT = struct.Struct(f"<{NONCE_BYTES}s{NONCE_BYTES}sB")
    TYPE = MsgType.WELCOME


_PAYLOADS = {cls.TYPE: cls for cls in (Telemetry, MotorCommand, Setpoint, ParamSet, ParamGet,
                                        ParamValue, Heartbeat, Arm, Hello, Welcome, RobotState,
                                        Cookie)}
_SIZES = {int(t): cls.FORMAT.size for t, cls in _PAYLOADS.items()}

#: The robot's link parameters in every loop mode (id: (name, unit, low, high)); an on-board
#: firmware adds its own (:mod:`edubal_drake.hardware.robot_params`).
LINK_PARAMS = {1: ("command_timeout_ms", "ms", 5.0, 1000.0),
               2: ("telemetry_period_us", "us", 1000.0, 100000.0),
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
    session: int
    seq: int
    timestamp_us: int
    payload: bytes
    signed: bool = False

    def message(self):
        """The payload as its dataclass (:class:`ProtocolError` on a wrong size)."""
        return payload_class(self.type).unpack(self.payload)


class _Mac:
    """HMAC-SHA256 truncated to ``size`` bytes (:data:`SIGNATURE_BYTES`), keyed once (the pads
    precomputed)."""

    def __init__(self, key: bytes, size: int = SIGNATURE_BYTES):
        self._base = hmac.new(key, digestmod=hashlib.sha256)
        self._size = size

    def tag(self, data: bytes) -> bytes:
        h = self._base.copy()
        h.update(data)
        return h.digest()[:self._size]

    def verify(self, data: bytes, tag: bytes) -> bool:
        return hmac.compare_digest(self.tag(data), tag)


def session_key(key: bytes, host_nonce: bytes, robot_nonce: bytes, session: int) -> bytes:
    """The session key: HMAC-SHA256(key, "edubal-v2 session" | host_nonce | robot_nonce |
    session id (u32 LE)), all 32 bytes."""
    return hmac.new(key, b"edubal-v2 session" + host_nonce + robot_nonce
                    + struct.pack("<I", session), hashlib.sha256).digest()


def _as_mac(key) -> _Mac | None:
    if key is None or isinstance(key, _Mac):
        return key
    return _Mac(key) if key else None


def encode_frame(message, robot_id: int, session: int, seq: int, timestamp_us: int,
                 key=None) -> bytes:
    """Encode a payload dataclass (or ``(MsgType, bytes)``) as a frame, signed when ``key``.

    ``key``: the long-term key for HELLO, COOKIE and WELCOME, the session key otherwise.
    """
    if isinstance(message, tuple):
        msg_type, payload = message
    else:
        msg_type, payload = message.TYPE, message.pack()
    if len(payload) > MAX_PAYLOAD:
        raise ValueError(f"payload of {len(payload)} bytes exceeds {MAX_PAYLOAD}")
    mac = _as_mac(key)
    flags = FLAG_SIGNED if mac else 0
    body = _HEADER.pack(MAGIC, VERSION, int(msg_type), flags, robot_id & 0xFFFF,
                        session & 0xFFFFFFFF, seq & 0xFFFFFFFF,
                        timestamp_us & 0xFFFFFFFFFFFFFFFF, len(payload)) + payload
    if mac:
        body += mac.tag(body)
    return body + _CRC.pack(zlib.crc32(body))


def _check_structure(data: bytes) -> tuple:
    """The header fields after the cheap checks (length, magic, version, flags, type, payload
    size, CRC); raises :class:`ProtocolError`."""
    if len(data) < HEADER_BYTES + _CRC.size:
        raise ProtocolError("length", f"{len(data)} bytes is shorter than a frame")
    magic, version, msg_type, flags, robot_id, session, seq, stamp, n = _HEADER.unpack_from(data)
    if magic != MAGIC:
        raise ProtocolError("magic", f"magic 0x{magic:04X}")
    signed = bool(flags & FLAG_SIGNED)
    expected = HEADER_BYTES + n + (SIGNATURE_BYTES if signed else 0) + _CRC.size
    if n > MAX_PAYLOAD or len(data) != expected:
        raise ProtocolError("length", f"{len(data)} bytes, header says {expected}")
    (crc,) = _CRC.unpack_from(data, len(data) - _CRC.size)
    if crc != zlib.crc32(memoryview(data)[:-_CRC.size]):
        raise ProtocolError("crc", "CRC mismatch")
    if version != VERSION:
        raise ProtocolError("version", f"version {version}, this is {VERSION}")
    if flags & ~FLAG_SIGNED:
        raise ProtocolError("flags", f"unknown flags 0x{flags:02X}")
    if msg_type not in _SIZES:
        raise ProtocolError("type", f"unknown message type {msg_type}")
    if n != _SIZES[msg_type]:
        raise ProtocolError("payload", f"{MsgType(msg_type).name} payload has {n} bytes")
    return msg_type, signed, robot_id, session, seq, stamp, n


def _verify(data: bytes, signed: bool, n: int, mac: _Mac | None) -> None:
    if mac is None:
        return
    if not signed:
        raise ProtocolError("unsigned", "unsigned frame where a key is configured")
    end = HEADER_BYTES + n
    if not mac.verify(data[:end], data[end:end + SIGNATURE_BYTES]):
        raise ProtocolError("signature", "bad signature")


def layout_error(data: bytes, robot_id: int | None = None) -> str | None:
    """The cheapest rejections, before any parsing: the reason a datagram cannot be a frame
    of this protocol (``length``, ``magic``, ``version``) or, with ``robot_id``, for that
    robot (``robot_id``); None when it may be. Byte comparisons only."""
    return _layout_error(data, None if robot_id is None else struct.pack("<H", robot_id))


def _layout_error(data: bytes, id_bytes: bytes | None) -> str | None:
    n = len(data)
    if n < HEADER_BYTES + _CRC.size or n > HEADER_BYTES + MAX_PAYLOAD + SIGNATURE_BYTES + 4:
        return "length"
    if data[0:3] != _PREFIX:
        return "magic" if data[0:2] != _PREFIX[:2] else "version"
    if id_bytes is not None and data[5:7] != id_bytes:
        return "robot_id"
    return None


def header_session_seq(data: bytes) -> tuple[int, int]:
    """(session id, sequence number) from a frame's header, unchecked (the caller checked
    its layout: :func:`layout_error`)."""
    return struct.unpack_from("<II", data, 7)


def decode_frame(data: bytes, key=None) -> Frame:
    """Decode and check one frame; raise :class:`ProtocolError` (with a drop reason).

    With a ``key`` (the one the frame must be signed with), unsigned frames are rejected
    (reason ``unsigned``). Sessions and freshness are the endpoints' business.
    """
    data = bytes(data)
    msg_type, signed, robot_id, session, seq, stamp, n = _check_structure(data)
    _verify(data, signed, n, _as_mac(key))
    return Frame(MsgType(msg_type), robot_id, session, seq, stamp,
                 data[HEADER_BYTES:HEADER_BYTES + n], signed)


# ----------------------------------------------------------------------------- freshness
class ReplayWindow:
    """Accept every sequence number once, within a window behind the highest seen.

    The anti-replay window of IPsec (RFC 4303 3.4.3): sequence numbers start
    at 1 in a session; a number above the highest is accepted (and the window
    slides); one up to ``size - 1`` below it is accepted once (a reordered
    frame); anything older, and every duplicate, is rejected.
    """

    def __init__(self, size: int = 64):
        self.size = size
        self.highest = 0
        self._bits = 0  # bit i: highest - i was accepted

    def check(self, seq: int) -> str | None:
        """None if ``seq`` would be accepted, else the drop reason (``duplicate``, ``stale``)."""
        if seq == 0:
            return "stale"
        if seq > self.highest:
            return None
        offset = self.highest - seq
        if offset >= self.size:
            return "stale"
        return "duplicate" if self._bits >> offset & 1 else None

    def accept(self, seq: int) -> None:
        """Record ``seq`` (after :meth:`check` said None)."""
        if seq > self.highest:
            shift = seq - self.highest
            self._bits = ((self._bits << shift) | 1) & ((1 << self.size) - 1) if shift < self.size \
                else 1
            self.highest = seq
        else:
            self._bits |= 1 << (self.highest - seq)


@dataclass
class LinkCounters:
    """Frames accepted and dropped, by reason."""

    accepted: int = 0
    dropped: dict = field(default_factory=dict)

    def drop(self, reason: str, count: int = 1) -> None:
        self.dropped[reason] = self.dropped.get(reason, 0) + count

    @property
    def dropped_total(self) -> int:
        return sum(self.dropped.values())


@dataclass
class _Session:
    id: int
    mac: _Mac | None
    window: ReplayWindow = field(default_factory=ReplayWindow)
    peer: object = None
    created_us: int = 0
    seq: int = 0  # our last sequence number in it


def _session_mac(key: bytes | None, host_nonce: bytes, robot_nonce: bytes, sid: int):
    return _Mac(session_key(key, host_nonce, robot_nonce, sid)) if key else None


class _TokenBucket:
    """``rate`` events a second, ``burst`` at once; the credit is kept in microseconds."""

    def __init__(self, rate: float, burst: int):
        self.cost = 1e6 / float(rate)
        self.cap = float(burst) * self.cost
        self.credit, self._at = self.cap, None

    def ready(self, now_us: int) -> bool:
        """Whether one event may happen now (the credit brought up to ``now_us`` first)."""
        if self._at is not None:
            elapsed = max(0.0, float(now_us - self._at))  # a clock that went back: 0
            self.credit = min(self.cap, self.credit + elapsed)
        self._at = now_us
        return self.credit >= self.cost

    def take(self) -> None:
        self.credit -= self.cost


#: The robot's clock in cookie epochs: microseconds >> 20 (1.05 s); a cookie of the current or
#: the previous epoch is valid, so it lives 1.05 to 2.1 s.
COOKIE_EPOCH_SHIFT = 20
_NO_COOKIE = bytes(COOKIE_BYTES)
_HELLO_LENGTH = struct.pack("<H", Hello.FORMAT.size)  # the header's payload length field


class _Endpoint:
    """What both ends share: the robot id, the key, counters, sending within a session."""

    def __init__(self, robot_id: int, key: bytes | None):
        if not 0 <= robot_id <= 0xFFFF:
            raise ValueError(f"robot id: {robot_id} is not in 0 .. 65535")
        if key is not None and not key:
            raise ValueError("key: empty; an empty key would turn signing off (give None for an "
                             "unsigned link)")
        if key is not None and len(key) < MIN_KEY_BYTES:
            raise ValueError(f"key: {len(key)} bytes; a key needs at least {MIN_KEY_BYTES} "
                             "(one recorded HELLO lets anyone test guesses offline): make one "
                             "with edubal key FILE")
        self.robot_id = robot_id
        self.key = key
        self._long_mac = _as_mac(self.key)
        self._id_bytes = struct.pack("<H", robot_id)
        self.counters = LinkCounters()
        self.session: _Session | None = None

    def _prefilter(self, data: bytes) -> str | None:
        """The cheapest rejections, before any parsing: size, magic and version, robot id."""
        return _layout_error(data, self._id_bytes)

    def _structure(self, data: bytes) -> tuple | None:
        """The header fields after the structural checks, or None (the drop counted)."""
        try:
            return _check_structure(data)
        except ProtocolError as err:
            self.counters.drop(err.reason)
            return None

    def _authentic(self, data: bytes, fields_: tuple, mac: _Mac | None) -> bool:
        """Whether the frame's tag checks out against ``mac`` (a failure counted)."""
        try:
            _verify(data, fields_[1], fields_[6], mac)
            return True
        except ProtocolError as err:
            self.counters.drop(err.reason)
            return False

    def frame(self, message, now_us: int) -> bytes:
        """``message`` as the next frame of the current session."""
        s = self.session
        if s is None:
            raise RuntimeError("no session: connect first")
        s.seq += 1
        if s.seq > 0xFFFFFFFF:
            raise RuntimeError("session sequence exhausted: open a new session")
        return encode_frame(message, self.robot_id, s.id, s.seq, now_us, s.mac)

    def _session_frame(self, data: bytes, s: _Session, fields_: tuple) -> Frame | None:
        msg_type, signed, robot_id, session, seq, stamp, n = fields_
        reason = s.window.check(seq)
        if reason is not None:
            self.counters.drop(reason)
            return None
        if not self._authentic(data, fields_, s.mac):
            return None
        s.window.accept(seq)
        self.counters.accepted += 1
        return Frame(MsgType(msg_type), robot_id, session, seq, stamp,
                     bytes(data[HEADER_BYTES:HEADER_BYTES + n]), signed)


class HostEndpoint(_Endpoint):
    """The host's end of the link: opens sessions, signs and checks frames.

    Parameters
    ----------
    robot_id : int
    key : bytes, optional
        The robot's long-term key; without one, frames are unsigned (no authenticity).
    robot_address : hashable, optional
        Frames from any other source are dropped (``source``).
    nonce : callable
        ``nonce(n) -> n random bytes`` (``os.urandom``).
    """

    def __init__(self, robot_id: int, key: bytes | None = None, robot_address=None,
                 nonce=os.urandom):
        super().__init__(robot_id, key)
        self.robot_address = robot_address
        self._nonce = nonce
        #: Nonces of the last HELLOs (a WELCOME may come back after the next HELLO left).
        self._host_nonces: deque[bytes] = deque(maxlen=3)
        self._cookied: set[bytes] = set()  # of those, the ones a COOKIE was answered for
        self.loop: int | None = None
        self.sessions_opened = 0
        #: Frames to send: the second HELLO of a handshake, with the robot's cookie.
        self.outbox: list[bytes] = []

    @property
    def connected(self) -> bool:
        return self.session is not None

    def hello(self, now_us: int) -> bytes:
        """A first HELLO (no cookie) with a fresh nonce; the robot answers with a COOKIE,
        :meth:`accept` then puts the second HELLO in :attr:`outbox`. COOKIEs and WELCOMEs to
        the last three HELLOs are accepted, once each.

        The current session, if any, stays usable until a WELCOME replaces it.
        """
        nonce = self._nonce(NONCE_BYTES)
        if len(self._host_nonces) == self._host_nonces.maxlen:
            self._cookied.discard(self._host_nonces[0])
        self._host_nonces.append(nonce)
        return encode_frame(Hello(nonce), self.robot_id, 0, 0, now_us, self._long_mac)

    def accept(self, data: bytes, source=None, now_us: int = 0) -> Frame | None:
        """The frame if it passes every rule, else None (the drop is counted).

        A valid WELCOME to one of the last HELLOs opens the new session (the caller then sends
        any frame of it, which makes the robot switch) and is returned as well.
        """
        reason = self._prefilter(data)
        if reason is None and self.robot_address is not None and source != self.robot_address:
            reason = "source"
        if reason is not None:
            self.counters.drop(reason)
            return None
        fields_ = self._structure(data)
        if fields_ is None:
            return None
        msg_type, signed, robot_id, session, seq, stamp, n = fields_
        if msg_type == MsgType.WELCOME:
            return self._welcome(data, fields_, now_us)
        if msg_type == MsgType.COOKIE:
            return self._cookie(data, fields_, now_us)
        s = self.session
        if s is None or session != s.id:
            self.counters.drop("session")
            return None
        return self._session_frame(data, s, fields_)

    def _cookie(self, data: bytes, fields_: tuple, now_us: int) -> None:
        """A COOKIE to an outstanding HELLO, not answered yet: the second HELLO, same nonce,
        with the cookie, into :attr:`outbox` (a replayed or late COOKIE: nothing)."""
        n = fields_[6]
        cookie = Cookie.unpack(bytes(data[HEADER_BYTES:HEADER_BYTES + n]))
        nonce = cookie.host_nonce
        if fields_[3] != 0 or nonce not in self._host_nonces or nonce in self._cookied:
            self.counters.drop("handshake")
            return None
        if not self._authentic(data, fields_, self._long_mac):
            return None
        self._cookied.add(nonce)
        self.outbox.append(encode_frame(Hello(nonce, cookie.cookie), self.robot_id, 0, 0,
                                        now_us, self._long_mac))
        self.counters.accepted += 1
        return None

    def _welcome(self, data: bytes, fields_: tuple, now_us: int) -> Frame | None:
        msg_type, signed, robot_id, session, seq, stamp, n = fields_
        welcome = Welcome.unpack(bytes(data[HEADER_BYTES:HEADER_BYTES + n]))
        # the cheap checks first: an outstanding HELLO with this nonce, a real session id
        if session == 0 or welcome.host_nonce not in self._host_nonces:
            self.counters.drop("handshake")  # a WELCOME to an older HELLO, or a replay
            return None
        if not self._authentic(data, fields_, self._long_mac):
            return None
        self._host_nonces.clear()  # one session per handshake
        self._cookied.clear()
        self.session = _Session(session, _session_mac(self.key, welcome.host_nonce,
                                                      welcome.robot_nonce, session),
                                peer=self.robot_address, created_us=now_us)
        self.loop = welcome.loop
        self.sessions_opened += 1
        self.counters.accepted += 1
        return Frame(MsgType.WELCOME, robot_id, session, seq, stamp,
                     bytes(data[HEADER_BYTES:HEADER_BYTES + n]), signed)


class RobotEndpoint(_Endpoint):
    """The robot's end of the link: answers HELLOs, runs one session, switches on proof.

    Parameters
    ----------
    robot_id : int
    key : bytes, optional
    loop : int
        :data:`LOOP_HOST` or :data:`LOOP_ROBOT`, announced in WELCOME.
    nonce : callable
        ``nonce(n) -> n random bytes`` (``os.urandom``; the robot's hardware RNG).
    hello_rate : float
        Sessions offered per second at most (a token bucket, burst ``hello_burst``), charged
        only by HELLOs with a valid cookie, a valid tag and a fresh nonce.

    A first HELLO (no cookie) with a valid tag is answered with a COOKIE and nothing is
    remembered of it. There is no budget for these answers here, so none that recorded HELLOs
    could use up, from whatever address they come: each costs two HMACs (its tag, the
    COOKIE's), bounded by the caller a tick (the emulator tag-checks at most
    ``RobotConfig.hello_checks_per_tick`` first HELLOs a tick and answers at most
    ``cookies_per_tick``, in random order, see :meth:`is_first_hello`; the C link reads 8
    datagrams a tick over its serial line). On a
    signed link the cookie is a MAC of the robot's clock alone (one a 1.05 s epoch, computed
    once): the second HELLO's tag proves who sent it, so a COOKIE that
    reached the host another way, or under an address the bridge renumbered, still opens the
    session. On an unsigned link it names the address and nonce as well.

    Attributes
    ----------
    switched : bool
        Whether the last :meth:`accept` made a new session the current one (the caller then
        forgets the old session's commands: its sequence numbers start again).
    """

    PENDING = 4  # sessions offered and not yet confirmed
    NONCES = 256  # host nonces remembered (a replayed HELLO gets no WELCOME)

    def __init__(self, robot_id: int, key: bytes | None = None, loop: int = LOOP_HOST,
                 nonce=os.urandom, hello_rate: float = 20.0, hello_burst: int = 5):
        super().__init__(robot_id, key)
        self.loop = loop
        self._nonce = nonce
        self._pending: deque[_Session] = deque(maxlen=self.PENDING)
        self._seen_nonces: deque[bytes] = deque(maxlen=self.NONCES)
        self._seen_set: set[bytes] = set()
        self._offers = _TokenBucket(hello_rate, hello_burst)
        # the cookie secret, drawn at boot: a restart makes every earlier cookie invalid
        self._cookie_mac = _Mac(nonce(32), COOKIE_BYTES)
        self._epoch_cookies: dict[int, bytes] = {}  # signed links: epoch -> cookie
        self.switched = False
        self._session_bytes: tuple[bytes, ...] = ()
        #: Frames to send as (bytes, destination): COOKIEs and WELCOMEs.
        self.outbox: list[tuple[bytes, object]] = []
        self.sessions_confirmed = 0
        self.cookies_sent = 0

    @property
    def peer(self):
        """The address of the current session's host (None before the first session)."""
        return self.session.peer if self.session else None

    def is_first_hello(self, data: bytes) -> bool:
        """Whether a datagram is laid out as a first HELLO to this robot (length, magic and
        version, robot id, type HELLO, session id 0, a HELLO's payload length, the cookie all
        zeros): what :meth:`accept` would tag-check and answer with a COOKIE. Byte
        comparisons only, so a caller can budget that work before doing any of it; anyone can
        lay bytes out so (no key needed): only the tag check in :meth:`accept` tells a key
        holder's HELLO (or a recording of one) from a forgery."""
        start = HEADER_BYTES + NONCE_BYTES
        return (self._prefilter(data) is None and data[3] == MsgType.HELLO
                and data[7:11] == b"\x00\x00\x00\x00"
                and data[HEADER_BYTES - 2:HEADER_BYTES] == _HELLO_LENGTH
                and data[start:start + COOKIE_BYTES] == _NO_COOKIE)

    def _refresh_ids(self) -> None:
        ids = [s.id for s in self._pending] + ([self.session.id] if self.session else [])
        self._session_bytes = tuple(struct.pack("<I", i) for i in ids)

    def accept(self, data: bytes, source=None, now_us: int = 0) -> Frame | None:
        """The frame if it passes every rule, else None (the drop is counted).

        A HELLO is answered (a COOKIE or a WELCOME in :attr:`outbox`) and not returned. The first valid
        frame of an offered session makes it the current one, with its source as the peer.
        """
        self.switched = False
        reason = self._prefilter(data)
        if reason is not None:
            self.counters.drop(reason)
            return None
        sid = data[7:11]
        if sid == b"\x00\x00\x00\x00":
            return self._hello(data, source, now_us)
        if sid not in self._session_bytes:
            self.counters.drop("session")  # another session's frame: a replay or a restart
            return None
        fields_ = self._structure(data)
        if fields_ is None:
            return None
        session = fields_[3]
        s = self.session
        if s is not None and session == s.id:
            if s.mac is None and source != s.peer:
                self.counters.drop("source")  # unsigned: the address is all there is
                return None
            return self._session_frame(data, s, fields_)
        for p in self._pending:
            if p.id == session:
                if p.mac is None and source != p.peer:
                    # unsigned: only the address that said HELLO may take the offer
                    self.counters.drop("source")
                    return None
                frame = self._session_frame(data, p, fields_)
                if frame is not None:  # proof of the key: switch to it
                    p.peer = source
                    self.session = p
                    self._pending.clear()
                    self._refresh_ids()
                    self.sessions_confirmed += 1
                    self.switched = True
                return frame
        self.counters.drop("session")
        return None

    def _hello(self, data: bytes, source, now_us: int) -> None:
        fields_ = self._structure(data)
        if fields_ is None:
            return None
        msg_type, signed, robot_id, session, seq, stamp, n = fields_
        if msg_type != MsgType.HELLO:
            self.counters.drop("session")
            return None
        hello = Hello.unpack(bytes(data[HEADER_BYTES:HEADER_BYTES + n]))
        host_nonce = hello.host_nonce
        if hello.cookie == _NO_COOKIE:
            return self._answer_with_cookie(data, fields_, host_nonce, source, now_us)
        if host_nonce in self._seen_set:  # a comparison: before any HMAC
            self.counters.drop("replay")
            return None
        epoch = now_us >> COOKIE_EPOCH_SHIFT
        if not any(hmac.compare_digest(hello.cookie, self._cookie_for(source, host_nonce, e))
                   for e in (epoch, epoch - 1)):
            self.counters.drop("cookie")  # expired, a restarted robot's (or another address's)
            return None
        if not self._authentic(data, fields_, self._long_mac):
            return None
        # remembered once its tag checks out, offered or not: a copy is a replay either way
        if len(self._seen_nonces) == self._seen_nonces.maxlen:
            self._seen_set.discard(self._seen_nonces[0])
        self._seen_nonces.append(host_nonce)
        self._seen_set.add(host_nonce)
        if not self._offers.ready(now_us):
            self.counters.drop("rate")
            return None
        self._offers.take()
        robot_nonce = self._nonce(NONCE_BYTES)
        sid = 0
        taken = {p.id for p in self._pending} | ({self.session.id} if self.session else set())
        while sid == 0 or sid in taken:
            sid = struct.unpack("<I", self._nonce(4))[0]
        self._pending.append(_Session(sid, _session_mac(self.key, host_nonce, robot_nonce, sid),
                                      peer=source, created_us=now_us))
        self._refresh_ids()
        self.outbox.append((encode_frame(Welcome(host_nonce, robot_nonce, self.loop),
                                         self.robot_id, sid, 0, now_us, self._long_mac), source))
        self.counters.accepted += 1
        return None

    def _cookie_for(self, source, host_nonce: bytes, epoch: int) -> bytes:
        epoch_bytes = struct.pack("<I", epoch & 0xFFFFFFFF)
        if self._long_mac is None:  # unsigned: the address and nonce are all there is
            return self._cookie_mac.tag(b"edubal-v3 cookie" + repr(source).encode()
                                        + host_nonce + epoch_bytes)
        cookie = self._epoch_cookies.get(epoch)
        if cookie is None:  # once an epoch (the current and the previous one kept)
            cookie = self._cookie_mac.tag(b"edubal-v3 cookie" + epoch_bytes)
            self._epoch_cookies = {e: c for e, c in self._epoch_cookies.items()
                                   if e >= epoch - 1}
            self._epoch_cookies[epoch] = cookie
        return cookie

    def _answer_with_cookie(self, data: bytes, fields_: tuple, host_nonce: bytes, source,
                            now_us: int) -> None:
        """A COOKIE for an authentic HELLO without one (nothing remembered, nothing charged)."""
        if not self._authentic(data, fields_, self._long_mac):
            return None
        cookie = self._cookie_for(source, host_nonce, now_us >> COOKIE_EPOCH_SHIFT)
        self.outbox.append((encode_frame(Cookie(host_nonce, cookie), self.robot_id, 0, 0, now_us,
                                         self._long_mac), source))
        self.cookies_sent += 1  # answered, not accepted: nothing of it is kept
        return None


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
