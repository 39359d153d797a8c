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

The link itself (session, signing, statistics) is a
:class:`~edubal_drake.hardware.host_link.HostLink`; a robot that went silent
gets HELLOs until a new session opens (the fault stays latched). Link state
lives in the object, not in the Drake context: one interface serves one
running simulation.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

from ..params import Params
from ..ports import BUTTON_COUNT, TRUE_STATE_NAMES, WHEEL_NAMES, sensor_port_sizes
from . import protocol as P
from .host_link import LINK_STATS_NAMES, HostLink

__all__ = ["LinkConfig", "LinkedSystem", "HardwareInterface", "LINK_STATUS_NAMES", "LINK_STATS_NAMES"]

#: ``status`` output: fault (1 = watchdog tripped, motors commanded to zero), age of the
#: newest telemetry [s] (inf before the first), the robot's status bits, the robot's
#: command-timeout bit, the robot loop's work per tick (last and max, as reported [ms]), and
#: this host loop's last period and work [ms].
LINK_STATUS_NAMES = ("fault", "telemetry_age", "robot_status", "robot_command_timeout",
                     "robot_work_ms", "robot_work_max_ms", "host_period_ms", "host_work_ms")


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


class LinkedSystem(LeafSystem):
    """What both host systems of the link share (:class:`HardwareInterface`,
    :class:`~.remote_firmware.RemoteFirmware`): a :class:`~.host_link.HostLink` in
    ``self.link``, one discrete state ``self._state`` whose slices are the outputs, the state
    :meth:`connect` received to start from, a loop timer around the periodic ``_tick``."""

    def __init__(self):
        super().__init__()
        from .timing import LoopTimer

        #: Wall-clock period and work of this host loop's ticks (printed by ``edubal run``).
        self.timer = LoopTimer()
        self._connect_state: np.ndarray | None = None

    def _make_calc(self, a: int, b: int):
        def calc(context, output):
            output.SetFromVector(context.get_discrete_state(self._state).get_value()[a:b])
        return calc

    def initialize_context(self, root_context) -> None:
        """Start the outputs from the telemetry received by ``connect``."""
        if self._connect_state is not None:
            self.GetMyMutableContextFromRoot(root_context).SetDiscreteState(self._connect_state)

    #: Whether the last :meth:`disarm` was confirmed by the robot (None: not asked yet).
    disarm_confirmed: bool | None = None

    def disarm(self) -> bool:
        """ARM(0), repeated until the robot confirms it (at most 0.2 s; outside the
        simulation, e.g. when the run stops); returns, and keeps in ``disarm_confirmed``,
        whether it did (:meth:`~.host_link.HostLink.disarm`)."""
        self.disarm_confirmed = self.link.disarm()
        return self.disarm_confirmed

    @property
    def last_telemetry_time(self) -> float | None:
        """Clock time of the newest accepted telemetry [s], None before the first."""
        return self.link.last_telemetry_time

    def _update(self, context, state):
        self.timer.begin()
        try:
            self._tick(context, state)
        finally:
            self.timer.end()

    def _tick(self, context, state):  # pragma: no cover - abstract
        raise NotImplementedError


class HardwareInterface(LinkedSystem):
    """The station's ports over a :mod:`~edubal_drake.hardware.transport` (see the module docstring)."""

    def __init__(self, params: Params, transport, config: LinkConfig | None = None,
                 clock=time.monotonic):
        super().__init__()
        self.config = config or LinkConfig()
        self.transport = transport
        self._clock = clock
        self._cells = params.battery.cells
        self.link = HostLink(transport, self.config.robot_id, self.config.key, P.LOOP_HOST,
                             P.MsgType.TELEMETRY, clock, self.config.heartbeat_period)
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
        self._last_heartbeat = -math.inf
        self._last_stats = -math.inf
        self._latched = False
        self._robot_armed_seen = False
        self._last_arm = -math.inf
        self.watchdog_trips = 0
        self._outbox: list = []

    # ------------------------------------------------------------------ outputs
    @staticmethod
    def _nan(context, output):
        output.SetFromVector(np.full(output.size(), np.nan))

    # ------------------------------------------------------------------ API
    def connect(self, timeout: float = 5.0) -> bool:
        """Open a session and wait for the first telemetry (at most ``timeout`` seconds).

        The firmware must not start on made-up sensor values: call this before
        simulating, then :meth:`initialize_context`. Raises
        :class:`~.host_link.RobotNotAnswering` (with what was seen) when the robot does not
        answer, :class:`~.host_link.WrongLoopMode` when it runs its firmware on board.
        """
        frame = self.link.connect(timeout)
        x = np.array(self._default_state)
        self._telemetry(frame, self._clock(), x)
        x[self._n_sensors:self._n_sensors + 2] = (0.0, 0.0)  # fresh: no fault
        self._connect_state = x
        return True

    def reset_watchdog(self) -> None:
        """Clear a latched watchdog fault (after a person checked the robot); re-arms on telemetry."""
        self._latched = False
        self._robot_armed_seen = False

    def send(self, message) -> None:
        """Queue a protocol message (parameter set/get, arm) for the next update."""
        self._outbox.append(message)

    @property
    def param_values(self) -> dict:
        """Parameter replies by the sequence number of their request."""
        return self.link.param_replies

    # ------------------------------------------------------------------ the periodic update
    def _tick(self, context, state):
        cfg = self.config
        link = self.link
        now = self._clock()
        x = context.get_discrete_state(self._state).get_value().copy()
        n = self._n_sensors
        newest = link.newest(link.receive(now), P.MsgType.TELEMETRY)  # in order across ticks
        if newest is not None:
            self._telemetry(newest, now, x)
        last = link.last_telemetry_time
        age = math.inf if last is None else now - last
        fresh = age <= cfg.watchdog_periods * cfg.period
        if not fresh and last is not None and not self._latched:
            self._latched = True
            self.watchdog_trips += 1
            link.send(P.Arm(0), now)  # and disarm, should it still hear
        if not fresh:
            link.hello(now)  # the robot may have restarted: offer a new session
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
            link.send(P.Arm(1), now)
            self._last_arm = now
        voltage = np.zeros(2) if fault else np.asarray(self._voltage.Eval(context), dtype=float)
        link.send_command(P.MotorCommand(tuple(float(v) for v in voltage)), now)
        if now - self._last_heartbeat >= cfg.heartbeat_period:
            link.send(P.Heartbeat(int(now * 1e6)), now)
            self._last_heartbeat = now
        for message in self._outbox:
            link.send(message, now)
        self._outbox.clear()
        x[n:n + 2] = (float(fault), age)
        x[n + 6:n + 8] = self.timer.last_period_and_work_ms()
        if now - self._last_stats >= cfg.stats_period:  # medians of 2000 samples: not per tick
            x[n + len(LINK_STATUS_NAMES):] = link.stats()
            self._last_stats = now
        state.get_mutable_vector(self._state).SetFromVector(x)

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
        x[n + 4:n + 6] = (tel.loop_time_us * 1e-3, tel.loop_time_max_us * 1e-3)
        self.link.acknowledged(tel.ack_seq, now)
