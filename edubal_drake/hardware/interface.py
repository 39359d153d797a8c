"""``HardwareInterface``: the station's ports, backed by a real (or emulated) EduBal over a link.

The firmware diagram connects to it exactly as to the simulated station
(:mod:`edubal_drake.station`): the same input (``motor_voltage``) and the
same outputs. Outputs the hardware cannot measure are NaN (``true_state``,
``state_of_charge``). Two outputs are added: ``status`` (the link's
:data:`LINK_STATUS_NAMES`) and ``link_stats`` (:data:`LINK_STATS_NAMES`).

Every ``period`` a discrete update polls the transport without blocking,
keeps the newest accepted telemetry (latest-sample semantics), sends the
motor command and, every ``heartbeat_period``, a heartbeat. The watchdog:
when no fresh telemetry arrived for ``watchdog_periods`` periods (or none
yet), the interface sends zero voltage (and one ARM(0)) and reports a fault on ``status``;
the fault latches until :meth:`HardwareInterface.reset_watchdog` (motors
stay off after a cut link until a person re-arms). Arming is a handshake:
ARM is repeated every heartbeat period until the robot's telemetry reports
it armed; a robot that later reports itself disarmed (its own command
timeout, docs/protocol.md) latches the fault too.

Link state (socket, counters, round-trip samples) lives in the object, not
in the Drake context: one interface serves one running simulation.
"""

from __future__ import annotations

import math
import time
from collections import deque
from dataclasses import dataclass

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

from ..params import Params
from ..ports import BUTTON_COUNT, TRUE_STATE_NAMES, WHEEL_NAMES, sensor_port_sizes
from . import protocol as P

__all__ = ["LinkConfig", "HardwareInterface", "LINK_STATUS_NAMES", "LINK_STATS_NAMES"]

#: ``status`` output: fault (1 = watchdog tripped, motors commanded to zero), age of the
#: newest telemetry [s] (inf before the first), the robot's status bits, and the robot's
#: command-timeout bit.
LINK_STATUS_NAMES = ("fault", "telemetry_age", "robot_status", "robot_command_timeout")
#: ``link_stats`` output.
LINK_STATS_NAMES = ("telemetry_accepted", "frames_dropped", "telemetry_loss", "rtt_median_ms",
                    "rtt_p95_ms", "jitter_ms", "telemetry_rate_hz", "commands_sent")


@dataclass
class LinkConfig:
    """Host side of the link.

    Attributes
    ----------
    robot_id : int
        The robot to talk to.
    key : bytes, optional
        Per-robot signing key (frames both ways must be signed).
    period : float
        Poll and command period [s].
    watchdog_periods : int
        No fresh telemetry for this many periods trips the watchdog.
    heartbeat_period : float
        [s].
    arm : bool
        Send ARM to the robot when its first telemetry arrives.
    phase : float
        Offset of the interface's update within the period, as a fraction of it.
    stats_period : float
        How often ``link_stats`` is recomputed [s].
    """

    robot_id: int = 1
    key: bytes | None = None
    period: float = 1e-3
    watchdog_periods: int = 50
    heartbeat_period: float = 0.1
    arm: bool = True
    phase: float = 0.9
    stats_period: float = 0.05


class HardwareInterface(LeafSystem):
    """The station's ports over a :mod:`~edubal_drake.hardware.transport` (see the module docstring)."""

    def __init__(self, params: Params, transport, config: LinkConfig | None = None,
                 clock=time.monotonic):
        super().__init__()
        self.config = config or LinkConfig()
        self.transport = transport
        self._clock = clock
        from .timing import LoopTimer

        #: Wall-clock period and work of this host loop's ticks (printed by ``edubal run``).
        self.timer = LoopTimer()
        self._cells = params.battery.cells
        self.receiver = P.Receiver(self.config.robot_id, self.config.key,
                                   source=getattr(transport, "peer", None))
        self._sizes = sensor_port_sizes(params)
        offsets, n = {}, 0
        for name, size in self._sizes.items():
            offsets[name] = (n, n + size)
            n += size
        self._offsets = offsets
        self._n_sensors = n
        x0 = np.zeros(n + len(LINK_STATUS_NAMES) + len(LINK_STATS_NAMES))
        x0[n] = 1.0  # fault until the first telemetry
        x0[n + 1] = math.inf
        self._default_state = x0
        self._state = self.DeclareDiscreteState(BasicVector(x0))
        self._voltage = self.DeclareVectorInputPort("motor_voltage", len(WHEEL_NAMES))
        # Update just before the firmware's ticks (at k h): the firmware then reads telemetry
        # that is at most (1 - offset) periods old, and the command it computed at k h leaves
        # at k h + offset instead of a period later.
        self.DeclarePeriodicDiscreteUpdateEvent(self.config.period,
                                                self.config.phase * self.config.period, self._update)
        for name in self._sizes:
            self.DeclareVectorOutputPort(name, self._sizes[name], self._make_calc(*offsets[name]),
                                         prerequisites_of_calc={self.xd_ticket()})
        self.DeclareVectorOutputPort("true_state", len(TRUE_STATE_NAMES), self._nan,
                                     prerequisites_of_calc={self.nothing_ticket()})
        self.DeclareVectorOutputPort("state_of_charge", 1, self._nan,
                                     prerequisites_of_calc={self.nothing_ticket()})
        s = n
        self.DeclareVectorOutputPort("status", len(LINK_STATUS_NAMES),
                                     self._make_calc(s, s + len(LINK_STATUS_NAMES)),
                                     prerequisites_of_calc={self.xd_ticket()})
        s += len(LINK_STATUS_NAMES)
        self.DeclareVectorOutputPort("link_stats", len(LINK_STATS_NAMES),
                                     self._make_calc(s, s + len(LINK_STATS_NAMES)),
                                     prerequisites_of_calc={self.xd_ticket()})
        # link state (outside the context)
        self._seq = 0
        self._sent: dict[int, float] = {}
        self._rtt: deque = deque(maxlen=2000)
        self._arrivals: deque = deque(maxlen=2000)
        self._first_seq: int | None = None
        self._last_seq: int | None = None
        self._frames_accepted = 0
        self._tel_accepted = 0
        self._last_tel_time: float | None = None
        self._last_heartbeat = -math.inf
        self._last_stats = -math.inf
        self._latched = False
        self._robot_armed_seen = False
        self._last_arm = -math.inf
        self._commands_sent = 0
        self.param_values: dict[int, tuple[float, bool]] = {}
        self._connect_state: np.ndarray | None = None
        self.watchdog_trips = 0
        self._outbox: list = []

    # ------------------------------------------------------------------ outputs
    def _make_calc(self, a: int, b: int):
        def calc(context, output):
            output.SetFromVector(context.get_discrete_state(self._state).get_value()[a:b])
        return calc

    @staticmethod
    def _nan(context, output):
        output.SetFromVector(np.full(output.size(), np.nan))

    # ------------------------------------------------------------------ API
    def connect(self, timeout: float = 5.0) -> bool:
        """Send heartbeats until the first telemetry arrives (at most ``timeout`` seconds).

        The firmware must not start on made-up sensor values: call this before
        simulating, then :meth:`initialize_context`. Returns whether the robot answered.
        """
        deadline = self._clock() + timeout
        self._connect_state = None
        x = np.array(self._default_state)
        while self._clock() < deadline:
            now = self._clock()
            self.transport.send(self._frame(P.Heartbeat(int(now * 1e6)), now))
            while self._clock() < now + 0.01:
                if self._receive(self._clock(), x):
                    x[self._n_sensors:self._n_sensors + 2] = (0.0, 0.0)  # fresh: no fault
                    self._connect_state = x
                    return True
                time.sleep(0.0002)
        return False

    def initialize_context(self, root_context) -> None:
        """Start the outputs from the telemetry received by :meth:`connect`."""
        if self._connect_state is not None:
            self.GetMyMutableContextFromRoot(root_context).SetDiscreteState(self._connect_state)

    def reset_watchdog(self) -> None:
        """Clear a latched watchdog fault (after a person checked the robot); re-arms on telemetry."""
        self._latched = False
        self._robot_armed_seen = False

    def send(self, message) -> None:
        """Queue a protocol message (setpoint, parameter set/get, arm) for the next update."""
        self._outbox.append(message)

    def disarm(self) -> None:
        """Send ARM(0) now (outside the simulation, e.g. when the run stops)."""
        now = self._clock()
        self.transport.send(self._frame(P.Arm(0), now))

    @property
    def last_telemetry_time(self) -> float | None:
        """Clock time of the newest accepted telemetry [s], None before the first."""
        return self._last_tel_time

    def _frame(self, message, now: float) -> bytes:
        self._seq = (self._seq + 1) & 0xFFFFFFFF
        return P.encode_frame(message, self.config.robot_id, self._seq, int(now * 1e6),
                              self.config.key)

    # ------------------------------------------------------------------ the periodic update
    def _update(self, context, state):
        self.timer.begin()
        try:
            self._host_tick(context, state)
        finally:
            self.timer.end()

    def _host_tick(self, context, state):
        cfg = self.config
        now = self._clock()
        x = context.get_discrete_state(self._state).get_value().copy()
        n = self._n_sensors
        self._receive(now, x)
        age = math.inf if self._last_tel_time is None else now - self._last_tel_time
        fresh = age <= cfg.watchdog_periods * cfg.period
        if not fresh and self._last_tel_time is not None and not self._latched:
            self._latched = True
            self.watchdog_trips += 1
            self.transport.send(self._frame(P.Arm(0), now))  # and disarm, should it still hear
        robot_status = int(x[n + 2])
        if robot_status & P.STATUS_ARMED:
            self._robot_armed_seen = True
        elif self._robot_armed_seen and not self._latched:
            # the robot disarmed itself (its command timeout): stay off until a person re-arms
            self._latched = True
            self.watchdog_trips += 1
        fault = self._latched or not fresh
        if (fresh and not self._latched and cfg.arm and not self._robot_armed_seen
                and now - self._last_arm >= cfg.heartbeat_period):
            # arming handshake: repeat ARM until the robot reports itself armed
            self.transport.send(self._frame(P.Arm(1), now))
            self._last_arm = now
        voltage = np.zeros(2) if fault else np.asarray(self._voltage.Eval(context), dtype=float)
        seq_frame = self._frame(P.MotorCommand(tuple(float(v) for v in voltage)), now)
        self._sent[self._seq] = now
        if len(self._sent) > 4000:
            for key in list(self._sent)[:2000]:
                del self._sent[key]
        self.transport.send(seq_frame)
        self._commands_sent += 1
        if now - self._last_heartbeat >= cfg.heartbeat_period:
            self.transport.send(self._frame(P.Heartbeat(int(now * 1e6)), now))
            self._last_heartbeat = now
        for message in self._outbox:
            self.transport.send(self._frame(message, now))
        self._outbox.clear()
        x[n:n + 4] = (float(fault), age, x[n + 2], x[n + 3])
        if now - self._last_stats >= cfg.stats_period:  # medians of 2000 samples: not per tick
            x[n + 4:] = self._stats()
            self._last_stats = now
        state.get_mutable_vector(self._state).SetFromVector(x)

    def _receive(self, now: float, x: np.ndarray) -> bool:
        """Handle every frame that arrived; the newest telemetry goes into ``x``.

        Returns whether any telemetry was accepted.
        """
        telemetry = False
        for data, source in self.transport.receive():
            frame = self.receiver.accept(data, source, int(now * 1e6))
            if frame is None:
                continue
            self._count_frame(frame.seq)
            if frame.type == P.MsgType.TELEMETRY:
                self._telemetry(frame, now, x)
                telemetry = True
            elif frame.type == P.MsgType.PARAM_VALUE:
                msg = frame.message()
                self.param_values[msg.id] = (msg.value, bool(msg.ok))
            elif frame.type == P.MsgType.HEARTBEAT:
                sent = frame.message().time_us * 1e-6
                if 0 <= now - sent < 10.0:
                    self._rtt.append(now - sent)
        return telemetry

    def _telemetry(self, frame, now: float, x: np.ndarray) -> None:
        tel = frame.message()
        o = self._offsets
        values = {"wheel_angle": tel.wheel_angle, "imu_accel": tel.accel, "imu_gyro": tel.gyro,
                  "battery_cell_voltage": tel.cell_voltage[:self._cells],
                  "buttons": [float((tel.buttons >> i) & 1) for i in range(BUTTON_COUNT)],
                  "motor_current": tel.motor_current}
        for name, v in values.items():
            a, b = o[name]
            x[a:b] = v
        n = self._n_sensors
        x[n + 2] = tel.status
        x[n + 3] = float(bool(tel.status & P.STATUS_COMMAND_TIMEOUT))
        self._tel_accepted += 1
        self._last_tel_time = now
        self._arrivals.append(now)
        sent = self._sent.pop(tel.ack_seq, None)
        if sent is not None:
            self._rtt.append(now - sent)

    def _count_frame(self, seq: int) -> None:
        """Loss from the robot's sequence numbers (one counter over all its message types)."""
        if self._first_seq is None:
            self._first_seq = seq
        self._last_seq = seq
        self._frames_accepted += 1

    def _stats(self) -> np.ndarray:
        loss = 0.0
        if self._first_seq is not None:
            expected = ((self._last_seq - self._first_seq) & 0xFFFFFFFF) + 1
            loss = max(0.0, 1.0 - self._frames_accepted / expected)
        rtt = np.array(self._rtt) * 1e3
        arrivals = np.array(self._arrivals)
        jitter, rate = 0.0, 0.0
        if arrivals.size > 2:
            gaps = np.diff(arrivals)
            jitter = float(np.mean(np.abs(gaps - np.median(gaps)))) * 1e3
            rate = (arrivals.size - 1) / max(arrivals[-1] - arrivals[0], 1e-9)
        return np.array([self._tel_accepted, self.receiver.counters.dropped_total, loss,
                         float(np.median(rtt)) if rtt.size else math.nan,
                         float(np.percentile(rtt, 95)) if rtt.size else math.nan,
                         jitter, rate, self._commands_sent])
