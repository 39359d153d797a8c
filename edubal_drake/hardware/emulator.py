"""The robot emulator: the simulated station behind the wire protocol, in real time.

``RobotLink`` is the robot side of the link as a Drake system: every
telemetry period it polls the transport, applies the newest accepted motor
command, enforces the robot-side command timeout (no valid MOTOR_COMMAND for
``command_timeout_ms``: motors off, status bit, and disarmed until the next
ARM) and sends telemetry of the station's sensors to the host. Parameter
set/get answers with PARAM_VALUE, heartbeats are echoed, ARM arms or disarms.
Setpoints are accepted and counted: this robot has no on-board controller
(the firmware diagram runs on the host).

``run_emulator`` wires it to the station, waits for the first valid frame,
then simulates in real time; until the first ARM the robot is "held by hand"
at its initial pose (reset every millisecond) while telemetry flows.
"""

from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass, field

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

from ..params import Params
from ..ports import WHEEL_NAMES, sensor_port_sizes
from . import protocol as P
from .impairment import ImpairedQueue, Impairments

__all__ = ["RobotConfig", "RobotLink", "run_emulator", "build_emulator"]


@dataclass
class RobotConfig:
    """Robot side of the link (the emulator's, and what firmware should implement).

    Attributes
    ----------
    robot_id : int
    key : bytes, optional
        Frames must be signed with it.
    telemetry_period_us : float
    command_timeout_ms : float
    voltage_limit : float
        [V]; commands are clipped to it.
    impairments : Impairments
        Applied to frames in both directions.
    seed : int
        Of the impairment random numbers.
    """

    robot_id: int = 1
    key: bytes | None = None
    telemetry_period_us: float = 1000.0
    command_timeout_ms: float = 50.0
    voltage_limit: float = 12.0
    impairments: Impairments = field(default_factory=Impairments)
    seed: int = 0


class RobotLink(LeafSystem):
    """Robot side of the protocol over a transport (see the module docstring).

    Input ports: wheel_angle (2), imu_accel (3), imu_gyro (3), battery_cell_voltage (cells),
    buttons (4), motor_current (2). Output port: motor_voltage (2).
    """

    def __init__(self, params: Params, transport, config: RobotConfig | None = None,
                 clock=time.monotonic):
        super().__init__()
        self.config = config or RobotConfig()
        self.transport = transport
        self._clock = clock
        self._cells = params.battery.cells
        self._ports = {name: self.DeclareVectorInputPort(name, size)
                       for name, size in sensor_port_sizes(params).items()}
        self._state = self.DeclareDiscreteState(BasicVector(np.zeros(2)))
        period = self.config.telemetry_period_us * 1e-6
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)
        self.DeclareVectorOutputPort("motor_voltage", len(WHEEL_NAMES), self._calc,
                                     prerequisites_of_calc={self.xd_ticket()})
        self.receiver = P.Receiver(self.config.robot_id, self.config.key, lock_source=True)
        rng = np.random.default_rng(self.config.seed)
        self.inbound = ImpairedQueue(self.config.impairments, rng)
        self.outbound = ImpairedQueue(self.config.impairments, rng)
        self.robot_params = {1: self.config.command_timeout_ms, 2: self.config.telemetry_period_us,
                       3: self.config.voltage_limit}
        self._seq = 0
        self._voltage = np.zeros(2)
        self._armed = False
        self._timed_out = False
        self._ack = 0
        self._last_command: float | None = None
        self.host = None
        self.setpoints = 0
        self.timeouts = 0
        self._loop_max_us = 0
        # Wall-clock period of the robot's loop and the link's own work per tick.
        from .timing import LoopTimer

        self.timer = LoopTimer()
        self._tick = 0
        self._started = None

    def _calc(self, context, output):
        output.SetFromVector(context.get_discrete_state(self._state).get_value())

    @property
    def armed(self) -> bool:
        return self._armed

    def poll(self, now: float) -> int:
        """Receive, impair and handle inbound frames; returns how many were accepted."""
        accepted = 0
        for data, source in self.transport.receive():
            self.inbound.push(data, source, now)
        for data, source in self.inbound.due(now):
            frame = self.receiver.accept(data, source, int(now * 1e6))
            if frame is None:
                continue
            accepted += 1
            self.host = self.receiver.source
            self._handle(frame, now)
        return accepted

    def _send(self, message, now: float) -> None:
        self._seq = (self._seq + 1) & 0xFFFFFFFF
        t_us = int((now - (self._started or now)) * 1e6)
        frame = P.encode_frame(message, self.config.robot_id, self._seq, t_us, self.config.key)
        self.outbound.push(frame, self.host, now)

    def _handle(self, frame, now: float) -> None:
        kind = frame.type
        if kind == P.MsgType.MOTOR_COMMAND:
            self._last_command = now
            self._ack = frame.seq
            if self._armed:
                limit = self.robot_params[3]
                self._voltage = np.clip(np.nan_to_num(frame.message().voltage), -limit, limit)
        elif kind == P.MsgType.ARM:
            arm = bool(frame.message().arm)
            if arm and not self._armed:
                # Arming starts one command-timeout window; only MOTOR_COMMANDs feed it after
                # that (repeated ARMs, a replayed one say, do not keep the motors running).
                self._last_command = now
            self._armed = arm
            self._timed_out = False
            if not self._armed:
                self._voltage = np.zeros(2)
        elif kind == P.MsgType.HEARTBEAT:
            self._send(frame.message(), now)  # echo
        elif kind == P.MsgType.PARAM_GET:
            pid = frame.message().id
            self._send(P.ParamValue(pid, float(self.robot_params.get(pid, math.nan)),
                                     int(pid in self.robot_params)),
                       now)
        elif kind == P.MsgType.PARAM_SET:
            msg = frame.message()
            spec = P.PARAMS.get(msg.id)
            ok = spec is not None and spec[2] <= msg.value <= spec[3]
            if msg.id == 2:  # the telemetry period: whole multiples of this link's update period
                ok = ok and msg.value >= self.config.telemetry_period_us
            if ok:
                self.robot_params[msg.id] = float(msg.value)
            self._send(P.ParamValue(msg.id, float(self.robot_params.get(msg.id, math.nan)), int(ok)),
                       now)
        elif kind == P.MsgType.SETPOINT:
            self.setpoints += 1

    def _update(self, context, state):
        start = self.timer.begin()
        now = self._clock()
        if self._started is None:
            self._started = now
        self.poll(now)
        timeout = self.robot_params[1] * 1e-3
        if self._armed and (self._last_command is None or now - self._last_command > timeout):
            # Robot-side safety: no command in time -> motors off, disarmed until ARM.
            self._armed, self._timed_out = False, True
            self._voltage = np.zeros(2)
            self.timeouts += 1
        if not self._armed:
            self._voltage = np.zeros(2)
        loop_us = int((time.perf_counter() - start) * 1e6)
        self._loop_max_us = max(self._loop_max_us, loop_us)
        self._tick += 1
        divider = max(1, round(self.robot_params[2] / self.config.telemetry_period_us))
        if self._tick % divider == 0:
            ev = {name: port.Eval(context) for name, port in self._ports.items()}
            self._send_telemetry(ev, now, loop_us)
        for data, dest in self.outbound.due(now):
            if dest is not None:
                self.transport.send(data, dest)
        state.get_mutable_vector(self._state).SetFromVector(self._voltage)
        self.timer.end()

    def _send_telemetry(self, ev: dict, now: float, loop_us: int) -> None:
        cells = np.zeros(4)
        cells[:self._cells] = ev["battery_cell_voltage"][:4]
        buttons = sum(1 << i for i, b in enumerate(ev["buttons"]) if b > 0.5)
        status = (P.STATUS_ARMED if self._armed else 0) | (
            P.STATUS_COMMAND_TIMEOUT if self._timed_out else 0)
        self._send(P.Telemetry(tuple(ev["wheel_angle"]), tuple(ev["imu_accel"]),
                               tuple(ev["imu_gyro"]), tuple(cells), tuple(ev["motor_current"]),
                               buttons, status, self._cells, min(loop_us, 65535),
                               min(self._loop_max_us, 65535), self._ack), now)


def build_emulator(params: Params, transport, config: RobotConfig | None = None,
                   station_options=None, log_period: float = 0.01, clock=time.monotonic):
    """The station and a :class:`RobotLink` in one diagram.

    Returns (diagram, station, link, logger); the logger records the station's
    ``true_state`` every ``log_period`` seconds.
    """
    import dataclasses

    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import LogVectorOutput

    from ..station import StationOptions, fusable, make_station

    options = station_options or StationOptions()
    link_period = (config or RobotConfig()).telemetry_period_us * 1e-6
    if (fusable(params, options, log_period=log_period) is None
            and fusable(params, options, log_period=link_period) is None):
        # The fused station (the same numbers, a few microseconds a tick): headroom for the
        # 1 ms clock on a busy machine.
        options = dataclasses.replace(options, fused=True)
    station = make_station(params, options)
    builder = DiagramBuilder()
    st = builder.AddNamedSystem("station", station.diagram)
    link = builder.AddNamedSystem("robot_link", RobotLink(params, transport, config, clock))
    for name in sensor_port_sizes(params):
        builder.Connect(st.GetOutputPort(name), link.GetInputPort(name))
    builder.Connect(link.get_output_port(), st.GetInputPort("motor_voltage"))
    logger = LogVectorOutput(st.GetOutputPort("true_state"), builder, log_period)
    diagram = builder.Build()
    diagram.set_name("edubal_emulator")
    return diagram, station, link, logger


def run_emulator(params: Params, transport, config: RobotConfig | None = None,
                 duration: float = math.inf, wait_for_host: float = math.inf,
                 station_options=None, out=sys.stdout, csv_path=None) -> RobotLink:
    """Serve the protocol with the station in real time until ``duration`` simulated seconds.

    Announces ``listening on HOST:PORT`` on ``out``, waits up to
    ``wait_for_host`` seconds for a first valid frame, then simulates; with
    ``csv_path``, writes the station's true state (time, TRUE_STATE_NAMES) there
    at the end (also after Ctrl-C).
    """
    import gc

    from pydrake.common import RandomGenerator
    from pydrake.systems.analysis import Simulator

    from ..closed_loop import warm_up

    warm_up(params)  # the station's compiled kernels loaded before real time
    diagram, station, link, logger = build_emulator(params, transport, config, station_options)
    gc.collect()
    gc.freeze()  # no full collections (tens of ms) in the real-time loop
    context = diagram.CreateDefaultContext()
    diagram.SetRandomContext(context, RandomGenerator(params.sensors.noise_seed))
    station.set_initial_state(context)
    address = transport.address
    shown = f"{address[0]}:{address[1]}" if isinstance(address, tuple) else str(address)
    print(f"edubal emulate: listening on {shown} (robot id {link.config.robot_id}"
          f"{', signed' if link.config.key else ''})", file=out, flush=True)
    deadline = time.monotonic() + wait_for_host
    while link.host is None and time.monotonic() < deadline:
        link.poll(time.monotonic())
        time.sleep(0.0005)
    if link.host is None:
        print("edubal emulate: no host connected", file=out, flush=True)
        return link
    print(f"edubal emulate: host {link.host} connected", file=out, flush=True)
    simulator = Simulator(diagram, context)
    station.configure_simulator(simulator)
    simulator.set_target_realtime_rate(1.0)
    simulator.Initialize()
    step = 0.1
    try:
        # "Held by hand" until the host arms the motors: the station is put back at its
        # initial pose every millisecond while telemetry already flows.
        while not link.armed and context.get_time() < duration:
            simulator.AdvanceTo(context.get_time() + 0.001)
            if not link.armed:
                station.set_initial_state(context)
        while context.get_time() < duration:
            simulator.AdvanceTo(min(duration, context.get_time() + step))
    except KeyboardInterrupt:
        pass
    finally:
        if csv_path is not None:
            _write_true_state(csv_path, logger.FindLog(context))
        print(f"edubal emulate: stopped at t = {context.get_time():.2f} s; link: "
              f"{link.receiver.counters.accepted} frames accepted, dropped "
              f"{link.receiver.counters.dropped or 'none'}; command timeouts {link.timeouts}; "
              f"impairments in {link.inbound.stats}, out {link.outbound.stats}",
              file=out, flush=True)
        timing = link.timer.line()
        if timing:
            print(f"edubal emulate: {timing}", file=out, flush=True)
    return link


def _write_true_state(path, log) -> None:
    import csv

    from ..ports import TRUE_STATE_NAMES

    with open(path, "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["time", *TRUE_STATE_NAMES])
        writer.writerows(np.round(np.column_stack([log.sample_times(), log.data().T]), 9).tolist())
