"""``RemoteFirmware``: the firmware's ports, backed by the firmware running on the robot.

What Simulink's External mode was for EduBal: the robot runs its firmware
(estimators, PI loops, controller, supervisor) on board at 1 kHz; the host
sends the references, arms and disarms, reads and writes parameters, and
receives the firmware's signals to log and plot. A host that is slow or gone
never touches the robot's loop: without setpoints the robot stands still and
keeps balancing (docs/protocol.md).

As a Drake system it has the firmware diagram's ports
(:func:`edubal_drake.firmware.make_firmware`): input ``command`` (4), outputs
``motor_voltage``, ``status``, ``estimated_state``, ``tilt``,
``wheel_speed_ref``, from the newest STATE frame; plus ``link_status``
(:data:`~edubal_drake.hardware.interface.LINK_STATUS_NAMES`) and
``link_stats``. Every ``period`` it polls the link, sends a SETPOINT of its
``command`` input, a heartbeat every ``heartbeat_period``, and ARM(1) until
the robot reports itself armed. Telemetry older than ``watchdog_periods``
periods sets ``link_status.fault`` and a new session is offered (HELLO)
until the robot answers; the robot meanwhile balances on its own.
"""

from __future__ import annotations

import math
import time

import numpy as np
from pydrake.systems.framework import BasicVector

from ..ports import COMMAND_NAMES, ESTIMATED_STATE_NAMES, STATUS_NAMES, TILT_NAMES, WHEEL_NAMES
from . import protocol as P
from .host_link import LINK_STATS_NAMES, HostLink
from .interface import LINK_STATUS_NAMES, LinkConfig, LinkedSystem
from .robot_params import GAIN_BASE_ID, MAX_GAINS, parameter

__all__ = ["RemoteFirmware", "FIRMWARE_SIGNALS"]

#: The firmware outputs the robot reports, in the order of this system's state.
FIRMWARE_SIGNALS = {"motor_voltage": len(WHEEL_NAMES), "status": len(STATUS_NAMES),
                    "estimated_state": len(ESTIMATED_STATE_NAMES), "tilt": len(TILT_NAMES),
                    "wheel_speed_ref": 1}
_SUPERVISOR_FLAGS = ("enabled", "fault_angle", "fault_slip", "fault_battery", "fault_sensor",
                     "battery_warning")


class RemoteFirmware(LinkedSystem):
    """See the module docstring."""

    def __init__(self, transport, config: LinkConfig | None = None, clock=time.monotonic):
        super().__init__()
        self.config = config or LinkConfig(period=0.005)
        self._clock = clock
        self.link = HostLink(transport, self.config.robot_id, self.config.key, P.LOOP_ROBOT,
                             P.MsgType.STATE, clock, self.config.heartbeat_period)
        offsets, n = {}, 0
        for name, size in FIRMWARE_SIGNALS.items():
            offsets[name] = (n, n + size)
            n += size
        self._offsets, self._n = offsets, n
        x0 = np.zeros(n + len(LINK_STATUS_NAMES) + len(LINK_STATS_NAMES))
        x0[n], x0[n + 1] = 1.0, math.inf  # fault until the first telemetry
        self._default_state = x0
        self._state = self.DeclareDiscreteState(BasicVector(x0))
        self._command = self.DeclareVectorInputPort("command", len(COMMAND_NAMES))
        self.DeclarePeriodicDiscreteUpdateEvent(self.config.period, 0.0, self._update)
        for name, (a, b) in offsets.items():
            self.DeclareVectorOutputPort(name, b - a, self._make_calc(a, b),
                                         prerequisites_of_calc={self.xd_ticket()})
        s = n
        for name, size in (("link_status", len(LINK_STATUS_NAMES)),
                           ("link_stats", len(LINK_STATS_NAMES))):
            self.DeclareVectorOutputPort(name, size, self._make_calc(s, s + size),
                                         prerequisites_of_calc={self.xd_ticket()})
            s += size
        self._last_heartbeat = -math.inf
        self._last_stats = -math.inf
        self._last_arm = -math.inf
        self._robot_armed_seen = False
        self._outbox: list = []
        self.link_losses = 0
        self._lost = False
        self._disarmed = False
        #: Clock times at which the robot reported itself disarmed after being armed.
        self.robot_disarms: list[float] = []
        #: The robot's loop: its longest tick's work [us] as reported (max over the run).
        self.robot_work_max_us = 0
        self.nominal_gains = np.zeros(0)

    # ------------------------------------------------------------------ API
    def connect(self, timeout: float = 5.0) -> bool:
        """Open a session, wait for the first STATE and read the controller's gains.

        Raises :class:`~.host_link.RobotNotAnswering` or :class:`~.host_link.WrongLoopMode`.
        """
        frame = self.link.connect(timeout)
        x = np.array(self._default_state)
        self._state_frame(frame, x)
        x[self._n:self._n + 2] = (0.0, 0.0)
        self._connect_state = x
        gains = []
        for i in range(MAX_GAINS):
            reply = self.link.request_parameter(GAIN_BASE_ID + i, None)
            if reply is None or reply.result != 0:
                break
            gains.append(reply.value)
        self.nominal_gains = np.array(gains)
        return True

    @property
    def tunable(self) -> bool:
        """Whether the robot's controller has gains to tune (a static state-feedback row)."""
        return len(self.nominal_gains) > 0

    def set_parameter(self, name_or_id, value: float) -> None:
        """Queue a write of a robot parameter (:mod:`.robot_params`) for the next update; the
        answer lands in ``link.param_replies``."""
        self._outbox.append(P.ParamSet(parameter(name_or_id).id, float(value)))

    def set_gains(self, K) -> None:
        """Queue writes of the controller gains that differ from the last ones sent."""
        K = np.asarray(K, dtype=float).ravel()
        last = getattr(self, "_gains_sent", self.nominal_gains)
        for i, (k, k0) in enumerate(zip(K, last)):
            if k != k0:
                self._outbox.append(P.ParamSet(GAIN_BASE_ID + i, float(k)))
        self._gains_sent = K

    # ------------------------------------------------------------------ the periodic update
    def _tick(self, context, state):
        cfg, link = self.config, self.link
        now = self._clock()
        x = context.get_discrete_state(self._state).get_value().copy()
        n = self._n
        newest = link.newest(link.receive(now), P.MsgType.STATE)  # in order across ticks
        if newest is not None:
            self._state_frame(newest, x)
        last = link.last_telemetry_time
        age = math.inf if last is None else now - last
        fresh = age <= cfg.watchdog_periods * cfg.period
        if not fresh:
            if not self._lost:
                self._lost = True
                self.link_losses += 1
            link.hello(now)  # offer a new session until the robot answers
        else:
            self._lost = False
        if int(x[n + 2]) & P.STATUS_ARMED:
            self._robot_armed_seen = True
            self._disarmed = False
        elif self._robot_armed_seen and not self._disarmed:
            # the robot disarmed itself (a restart, say): not re-armed from here, reported
            self._disarmed = True
            self.robot_disarms.append(now)
        if (fresh and cfg.arm and not self._robot_armed_seen
                and now - self._last_arm >= cfg.heartbeat_period):
            link.send(P.Arm(1), now)
            self._last_arm = now
        command = np.asarray(self._command.Eval(context), dtype=float)
        link.send_command(P.Setpoint(*(float(v) for v in command)), now)
        if now - self._last_heartbeat >= cfg.heartbeat_period:
            link.send(P.Heartbeat(int(now * 1e6)), now)
            self._last_heartbeat = now
        for message in self._outbox:
            link.send(message, now)
        self._outbox.clear()
        x[n:n + 2] = (float(not fresh), age)
        x[n + 6:n + 8] = self.timer.last_period_and_work_ms()
        if now - self._last_stats >= cfg.stats_period:
            x[n + len(LINK_STATUS_NAMES):] = link.stats()
            self._last_stats = now
        state.get_mutable_vector(self._state).SetFromVector(x)

    def _state_frame(self, frame, x: np.ndarray) -> None:
        msg = frame.message()
        o = self._offsets
        status = np.zeros(len(STATUS_NAMES))
        for bit, name in enumerate(_SUPERVISOR_FLAGS):
            status[STATUS_NAMES.index(name)] = float(msg.supervisor_flags >> bit & 1)
        status[STATUS_NAMES.index("mode")] = msg.mode
        status[STATUS_NAMES.index("enable_scale")] = msg.enable_scale
        for name, value in (("motor_voltage", msg.motor_voltage), ("status", status),
                            ("estimated_state", msg.estimated_state), ("tilt", msg.tilt),
                            ("wheel_speed_ref", (msg.wheel_speed_ref,))):
            a, b = o[name]
            x[a:b] = value
        n = self._n
        x[n + 2] = msg.status
        x[n + 3] = float(bool(msg.status & (P.STATUS_COMMAND_TIMEOUT | P.STATUS_HOST_LOST)))
        x[n + 4:n + 6] = (msg.loop_time_us * 1e-3, msg.loop_time_max_us * 1e-3)
        self.robot_work_max_us = max(self.robot_work_max_us, msg.loop_time_max_us)
        self.link.acknowledged(msg.ack_seq, self._clock())
