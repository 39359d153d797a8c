"""The C firmware's robot side of the link in the emulator, behind an emulated ESP8266 bridge.

With ``firmware.code`` c the emulated robot runs the C firmware's link (``firmware/
edubal_link.c``: protocol v3 by ``edubal_protocol.h``, sessions, arming, setpoints, the
parameter table, the command watchdog, STATE telemetry) inside its 1 kHz tick, over the serial
bytes of its HAL. This module is the bridge between that serial line and UDP, as the ESP8266
is on a real EduBal: each datagram becomes one COBS frame ``{tag | datagram}`` on the line, the
tag being the bridge's number for the sender's address (a table of :data:`BRIDGE_PEERS`, the
least recently heard forgotten first, never the robot's current host nor a tag with datagrams
waiting or one just forwarded, whose answer is on its way); the robot's frames go back to the
address of their tag. The line is modelled: ``baud`` / 10 bytes a second each
way (921600 baud: about 92 bytes a millisecond, less than one STATE frame), the bridge's
buffer toward the robot (:data:`BRIDGE_BUFFER` bytes, at most :data:`PEER_BUFFER` of them
for one tag; a datagram that does not fit, or is longer than a frame, is dropped whole) and
the robot's transmit ring (:data:`TRANSMIT_RING` bytes: the C link skips a STATE when the line
is busy). The bridge queues each tag's datagrams apart and moves whole frames onto the line:
every other frame the current host's while it has any (its queue has its own room besides the
shared buffer), the rest from the other tags in turn (round robin); when the shared buffer is
full, the newest frames of the tag holding the most make way, so a flood from a few addresses
fills only its own queues; a new host's HELLOs wait behind at most one frame of each other
address. A datagram equal to one of the last :data:`RECENT_FRAMES` it took in (the same 64-bit
hash of the whole datagram: not a CRC, whose value over a frame ending in its own CRC is a
constant) is dropped before it gets a tag: replayed recordings, from however many addresses,
neither renumber the table nor take the line (protocol frames are never equal: each has its own
sequence number, stamp or nonce). Before that, it drops what the robot would refuse for its
layout, its session or its age alone, from what the robot's own frames say in the clear
(:meth:`Bridge.learn`): a datagram too short or too long for a frame or with another magic,
version or robot id; one of a session that is neither the robot's current one nor one it
offered lately (a WELCOME's); one of the current session :data:`REPLAY_WINDOW` or more
sequence numbers behind what the robot's telemetry acknowledges. So recordings of older
sessions, and of the current one beyond the robot's replay window, however many and from
whichever address (the current host's own included), take neither a tag nor the line. What
it cannot do is tell fresh-looking datagrams (first HELLOs, which hold no session yet, and
forgeries of the current session's newest sequence numbers) from real traffic: a flood of
distinct ones from many forged addresses, beyond the line's ~1200 frames a second, keeps its
tags busy and shares the line out, so a new host waits for the flood's end; the current host
keeps every other frame.

:class:`CRobotLink` has the attributes of :class:`~.emulator.RobotLink` that the emulator, the
CLI and the tests read (armed, host, setpoint, counters, ...), read from the C link's state.
"""

from __future__ import annotations

import ctypes
import hashlib
import math
import os
import struct
from collections import deque

import numpy as np

from . import protocol as P
from .impairment import ImpairedQueue

__all__ = ["CRobotLink", "Bridge", "BRIDGE_PEERS", "BRIDGE_BUFFER", "PEER_BUFFER",
           "RECENT_FRAMES", "REPLAY_WINDOW", "OFFERS_REMEMBERED", "ROBOT_OFFERS", "DROP_REASONS"]

#: Addresses the bridge keeps a tag for, and how long a tag whose datagram went onto the line
#: is kept for the robot's answer [s].
BRIDGE_PEERS, REPLY_WINDOW = 64, 0.05
#: The bridge's buffer toward the robot, the most of it one tag's datagrams may hold, and the
#: robot's transmit ring [bytes].
BRIDGE_BUFFER, PEER_BUFFER, TRANSMIT_RING = 8192, 2048, 512
#: Datagrams the bridge remembers (by a 64-bit hash) to drop repeats.
RECENT_FRAMES = 2048
#: Sequence numbers behind the newest the robot's replay window still takes (the protocol's
#: window, ``edubal_window_check`` in edubal_protocol.h: an offset of 64 or more is stale).
REPLAY_WINDOW = P.ReplayWindow().size
#: Session ids of the robot's last WELCOMEs the bridge remembers (the robot holds
#: ``EDUBAL_PENDING``, 4, offers at a time).
OFFERS_REMEMBERED = 16
#: The offers the robot holds at a time (``EDUBAL_PENDING`` in edubal_protocol.h).
ROBOT_OFFERS = 4
#: The longest frame of the protocol [bytes]: header, payload, tag, CRC.
MAX_FRAME = P.HEADER_BYTES + P.MAX_PAYLOAD + P.SIGNATURE_BYTES + 4
#: The C link's drop reasons by index (-enum edubal_error; 0: a broken bridge frame).
DROP_REASONS = ("bridge", "length", "magic", "crc", "version", "flags", "unsigned", "signature",
                "type", "payload", "capacity", "robot_id", "session", "duplicate", "stale",
                "rate", "replay", "source", "cookie")
_INTS = 15


class Bridge:
    """The ESP8266's table of peers: address <-> tag, at most :data:`BRIDGE_PEERS`, the least
    recently heard forgotten first, never the ``protect`` tag (the robot's current host), a
    tag with datagrams waiting (``busy``) or one whose datagram went onto the line within
    :data:`REPLY_WINDOW` (its answer would be lost): with all of them so, a new address's
    datagram is dropped. And the identities of the last :data:`RECENT_FRAMES` datagrams it took
    in."""

    def __init__(self):
        self._tags: dict = {}
        self._addresses: dict = {}
        self._forwarded: dict = {}  # tag -> when its last datagram went onto the line
        self._next = 1
        self._full_at: float | None = None  # when the table was last found all busy
        self._recent: deque = deque()
        self._recent_set: set = set()
        # what the robot's own frames said: its id, its current session and the newest
        # sequence number of it acknowledged, the sessions it offered lately
        self._robot_id: int | None = None
        self._session: int | None = None
        self._acknowledged = 0
        self._offers: deque = deque(maxlen=OFFERS_REMEMBERED)
        # whether every offer the robot may still hold was made since the bridge started: it
        # holds its last ROBOT_OFFERS and forgets them all when one is confirmed, so after a
        # confirmation seen here, or ROBOT_OFFERS WELCOMEs, an unknown session is none of its
        # (before that, after a bridge restart, an offer made earlier may still be pending)
        self._offers_known = False
        self._welcomes = 0

    def learn(self, frame: bytes) -> None:
        """Read one of the robot's own frames (in the clear; the bridge holds no key): a WELCOME
        offers its session; any other frame of a session says it is the robot's current one
        (and the offers before its WELCOME are gone: the robot drops its pending offers when
        one is confirmed); a STATE or TELEMETRY frame's last field is the newest host sequence
        number of it the robot applied (``ack_seq``)."""
        try:
            f = P.decode_frame(frame)
        except P.ProtocolError:
            return
        self._robot_id = f.robot_id
        if f.type == P.MsgType.WELCOME:
            self._offers.append(f.session)
            self._welcomes += 1
            self._offers_known = self._offers_known or self._welcomes >= ROBOT_OFFERS
            return
        if f.session == 0:
            return  # a COOKIE: no session yet
        if f.session != self._session:
            self._session, self._acknowledged = f.session, 0
            # the robot forgets its other offers when one becomes its session: those made
            # before this one's WELCOME are gone for sure (later ones may be newer than it)
            if f.session in self._offers:
                while self._offers.popleft() != f.session:
                    pass
                self._offers_known = True
        if f.type in (P.MsgType.STATE, P.MsgType.TELEMETRY) and len(f.payload) >= 4:
            (ack,) = struct.unpack_from("<I", f.payload, len(f.payload) - 4)
            self._acknowledged = max(self._acknowledged, ack)

    def refused(self, datagram: bytes) -> str | None:
        """Why the robot would refuse ``datagram`` whatever its tag says, or None: ``malformed``
        (its length, magic or version; or another robot's id, for a frame of a session),
        ``stale`` (a session the robot neither runs nor offered lately, or one
        :data:`REPLAY_WINDOW` or more sequence numbers behind the newest SETPOINT or ARM it
        acknowledged in its current session). A first HELLO (session 0) always passes, for any
        robot id (a robot given another id teaches the bridge by its answers); before the
        bridge has heard the robot's current session every session passes, and until it knows
        the robot's offers (:meth:`learn`) an unknown session does."""
        if P.layout_error(datagram) is not None:
            return "malformed"
        session, seq = P.header_session_seq(datagram)
        if session == 0 or self._session is None:
            return None
        if P.layout_error(datagram, self._robot_id) is not None:
            return "malformed"
        if session == self._session:
            return "stale" if seq == 0 or self._acknowledged - seq >= REPLAY_WINDOW else None
        return None if session in self._offers or not self._offers_known else "stale"

    def forwarded(self, tag: int, now: float) -> None:
        self._forwarded[tag] = now

    def repeated(self, datagram: bytes) -> bool:
        """Whether ``datagram`` equals one of the last taken in (by a 64-bit hash of all of
        it: BLAKE2b here, any 64-bit hash such as FNV-1a on the ESP8266); if not, it is
        remembered."""
        identity = hashlib.blake2b(datagram, digest_size=8).digest()
        if identity in self._recent_set:
            return True
        if len(self._recent) >= RECENT_FRAMES:
            self._recent_set.discard(self._recent.popleft())
        self._recent.append(identity)
        self._recent_set.add(identity)
        return False

    def tag(self, address, protect: int = 0, now: float = 0.0, busy=()) -> int | None:
        """The address's tag (a new one if it has none), or None: the table is full of tags
        that may not be forgotten now."""
        if address in self._tags:
            tag = self._tags.pop(address)  # heard again: the most recent now
            self._tags[address] = tag
            return tag
        if len(self._tags) >= BRIDGE_PEERS:
            if self._full_at == now:
                return None  # found all busy in this tick already
            for _ in range(len(self._tags)):
                oldest, t = next(iter(self._tags.items()))
                if (t != protect and t not in busy
                        and now - self._forwarded.get(t, -math.inf) > REPLY_WINDOW):
                    del self._addresses[self._tags.pop(oldest)]
                    self._forwarded.pop(t, None)
                    break
                self._tags[oldest] = self._tags.pop(oldest)  # busy: looked at again last
            else:
                self._full_at = now
                return None
        tag = self._next
        self._next = self._next % 0xFFFFFFFF + 1
        self._tags[address] = tag
        self._addresses[tag] = address
        return tag

    def address(self, tag: int):
        return self._addresses.get(tag)

    def to_serial(self, datagram: bytes, address, protect: int = 0, now: float = 0.0,
                  busy=()) -> tuple[int | None, bytes]:
        """(tag, the datagram as one COBS frame ``{tag | datagram}`` with its 0), or (None,
        b"") when the address gets no tag now."""
        tag = self.tag(address, protect, now, busy)
        if tag is None:
            return None, b""
        return tag, P.cobs_encode(struct.pack("<I", tag) + datagram) + b"\x00"


class _Endpoint:
    """What the emulator's summary reads of the protocol endpoint."""

    def __init__(self, link):
        self._link = link

    @property
    def sessions_confirmed(self) -> int:
        return self._link._ints[5]

    @property
    def peer(self):
        return self._link.host

    @property
    def counters(self):
        return self._link.counters


class CRobotLink:
    """The C link of ``firmware`` (a :class:`~edubal_drake.systems.c_firmware.CFirmware`).

    Parameters as :class:`~.emulator.RobotLink`: ``config`` (robot id, key, command timeout,
    telemetry period, voltage limit, impairments, frames per tick) and the ``transport``.
    """

    def __init__(self, config, transport, firmware, nonce=None, baud: int = 921600):
        self.config = config
        self.transport = transport
        self.mode = P.LOOP_ROBOT
        self._firmware = firmware
        self._lib = firmware.library.lib
        self._app = firmware._app
        self._buffer = ctypes.create_string_buffer(self._lib.edubal_sil_link_bytes())
        key = config.key or b""
        result = self._lib.edubal_sil_link_attach(
            self._app, self._buffer, config.robot_id, key, len(key),
            float(config.command_timeout_ms), float(config.telemetry_period_us),
            float(config.voltage_limit))
        if result != 0:
            raise ValueError({-1: f"key: the C firmware holds keys of at most 64 bytes, got "
                                  f"{len(key)}",
                              -3: f"key: {len(key)} bytes; a key needs at least 16"}.get(
                result, "the C firmware's link refused its parameters (command timeout "
                        "5..1000 ms, telemetry 1000..100000 us, voltage limit 0..12 V)"))
        self._random = nonce or os.urandom
        rng = np.random.default_rng(config.seed)
        self.inbound = ImpairedQueue(config.impairments, rng)
        self.outbound = ImpairedQueue(config.impairments, rng)
        self.bridge = Bridge()
        self._ints = (ctypes.c_uint32 * (_INTS + len(DROP_REASONS)))()
        self._setpoint = np.zeros(4)
        self._params = np.zeros(3)
        self._started: float | None = None
        self._pending: bytes = b""
        self._queues: dict[int, deque] = {}  # the bridge's buffer toward the robot, by tag
        self._queued: dict[int, int] = {}  # bytes in each tag's queue
        self._queued_total = 0  # and in the shared buffer (all but the current host's room)
        self._host_next = True  # the current host's turn on the line comes next
        self._to_robot = bytearray()  # the frames moving onto the line now
        self._pulled = ctypes.create_string_buffer(4096)
        self._bytes_per_tick = baud / 10.0 / 1000.0  # 8N1: ten bits a byte; one tick a ms
        self._line_credit = [0.0, 0.0]  # bytes each way the line may still move
        self.bridge_drops = 0  # datagrams the bridge dropped (too long, or its buffer full)
        self.bridge_repeats = 0  # datagrams it dropped as repeats of one it took in
        self.bridge_refused = {"malformed": 0, "stale": 0}  # what the robot would refuse
        #: Whether the bridge drops repeats and what the robot would refuse
        #: (:meth:`Bridge.repeated`, :meth:`Bridge.refused`); off only to hold its verdicts
        #: against the robot's own (tests).
        self.bridge_filters = True
        self._lib.edubal_sil_serial_capacity(self._app, -1, TRANSMIT_RING)
        self.endpoint = _Endpoint(self)
        #: A list to record every tick's link inputs into (processor in the loop replays
        #: them): (time_us, motor current, work_us, work_max_us, transmit room at the tick's
        #: start, serial bytes in, random bytes).
        self.recording: list | None = None
        self.timeouts = 0  # the firmware on board: no motor timeout, the references go to zero
        self._refresh()

    # ------------------------------------------------------------------ the C link's state
    def _refresh(self) -> None:
        self._lib.edubal_sil_link_state(self._app, self._ints, self._setpoint, self._params)

    armed = property(lambda self: bool(self._ints[0]))
    ever_armed = property(lambda self: bool(self._ints[1]))
    timed_out = property(lambda self: bool(self._ints[2]))
    host_lost = property(lambda self: bool(self._ints[3]))
    param_writes = property(lambda self: int(self._ints[6]))
    host_losses = property(lambda self: int(self._ints[7]))
    setpoints = property(lambda self: int(self._ints[8]))

    @property
    def setpoint(self) -> np.ndarray:
        return self._setpoint.copy()

    @property
    def link_parameters(self) -> dict:
        """{id: value} of the link parameters in force (1 timeout, 2 telemetry, 3 voltage)."""
        return {1: float(self._params[0]), 2: float(self._params[1]), 3: float(self._params[2])}

    @property
    def host(self):
        return self.bridge.address(self._ints[11]) if self._ints[10] else None

    @property
    def counters(self) -> P.LinkCounters:
        dropped = {name: int(self._ints[_INTS + i]) for i, name in enumerate(DROP_REASONS)
                   if self._ints[_INTS + i]}
        if self._ints[12] or self.bridge_drops:
            dropped["bridge_overflow"] = int(self._ints[12]) + self.bridge_drops
        if self.bridge_repeats:
            dropped["bridge_repeat"] = self.bridge_repeats
        for reason, count in self.bridge_refused.items():
            if count:
                dropped["bridge_" + reason] = count
        return P.LinkCounters(int(self._ints[4]), dropped)

    @property
    def frames_not_sent(self) -> int:
        """The robot's frames skipped or dropped because the serial line was busy."""
        return int(self._ints[13])

    @property
    def firmware_writes(self) -> int:
        return int(self._ints[14])

    def status(self) -> int:
        return ((P.STATUS_ARMED if self.armed else 0)
                | (P.STATUS_COMMAND_TIMEOUT if self.timed_out else 0)
                | (P.STATUS_HOST_LOST if self.host_lost else 0))

    # ------------------------------------------------------------------ the bridge
    def _time_us(self, now: float) -> int:
        if self._started is None:
            self._started = now
        return int((now - self._started) * 1e6) & 0xFFFFFFFF

    def before_tick(self, now: float, current=(0.0, 0.0), work_us: int = 0,
                    work_max_us: int = 0) -> None:
        """The datagrams that arrived into the bridge's buffer, as much of it onto the serial
        line as the line carries in a tick; the clock, the readings the link reports, fresh
        randomness."""
        for data, source in self.transport.receive(self.config.frames_per_tick):
            self.inbound.push(data, source, now)
        protect = self._ints[11] if self._ints[10] else 0
        for data, source in self.inbound.due(now):
            reason = self.bridge.refused(data) if self.bridge_filters else None
            if reason is not None:
                self.bridge_refused[reason] += 1
                continue
            if self.bridge_filters and self.bridge.repeated(data):
                self.bridge_repeats += 1
                continue
            tag, coded = self.bridge.to_serial(data, source, protect, now, self._queued)
            if tag is None:
                self.bridge_drops += 1  # no tag free for a new address
                continue
            held = self._queued.get(tag, 0)
            shared = tag != protect  # the current host's queue has its own room
            if len(data) > MAX_FRAME or held + len(coded) > PEER_BUFFER or (
                    shared and not self._make_room(held + len(coded), len(coded), protect)):
                self.bridge_drops += 1  # whole datagrams only
                continue
            self._queues.setdefault(tag, deque()).append((coded, shared))
            self._queued[tag] = held + len(coded)
            self._queued_total += len(coded) if shared else 0
        credit = self._line_credit[0] = min(self._line_credit[0] + self._bytes_per_tick,
                                            2 * self._bytes_per_tick)
        while len(self._to_robot) < credit and self._queues:
            # whole frames, the tags in turn; the current host's every other frame at least
            other = next((t for t in self._queues if t != protect), None)
            host_turn = protect in self._queues and (self._host_next or other is None)
            tag = protect if host_turn else other
            self._host_next = not host_turn
            queue = self._queues.pop(tag)
            coded, counted = queue.popleft()
            self._queued[tag] -= len(coded)
            self._queued_total -= len(coded) if counted else 0
            if queue:
                self._queues[tag] = queue  # to the back of the turn
            else:
                del self._queued[tag]
            self.bridge.forwarded(tag, now)
            self._to_robot += coded
        n = min(int(credit), len(self._to_robot),
                self._lib.edubal_sil_serial_rx_room(self._app))
        line = bytes(self._to_robot[:n])
        if n and self._lib.edubal_sil_serial_push(self._app, line, n) == n:
            del self._to_robot[:n]
            self._line_credit[0] -= n
        else:
            line = b""
        random = self._random(256)  # five handshakes a tick at most (the rate limit's burst)
        time_us = self._time_us(now)
        room = self._lib.edubal_sil_serial_capacity(self._app, -1, -1)
        self._lib.edubal_sil_link_inputs(self._app, time_us,
                                         np.ascontiguousarray(current, dtype=float),
                                         int(work_us), int(work_max_us), random, len(random))
        if self.recording is not None:
            self.recording.append((time_us, tuple(current), int(work_us), int(work_max_us),
                                   room, line, random))

    def _make_room(self, would_hold: int, size: int, protect: int) -> bool:
        """Room in the shared buffer for ``size`` bytes of a tag that would then hold
        ``would_hold``: when it is full, the newest frames of the tag holding the most go
        first if it holds more than that (so a few floods cannot fill it against every other
        address); False when there is none."""
        while self._queued_total + size > BRIDGE_BUFFER:
            longest = max((t for t in self._queued if t != protect),
                          key=self._queued.__getitem__, default=None)
            if longest is None or self._queued[longest] <= would_hold:
                return False
            queue = self._queues[longest]
            coded, counted = queue.pop()
            self._queued[longest] -= len(coded)
            self._queued_total -= len(coded) if counted else 0
            self.bridge_drops += 1
            if not queue:
                del self._queues[longest], self._queued[longest]
        return True

    def after_tick(self, now: float) -> None:
        """As many of the robot's serial bytes as the line carries in a tick, back into
        datagrams, each to its tag's address."""
        credit = self._line_credit[1] = min(self._line_credit[1] + self._bytes_per_tick,
                                            2 * self._bytes_per_tick)
        out = self._pulled  # allocated once: this runs every tick
        n = self._lib.edubal_sil_serial_pull(self._app, out, min(int(credit), len(out)))
        self._line_credit[1] -= n
        data = self._pending + out.raw[:n]
        *frames, self._pending = data.split(b"\x00")
        for coded in frames:
            if not coded:
                continue
            try:
                plain = P.cobs_decode(coded)
            except ValueError:
                continue
            address = self.bridge.address(struct.unpack_from("<I", plain)[0])
            self.bridge.learn(plain[4:])
            if address is not None:
                self.outbound.push(plain[4:], address, now)
        self._refresh()

    def poll(self, now: float, root_context=None) -> int:
        """The link alone (before the first host: no control tick); returns frames accepted."""
        before = self._ints[4]
        self.before_tick(now)
        self._lib.edubal_sil_link_poll(self._app)
        self.after_tick(now)
        return int(self._ints[4] - before)

    def flush(self, now: float) -> None:
        for data, dest in self.outbound.due(now):
            if dest is not None:
                self.transport.send(data, dest)
