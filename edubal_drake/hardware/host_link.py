"""The host's end of the link, shared by both host systems: session, sending, link statistics.

:class:`HostLink` opens a session (HELLO, COOKIE, HELLO with the cookie, WELCOME,
then the first frame of the session, docs/protocol.md), re-opens one when the robot has been silent
(a robot restart ends its session: its old frames and ours are then dropped
as another session's), signs and sends frames, and keeps the statistics the
``link_stats`` outputs report: frames accepted and dropped, loss from the
robot's sequence numbers (reordered frames inside the window are not lost),
round-trip times from heartbeat echoes and command acknowledgements,
telemetry rate and jitter. Parameter replies (PARAM_VALUE) are kept by the
sequence number of their request.

It is a plain object (link state is not simulation state), used by
:class:`~edubal_drake.hardware.interface.HardwareInterface` (firmware on the
host) and :class:`~edubal_drake.hardware.remote_firmware.RemoteFirmware`
(firmware on the robot).
"""

from __future__ import annotations

import math
import time
from collections import deque

import numpy as np

from . import protocol as P

__all__ = ["HostLink", "LINK_STATS_NAMES", "RobotNotAnswering", "WrongLoopMode"]

#: ``link_stats`` outputs.
LINK_STATS_NAMES = ("telemetry_accepted", "frames_dropped", "telemetry_loss", "rtt_median_ms",
                    "rtt_p95_ms", "jitter_ms", "telemetry_rate_hz", "commands_sent")


class RobotNotAnswering(RuntimeError):
    """No session or no telemetry within the connect timeout."""


class WrongLoopMode(RuntimeError):
    """The robot runs its loop elsewhere than this host expects."""


class HostLink:
    """See the module docstring.

    Parameters
    ----------
    transport
        A non-blocking transport; its ``peer`` is the robot.
    robot_id : int
    key : bytes, optional
    loop : int
        The loop mode this host needs (:data:`~.protocol.LOOP_HOST` or ``LOOP_ROBOT``).
    telemetry_type : MsgType
        The robot's periodic message in that mode.
    clock : callable
    hello_period : float
        HELLOs are repeated at most this often while reconnecting [s].
    nonce : callable(n) -> bytes, optional
        The HELLO nonces' source (default ``os.urandom``; a seeded one for reproducible
        recordings only: a repeated nonce is refused by the robot).
    """

    def __init__(self, transport, robot_id: int, key: bytes | None, loop: int,
                 telemetry_type: P.MsgType, clock=time.monotonic, hello_period: float = 0.1,
                 nonce=None):
        self.transport = transport
        self.endpoint = P.HostEndpoint(robot_id, key, getattr(transport, "peer", None),
                                       **({"nonce": nonce} if nonce is not None else {}))
        self.loop = loop
        self.telemetry_type = telemetry_type
        self._clock = clock
        self.hello_period = hello_period
        self._last_hello = -math.inf
        self._sent: dict[int, float] = {}
        self._rtt: deque = deque(maxlen=2000)
        self._arrivals: deque = deque(maxlen=2000)
        self._first_seq: int | None = None
        self._frames = 0
        self.telemetry_accepted = 0
        self.last_telemetry_time: float | None = None
        self.commands_sent = 0
        self.param_replies: dict[int, P.ParamValue] = {}
        self.reconnects = 0
        self._taken: tuple = (None, 0)  # (session id, sequence number) of the newest taken

    @property
    def connected(self) -> bool:
        return self.endpoint.connected

    # ------------------------------------------------------------------ sending
    def send(self, message, now: float) -> int:
        """Send ``message`` in the session; returns its sequence number (0 without a session)."""
        if not self.endpoint.connected:
            return 0
        self.transport.send(self.endpoint.frame(message, int(now * 1e6)))
        return self.endpoint.session.seq

    def send_command(self, message, now: float) -> int:
        """A MOTOR_COMMAND or SETPOINT, remembered for the round trip of its acknowledgement."""
        seq = self.send(message, now)
        if seq:
            self._sent[seq] = now
            if len(self._sent) > 4000:
                for key in list(self._sent)[:2000]:
                    del self._sent[key]
            self.commands_sent += 1
        return seq

    def hello(self, now: float, force: bool = False) -> None:
        """Offer a new session (at most every ``hello_period`` unless ``force``)."""
        if force or now - self._last_hello >= self.hello_period:
            self.transport.send(self.endpoint.hello(int(now * 1e6)))
            self._last_hello = now

    # ------------------------------------------------------------------ receiving
    def receive(self, now: float) -> list:
        """The accepted frames that arrived (telemetry and the rest, in arrival order)."""
        out = []
        for data, source in self.transport.receive():
            frame = self.endpoint.accept(data, source, int(now * 1e6))
            for hello in self.endpoint.outbox:  # the robot's cookie: the second HELLO
                self.transport.send(hello)
            self.endpoint.outbox.clear()
            if frame is None:
                continue
            if frame.type == P.MsgType.WELCOME:
                if self.endpoint.loop != self.loop:
                    raise WrongLoopMode(
                        "the robot runs its firmware " + ("on board: use --loop robot"
                                                          if self.endpoint.loop == P.LOOP_ROBOT
                                                          else "on the host: use --loop host"))
                self._new_session(now)
                continue
            self._count(frame.seq)
            if frame.type == self.telemetry_type:
                self.telemetry_accepted += 1
                self.last_telemetry_time = now
                self._arrivals.append(now)
            elif frame.type == P.MsgType.PARAM_VALUE:
                msg = frame.message()
                self.param_replies[msg.request_seq] = msg
            elif frame.type == P.MsgType.HEARTBEAT:
                sent = frame.message().time_us * 1e-6
                if 0 <= now - sent < 10.0:
                    self._rtt.append(now - sent)
            out.append(frame)
        return out

    def newest(self, frames: list, kind: P.MsgType):
        """The newest frame of ``kind`` among ``frames`` if it is newer than every frame of it
        taken before in this session, else None; it is then the one taken (telemetry in
        sequence order across ticks: a late old frame never overrides a newer one)."""
        session = self.endpoint.session.id if self.endpoint.session is not None else None
        taken_session, taken_seq = self._taken
        floor = taken_seq if taken_session == session else 0
        best = None
        for frame in frames:
            if frame.type == kind and frame.seq > floor and (best is None or frame.seq > best.seq):
                best = frame
        if best is not None:
            self._taken = (session, best.seq)
        return best

    def acknowledged(self, ack_seq: int, now: float) -> None:
        """A telemetry frame acknowledged our command ``ack_seq``: one round-trip sample."""
        sent = self._sent.pop(ack_seq, None)
        if sent is not None:
            self._rtt.append(now - sent)

    def _new_session(self, now: float) -> None:
        # The first frame of the session makes the robot switch to it.
        self.send(P.Heartbeat(int(now * 1e6)), now)
        self._first_seq = None
        self._frames = 0
        self._sent.clear()
        self._rtt.clear()
        self._arrivals.clear()
        if self.endpoint.sessions_opened > 1:
            self.reconnects += 1

    def _count(self, seq: int) -> None:
        if self._first_seq is None or seq < self._first_seq:
            self._first_seq = seq
        self._frames += 1

    def connect(self, timeout: float, sleep=time.sleep):
        """Open a session and wait for the first telemetry (HELLO repeated every 0.1 s).

        Returns that telemetry frame; :class:`RobotNotAnswering` after ``timeout`` seconds.
        """
        deadline = self._clock() + timeout
        last_confirm = -math.inf
        while self._clock() < deadline:
            now = self._clock()
            if not self.connected:
                self.hello(now)
            elif now - last_confirm >= 0.01:
                # any frame of the session makes the robot switch to it: repeat, one may be lost
                self.send(P.Heartbeat(int(now * 1e6)), now)
                last_confirm = now
            for frame in self.receive(now):
                if frame.type == self.telemetry_type:
                    return frame
            sleep(0.0002)
        if self.endpoint.sessions_opened:
            why = "a session opened but no telemetry came"
        elif self.endpoint.counters.dropped:
            why = f"frames came but were dropped ({self.endpoint.counters.dropped})"
        else:
            why = "nothing came back"
        raise RobotNotAnswering(f"no telemetry from the robot within {timeout:g} s ({why}): is it "
                                "on, and the address, robot id and key right?")

    def disarm(self, timeout: float = 0.2, sleep=time.sleep) -> bool:
        """Send ARM(0) every 20 ms until the robot confirms it (at most ``timeout`` s): one
        lost frame must not leave the motors on. Confirmed only by telemetry that reports the
        robot disarmed and acknowledges one of these ARM(0)s (its ack_seq, the newest command
        or ARM the robot applied, at least the first ARM(0)'s sequence number): a disarmed
        frame sent before the ARM(0) arrived, or an on-path attacker dropping them, does not
        count. Returns whether it was confirmed."""
        deadline = self._clock() + timeout
        last, first = -math.inf, None
        while self._clock() < deadline:
            now = self._clock()
            if now - last >= 0.02:
                seq = self.send(P.Arm(0), now)
                first = first or seq or None
                last = now
            for frame in self.receive(now):
                if frame.type != self.telemetry_type or first is None:
                    continue
                msg = frame.message()
                if not msg.status & P.STATUS_ARMED and msg.ack_seq >= first:
                    return True
            sleep(0.0005)
        return False

    def request_parameter(self, pid: int, value: float | None, timeout: float = 1.0,
                          tries: int = 3, sleep=time.sleep) -> P.ParamValue | None:
        """Set (``value``) or read a robot parameter and wait for its answer (outside the
        simulation: before a run). Retries on loss; None when nothing came back."""
        for _ in range(tries):
            now = self._clock()
            message = P.ParamGet(pid) if value is None else P.ParamSet(pid, value)
            seq = self.send(message, now)
            deadline = now + timeout / tries
            while self._clock() < deadline:
                self.receive(self._clock())
                if seq in self.param_replies:
                    return self.param_replies.pop(seq)
                sleep(0.0005)
        return None

    # ------------------------------------------------------------------ statistics
    def stats(self) -> np.ndarray:
        """The ``link_stats`` vector (:data:`LINK_STATS_NAMES`)."""
        loss = 0.0
        if self._first_seq is not None and self.endpoint.session is not None:
            expected = self.endpoint.session.window.highest - self._first_seq + 1
            loss = max(0.0, 1.0 - self._frames / max(expected, 1))
        rtt = np.array(self._rtt) * 1e3
        arrivals = np.array(self._arrivals)
        jitter, rate = 0.0, 0.0
        if arrivals.size > 2:
            gaps = np.diff(arrivals)
            jitter = float(np.mean(np.abs(gaps - np.median(gaps)))) * 1e3
            rate = (arrivals.size - 1) / max(arrivals[-1] - arrivals[0], 1e-9)
        return np.array([self.telemetry_accepted, self.endpoint.counters.dropped_total, loss,
                         float(np.median(rtt)) if rtt.size else math.nan,
                         float(np.percentile(rtt, 95)) if rtt.size else math.nan,
                         jitter, rate, self.commands_sent])
