"""The robot emulator: the simulated station and the robot's firmware behind the wire protocol.

One tick every 1 ms of wall time (:meth:`EmulatedRobot.tick`): poll the
link (a bounded number of datagrams, the cheap checks first), apply what
arrived at the sample boundary, advance the simulation by one tick, send
telemetry. Two places for the loop (``RobotConfig.loop``):

* ``"robot"`` (the default, as on a real EduBal): the firmware diagram
  (:func:`edubal_drake.firmware.make_firmware`, supervisor included) runs on
  the robot side in the same simulation as the station. The host is what
  Simulink's External mode was: it sends setpoints (SETPOINT), reads and
  writes parameters (PARAM_GET/SET, :mod:`.robot_params`), arms and
  disarms, and receives the firmware's signals (STATE). Without a SETPOINT
  for ``command_timeout_ms`` the references go to zero and the robot keeps
  balancing by itself (status bit HOST_LOST): its loop never waits for the
  host.
* ``"host"``: the firmware runs on the host (``edubal run --loop host``); the
  robot applies MOTOR_COMMANDs and sends raw sensor TELEMETRY. Without a
  MOTOR_COMMAND for ``command_timeout_ms`` the motors stop and the robot
  disarms until the next ARM(1) (only MOTOR_COMMAND feeds that timeout).

Until the first ARM(1) the robot is "held by hand" at its initial pose
(reset every tick) while telemetry flows. A motor gate (armed, voltage
limit, NaN to 0) sits between the voltage source and the station in both
modes.
"""

from __future__ import annotations

import math
import random
import sys
import time
from dataclasses import dataclass, field

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

from ..params import Params
from ..ports import STATUS_NAMES, WHEEL_NAMES
from . import protocol as P
from .impairment import ImpairedQueue, Impairments

__all__ = ["RobotConfig", "RobotLink", "MotorGate", "EmulatedRobot", "run_emulator",
           "LOOP_MODES"]

LOOP_MODES = {"host": P.LOOP_HOST, "robot": P.LOOP_ROBOT}
TICK = 1e-3  # the robot's loop period [s]


@dataclass
class RobotConfig:
    """Robot side of the link (the emulator's, and what firmware should implement).

    Attributes
    ----------
    robot_id : int
    key : bytes, optional
        The robot's long-term key: every frame must be signed (sessions, docs/protocol.md).
    loop : str
        ``"robot"``: the firmware runs on the robot; ``"host"``: on the host.
    telemetry_period_us : float
        Telemetry every round(period / 1000) ticks.
    command_timeout_ms : float
    voltage_limit : float
        [V]; motor voltages are clipped to it.
    impairments : Impairments
        Applied to frames in both directions.
    seed : int
        Of the impairment random numbers.
    frames_per_tick : int
        Datagrams read from the transport per tick at most; the rest waits in the socket
        (and the kernel drops what does not fit): a flood cannot stretch the loop.
    cookies_per_tick, hello_checks_per_tick : int
        First HELLOs (:meth:`~.protocol.RobotEndpoint.is_first_hello`) are taken after the
        tick's other frames, in random order (the operating system's random numbers): at most
        ``hello_checks_per_tick`` get their tag checked (one HMAC each) and at most
        ``cookies_per_tick`` of those whose tag checks out are answered (a COOKIE signed,
        encoded and sent: about 15 us here); the rest are dropped unread (``hello_budget``).
        So neither recorded HELLOs nor forged ones stretch the loop, and forgeries take no
        answer: a host's HELLO among n first HELLOs of a tick is answered at each of its tries
        with a chance of ``cookies_per_tick`` / n when the others are recordings (valid
        tags), of ``hello_checks_per_tick`` / n when they are forgeries.
    """

    robot_id: int = 1
    key: bytes | None = None
    loop: str = "robot"
    telemetry_period_us: float = 1000.0
    command_timeout_ms: float = 50.0
    voltage_limit: float = 12.0
    impairments: Impairments = field(default_factory=Impairments)
    seed: int = 0
    frames_per_tick: int = 64
    cookies_per_tick: int = 8
    hello_checks_per_tick: int = 24


class MotorGate(LeafSystem):
    """motor_voltage out = armed * clip(nan_to_num(motor_voltage in), -limit, limit).

    ``armed`` and ``limit`` are a numeric parameter, set between ticks (:meth:`set`).
    """

    def __init__(self, limit: float):
        super().__init__()
        self._in = self.DeclareVectorInputPort("motor_voltage", len(WHEEL_NAMES))
        self._param = self.DeclareNumericParameter(BasicVector(np.array([0.0, limit])))
        self.DeclareVectorOutputPort("motor_voltage", len(WHEEL_NAMES), self._calc)

    def set(self, context, armed: bool, limit: float) -> None:
        p = context.get_mutable_numeric_parameter(self._param)
        if p.GetAtIndex(0) != float(armed) or p.GetAtIndex(1) != limit:
            p.SetFromVector([float(armed), limit])

    def _calc(self, context, output):
        armed, limit = context.get_numeric_parameter(self._param).get_value()
        v = self._in.Eval(context)
        v = np.clip(np.where(np.isfinite(v), v, 0.0), -limit, limit)
        output.SetFromVector(armed * v)


class RobotLink:
    """The robot's end of the protocol: session, arming, timeouts, parameters.

    A plain object polled once a tick by :class:`EmulatedRobot` (or any loop with a clock).
    ``parameters`` (:class:`~.robot_params.OnboardParameters`) answers PARAM_GET/SET;
    ``root_context`` is the context its writes go to.
    """

    def __init__(self, config: RobotConfig, transport, parameters, nonce=None):
        import os

        self.config = config
        self.transport = transport
        self.mode = LOOP_MODES[config.loop]
        nonce = nonce or os.urandom
        self.endpoint = P.RobotEndpoint(config.robot_id, config.key, self.mode, nonce=nonce)
        # the order first HELLOs of a crowded tick are taken in: not predictable from outside,
        # the operating system's random bytes, one call a tick (a seeded generator only when
        # the caller gives its own nonce source, as tests do)
        self._hello_bytes = (os.urandom if nonce is os.urandom
                             else random.Random(nonce(16)).randbytes)
        self.parameters = parameters
        rng = np.random.default_rng(config.seed)
        self.inbound = ImpairedQueue(config.impairments, rng)
        self.outbound = ImpairedQueue(config.impairments, rng)
        self.armed = False
        self.ever_armed = False
        self.timed_out = False
        self.host_lost = False
        self.voltage = np.zeros(2)  # loop host: the newest motor command
        self.setpoint = np.zeros(4)  # loop robot: the newest setpoint
        self._command_seq = 0  # sequence number of the newest command / setpoint applied
        self._arm_seq = 0  # of the newest ARM applied (an older one, delivered late, is not)
        self._last_command: float | None = None
        self.timeouts = 0
        self.host_losses = 0
        self.setpoints = 0
        self.param_writes = 0
        self._started: float | None = None

    @property
    def counters(self) -> P.LinkCounters:
        return self.endpoint.counters

    @property
    def host(self):
        return self.endpoint.peer

    def _timestamp(self, now: float) -> int:
        return int((now - (self._started if self._started is not None else now)) * 1e6)

    def send(self, message, now: float) -> None:
        if self.endpoint.session is None or self.endpoint.peer is None:
            return
        self.outbound.push(self.endpoint.frame(message, self._timestamp(now)),
                           self.endpoint.peer, now)

    def poll(self, now: float, root_context=None) -> int:
        """Read at most ``frames_per_tick`` datagrams and handle the accepted frames; returns
        how many were accepted. Then the timeouts."""
        if self._started is None:
            self._started = now
        accepted = 0
        for data, source in self.transport.receive(self.config.frames_per_tick):
            self.inbound.push(data, source, now)
        endpoint = self.endpoint
        hellos, others = [], []
        for item in self.inbound.due(now):
            (hellos if endpoint.is_first_hello(item[0]) else others).append(item)
        for data, source in others:
            frame = endpoint.accept(data, source, self._timestamp(now))
            if frame is None:
                continue
            if self.endpoint.switched:
                self._new_session(now)
            accepted += 1
            self._handle(frame, now, root_context)
        self._answer_first_hellos(hellos, now)
        for data, dest in self.endpoint.outbox:  # COOKIEs and WELCOMEs
            self.outbound.push(data, dest, now)
        self.endpoint.outbox.clear()
        self._check_timeout(now)
        return accepted

    def _answer_first_hellos(self, hellos: list, now: float) -> None:
        """The tick's first HELLOs in random order within the budgets (see RobotConfig): a
        first HELLO changes no state (the cookie is stateless), so taking them after the
        tick's other frames changes nothing else."""
        endpoint = self.endpoint
        n = len(hellos)
        checks = min(n, self.config.hello_checks_per_tick)
        if n > 1 and checks:
            # the first ``checks`` places a uniformly random ordered choice (Fisher-Yates
            # stopped there; 32-bit draws, a bias of n / 2^32 at most): the only ones read
            draws = self._hello_bytes(4 * checks)
            for i in range(checks):
                j = i + int.from_bytes(draws[4 * i:4 * i + 4], "little") % (n - i)
                hellos[i], hellos[j] = hellos[j], hellos[i]
        answered, taken = endpoint.cookies_sent, 0
        for data, source in hellos[:checks]:
            if endpoint.cookies_sent - answered >= self.config.cookies_per_tick:
                break
            taken += 1
            endpoint.accept(data, source, self._timestamp(now))
        if n > taken:
            endpoint.counters.drop("hello_budget", n - taken)

    def _new_session(self, now: float) -> None:
        """Another session (another host, or the same after a restart): its sequence numbers
        start again, and nothing of the old session's commands stays in force. With the
        firmware on the host the motors stop and wait for an ARM(1) of the new session; with
        the firmware on the robot it keeps balancing, references at zero."""
        self._command_seq = 0
        self._arm_seq = 0
        self.voltage = np.zeros(2)
        self.setpoint = np.zeros(4)
        if self.mode == P.LOOP_HOST and self.armed:
            self.armed = False
        self._last_command = now if self.armed else self._last_command

    def _handle(self, frame, now: float, root_context) -> None:
        kind = frame.type
        if kind == P.MsgType.MOTOR_COMMAND and self.mode == P.LOOP_HOST:
            if frame.seq > self._command_seq:  # a reordered older command changes nothing
                self._command_seq = frame.seq
                self._last_command = now
                if self.armed:
                    self.voltage = np.asarray(frame.message().voltage, dtype=float)
        elif kind == P.MsgType.SETPOINT and self.mode == P.LOOP_ROBOT:
            self.setpoints += 1
            if frame.seq > self._command_seq:
                self._command_seq = frame.seq
                self._last_command = now
                self.host_lost = False
                sp = frame.message()
                values = np.array([sp.theta_ref, sp.position_ref, sp.velocity_ref, sp.yaw_rate])
                self.setpoint = np.where(np.isfinite(values), values, 0.0)
        elif kind == P.MsgType.ARM:
            if frame.seq <= self._arm_seq:
                return  # an older ARM than the one in force (reordered, held back): ignored
            self._arm_seq = frame.seq
            arm = bool(frame.message().arm)
            if arm and not self.armed:
                # Arming starts one command-timeout window; only MOTOR_COMMAND (loop host) or
                # SETPOINT (loop robot) feed it after that: repeated ARMs do not.
                self._last_command = now
            self.armed = arm
            self.ever_armed = self.ever_armed or arm
            self.timed_out = False
            if not arm:
                self.voltage = np.zeros(2)
        elif kind == P.MsgType.HEARTBEAT:
            self.send(frame.message(), now)  # echo
        elif kind == P.MsgType.PARAM_GET:
            pid = frame.message().id
            value, result = self.parameters.get(pid, root_context)
            self.send(P.ParamValue(pid, value, result, frame.seq), now)
        elif kind == P.MsgType.PARAM_SET:
            msg = frame.message()
            value, result = self.parameters.set(msg.id, float(msg.value), root_context)
            self.param_writes += result == 0
            self.send(P.ParamValue(msg.id, value, result, frame.seq), now)

    def _check_timeout(self, now: float) -> None:
        timeout = self.parameters.link[1] * 1e-3
        late = self._last_command is None or now - self._last_command > timeout
        if self.mode == P.LOOP_HOST:
            if self.armed and late:
                # Robot-side safety: no command in time -> motors off, disarmed until ARM.
                self.armed, self.timed_out = False, True
                self.voltage = np.zeros(2)
                self.timeouts += 1
        elif self.ever_armed and late and not self.host_lost:
            # The host is gone: stand still (references to zero), keep balancing.
            self.host_lost = True
            self.setpoint = np.zeros(4)
            self.host_losses += 1

    @property
    def ack_seq(self) -> int:
        """What telemetry acknowledges: the newest command, setpoint or ARM applied."""
        return max(self._command_seq, self._arm_seq)

    def status(self) -> int:
        return ((P.STATUS_ARMED if self.armed else 0)
                | (P.STATUS_COMMAND_TIMEOUT if self.timed_out else 0)
                | (P.STATUS_HOST_LOST if self.host_lost else 0))

    def flush(self, now: float) -> None:
        for data, dest in self.outbound.due(now):
            if dest is not None:
                self.transport.send(data, dest)


class EmulatedRobot:
    """The station (and, with ``loop`` robot, the firmware) behind a :class:`RobotLink`.

    Parameters
    ----------
    params : Params
    transport
        A non-blocking transport (:mod:`.transport`).
    config : RobotConfig
    controller : ControllerConfig or DesignedController, optional
        The on-board firmware's controller (loop robot; default the paper's LQR).
    station_options : StationOptions, optional
    clock : callable
        Wall clock [s] (the link's timeouts).
    log_period : float
        The station's true state is logged this often [s].
    spec_hash : str, optional
        With the C firmware: the exported controller's hash (16 hex digits) it reports.
    exported : FirmwareLibrary, optional
        With the C firmware: an exported controller's own host build, run in place of the
        package's (its compiled-in configuration must be this controller's).
    modular : bool
        With the Python firmware: run it one Drake system per block (the reference) even when
        it can run fused (:func:`edubal_drake.firmware.fusable`: the same kernels and numbers
        in one block, a tick several times cheaper, which is what keeps the 1 ms loop on time
        on a busy machine). Either way the parameter table writes the same numbers.
    """

    def __init__(self, params: Params, transport, config: RobotConfig | None = None,
                 controller=None, station_options=None, clock=time.monotonic,
                 log_period: float = 0.01, nonce=None, spec_hash: str | None = None,
                 exported=None, modular: bool = False):
        import dataclasses

        from pydrake.systems.framework import DiagramBuilder
        from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput

        from ..station import StationOptions, fusable, make_station
        from .robot_params import OnboardParameters

        self.config = config or RobotConfig()
        if self.config.loop not in LOOP_MODES:
            raise ValueError(f"loop: {self.config.loop!r}, use 'robot' or 'host'")
        self.params = params
        self._clock = clock
        options = station_options or StationOptions()
        if (fusable(params, options, log_period=log_period) is None
                and fusable(params, options, log_period=TICK) is None):
            # The fused station (the same numbers, a few microseconds a tick).
            options = dataclasses.replace(options, fused=True)
        self.station = make_station(params, options)
        builder = DiagramBuilder()
        gate = MotorGate(self.config.voltage_limit)
        gate.set_name("motor_gate")
        self.firmware = None
        self._c = params.firmware.code != "python"
        if not self._c and (spec_hash is not None or exported is not None):
            raise ValueError("spec_hash, exported: only the C firmware carries them")
        if self._c and self.config.loop != "robot":
            raise ValueError(f"firmware.code {params.firmware.code}: the C firmware runs its "
                             "loop on the robot; --loop host runs the Python firmware on the host")
        #: With the firmware on board: whether it runs as the fused block.
        self.fused_firmware = False
        if self.config.loop == "robot":
            from ..closed_loop import add_loop
            from ..controllers import Lqr, design_controller
            from ..firmware import fusable as firmware_fusable

            designed = design_controller(controller or Lqr(type="lqr4"), params)
            self.fused_firmware = self._c or (not modular
                                              and firmware_fusable(params, designed) is None)
            st, fw, self.firmware, cmd = add_loop(
                builder, params, designed, self._gated_station(gate),
                ConstantVectorSource(np.zeros(4)), station_name="robot_hardware",
                fused=self.fused_firmware)
            self._command_source = cmd
            self._firmware_system = fw
            self._station_system = st
        else:
            st = builder.AddNamedSystem("robot_hardware", self._gated_station(gate))
            builder.ExportInput(st.GetInputPort("motor_voltage"), "motor_voltage")
            self._station_system = st
        self._gate = gate
        self.logger = LogVectorOutput(st.GetOutputPort("true_state"), builder, log_period)
        self.diagram = builder.Build()
        self.diagram.set_name("edubal_emulator")
        link_values = {1: float(self.config.command_timeout_ms),
                       2: float(self.config.telemetry_period_us),
                       3: float(self.config.voltage_limit)}
        if self._c:
            # the C firmware's own link (firmware/edubal_link.c) behind an emulated bridge
            from .c_link import CRobotLink

            block = self.firmware.diagram.GetSubsystemByName("fused_firmware")
            if spec_hash is not None:
                block.set_spec_hash(spec_hash)  # an exported controller: the robot names it
            if exported is not None:
                block.run_exported(exported)  # its own build (edubal firmware's make host)
            self.link = CRobotLink(self.config, transport, block, nonce)
            self.parameters = None
        else:
            self.parameters = OnboardParameters(params, link_values, self.firmware)
            self.link = RobotLink(self.config, transport, self.parameters, nonce)
        from pydrake.common import RandomGenerator
        from pydrake.systems.analysis import Simulator

        self.context = self.diagram.CreateDefaultContext()
        self.diagram.SetRandomContext(self.context, RandomGenerator(params.sensors.noise_seed))
        if self.firmware is None:
            self.diagram.get_input_port(0).FixValue(self.context, np.zeros(2))
        self._set_initial_state()
        self.simulator = Simulator(self.diagram, self.context)
        self.station.configure_simulator(self.simulator)
        self.simulator.Initialize()
        self._ports = {name: st.GetOutputPort(name) for name in
                       ("wheel_angle", "imu_accel", "imu_gyro", "battery_cell_voltage", "buttons",
                        "motor_current")}
        self._ticks = 0
        from .timing import LoopTimer

        #: Wall-clock period of the robot's ticks and the work per tick.
        self.timer = LoopTimer()
        self._work_max_us = 0

    def _gated_station(self, gate):
        """The station with the motor gate in front of its motor input, as one diagram."""
        from pydrake.systems.framework import DiagramBuilder

        b = DiagramBuilder()
        st = b.AddNamedSystem("station", self.station.diagram)
        g = b.AddSystem(gate)
        b.Connect(g.get_output_port(), st.GetInputPort("motor_voltage"))
        b.ExportInput(g.get_input_port(), "motor_voltage")
        for i in range(self.station.diagram.num_output_ports()):
            port = self.station.diagram.get_output_port(i)
            b.ExportOutput(st.GetOutputPort(port.get_name()), port.get_name())
        d = b.Build()
        d.set_name("robot_hardware")
        return d

    def _set_initial_state(self) -> None:
        self.station.set_initial_state(self.context)

    def _eval(self, port):
        return port.Eval(self._station_system.GetMyContextFromRoot(self.context))

    @property
    def sim_time(self) -> float:
        return self.context.get_time()

    def _link_value(self, pid: int) -> float:
        return (self.link.link_parameters if self._c else self.parameters.link)[pid]

    def _tick_c(self, start: float) -> None:
        """One tick with the C firmware: its link runs inside its tick (the setpoint, arming,
        the gate, telemetry are its own); the bridge moves the datagrams."""
        now = self._clock()
        link = self.link
        link.before_tick(now, tuple(self._eval(self._ports["motor_current"])),
                         min(self.timer.last_work_us(), 65535), min(self._work_max_us, 65535))
        gate_ctx = self._gate.GetMyMutableContextFromRoot(self.context)
        # the firmware gates the motors itself (armed, the link's limit) within this tick:
        # the bridge's gate only clips to the hardware's limit
        self._gate.set(gate_ctx, True, float(self.config.voltage_limit))
        if not link.ever_armed:
            self._set_initial_state()  # held by hand until the host first arms the motors
        self._ticks += 1
        self.simulator.AdvanceTo(self._ticks * TICK)
        link.after_tick(now)
        link.flush(now)
        self._work_max_us = max(self._work_max_us, int((time.perf_counter() - start) * 1e6))

    def tick(self) -> None:
        """One 1 ms tick: the link at the sample boundary, then the simulation, then telemetry."""
        start = time.perf_counter()
        if self._c:
            self._tick_c(start)
            return
        now = self._clock()
        link = self.link
        link.poll(now, self.context)
        gate_ctx = self._gate.GetMyMutableContextFromRoot(self.context)
        self._gate.set(gate_ctx, link.armed, float(self._link_value(3)))
        if self.firmware is None:
            self.diagram.get_input_port(0).FixValue(self.context, link.voltage)
        else:
            src = self._command_source
            value = src.get_mutable_source_value(src.GetMyMutableContextFromRoot(self.context))
            if not np.array_equal(value.get_value(), link.setpoint):
                value.SetFromVector(link.setpoint)
        if not link.ever_armed:
            # held by hand at the initial pose until the host first arms the motors
            self._set_initial_state()
        divider = max(1, int(self.parameters.link[2] / 1000.0 + 0.5))  # half up, as in C
        if self._ticks % divider == 0:
            self._send_telemetry(now)
        link.flush(now)
        self._ticks += 1
        self.simulator.AdvanceTo(self._ticks * TICK)
        self._work_max_us = max(self._work_max_us, int((time.perf_counter() - start) * 1e6))

    def _send_telemetry(self, now: float) -> None:
        link = self.link
        cells_n = self.params.battery.cells
        cells = np.zeros(4)
        cells[:min(cells_n, 4)] = self._eval(self._ports["battery_cell_voltage"])[:4]
        current = tuple(self._eval(self._ports["motor_current"]))
        work = min(self.timer.last_work_us(), 65535)
        work_max = min(self._work_max_us, 65535)
        if self.firmware is None:
            buttons = sum(1 << i for i, b in enumerate(self._eval(self._ports["buttons"]))
                          if b > 0.5)
            link.send(P.Telemetry(tuple(self._eval(self._ports["wheel_angle"])),
                                  tuple(self._eval(self._ports["imu_accel"])),
                                  tuple(self._eval(self._ports["imu_gyro"])), tuple(cells),
                                  current, buttons, link.status(), cells_n, work, work_max,
                                  link.ack_seq), now)
            return
        fw = self._firmware_system
        fw_ctx = fw.GetMyContextFromRoot(self.context)
        status = fw.GetOutputPort("status").Eval(fw_ctx)
        flags = 0
        for bit, name in enumerate(("enabled", "fault_angle", "fault_slip", "fault_battery",
                                    "fault_sensor", "battery_warning")):
            if status[STATUS_NAMES.index(name)] > 0.5:
                flags |= 1 << bit
        gate_v = self._gate.get_output_port().Eval(self._gate.GetMyContextFromRoot(self.context))
        link.send(P.RobotState(
            tuple(fw.GetOutputPort("estimated_state").Eval(fw_ctx)),
            tuple(fw.GetOutputPort("tilt").Eval(fw_ctx)), tuple(gate_v),
            float(fw.GetOutputPort("wheel_speed_ref").Eval(fw_ctx)[0]), tuple(link.setpoint),
            int(status[STATUS_NAMES.index("mode")]), flags,
            float(status[STATUS_NAMES.index("enable_scale")]), tuple(cells), current, cells_n,
            link.status(), work, work_max, link.ack_seq), now)

    def run(self, duration: float = math.inf, wait_for_host: float = math.inf, out=sys.stdout,
            sleep=time.sleep) -> None:
        """Serve in real time: wait up to ``wait_for_host`` s for a session, then tick every
        1 ms of wall time until ``duration`` simulated seconds (or Ctrl-C)."""
        deadline = self._clock() + wait_for_host
        while self.link.host is None and self._clock() < deadline:
            self.link.poll(self._clock(), self.context)
            self.link.flush(self._clock())
            sleep(0.0005)
        if self.link.host is None:
            print("edubal emulate: no host connected", file=out, flush=True)
            return
        print(f"edubal emulate: host {self.link.host} connected", file=out, flush=True)
        next_tick = self._clock()
        while self.sim_time < duration - 1e-9:
            wait = next_tick - self._clock()
            if wait > 0:
                sleep(wait)
            self.timer.begin()
            self.tick()
            self.timer.end()
            next_tick += TICK
            if self._clock() - next_tick > 0.02:
                next_tick = self._clock()  # far behind (the process was stopped): no burst


def run_emulator(params: Params, transport, config: RobotConfig | None = None,
                 duration: float = math.inf, wait_for_host: float = math.inf,
                 station_options=None, out=sys.stdout, csv_path=None,
                 controller=None, spec_hash: str | None = None,
                 exported=None) -> EmulatedRobot:
    """Serve the protocol with the robot in real time until ``duration`` simulated seconds.

    Announces ``listening on HOST:PORT`` on ``out``, waits up to
    ``wait_for_host`` seconds for a host's session, then runs; with
    ``csv_path``, writes the station's true state (time, TRUE_STATE_NAMES) there
    at the end (also after Ctrl-C, which is then re-raised).
    """
    import gc

    from ..closed_loop import warm_up

    config = config or RobotConfig()
    if config.loop == "robot":
        params.supervisor.start_armed = True  # switched on while held upright
    warm_up(params, controller)  # the compiled kernels loaded before real time
    robot = EmulatedRobot(params, transport, config, controller, station_options,
                          spec_hash=spec_hash, exported=exported)
    for _ in range(10):  # this diagram's first ticks, off the clock
        robot.simulator.AdvanceTo(robot.sim_time)
    gc.collect()
    gc.freeze()  # no full collections (tens of ms) in the real-time loop
    address = transport.address
    shown = f"{address[0]}:{address[1]}" if isinstance(address, tuple) else str(address)
    firmware = {"python": "", "c": ", C firmware", "c-double": ", C firmware (double)"}[
        params.firmware.code]
    if config.loop == "robot" and params.firmware.code == "python":
        firmware = f", Python firmware ({'fused' if robot.fused_firmware else 'modular'})"
    if exported is not None:
        firmware += f" exported in {exported.path.parent.parent}"
    if spec_hash is not None:
        firmware += f", hash {spec_hash}"
    print(f"edubal emulate: listening on {shown} (robot id {config.robot_id}, loop {config.loop}"
          f"{', signed' if config.key else ''}{firmware})", file=out, flush=True)
    link = robot.link
    from .timing import realtime_priority

    try:
        with realtime_priority() as scheduling:
            print(f"edubal emulate: {scheduling}", file=out, flush=True)
            robot.run(duration, wait_for_host, out)  # Ctrl-C / SIGTERM: summary, re-raised
    finally:
        if csv_path is not None:
            _write_true_state(csv_path, robot.logger.FindLog(robot.context))
        print(f"edubal emulate: stopped at t = {robot.sim_time:.2f} s; link: "
              f"{link.counters.accepted} frames accepted, dropped "
              f"{link.counters.dropped or 'none'}; sessions {link.endpoint.sessions_confirmed}; "
              f"command timeouts {link.timeouts}; host lost {link.host_losses}; "
              f"parameter writes {link.param_writes}; "
              f"impairments in {link.inbound.stats}, out {link.outbound.stats}",
              file=out, flush=True)
        timing = robot.timer.line()
        if timing:
            print(f"edubal emulate: {timing}", file=out, flush=True)
    return robot


def _write_true_state(path, log) -> None:
    import csv

    from ..files import atomic_output
    from ..ports import TRUE_STATE_NAMES

    with atomic_output(path, newline="") as f:  # whole or not at all
        writer = csv.writer(f)
        writer.writerow(["time", *TRUE_STATE_NAMES])
        writer.writerows(np.round(np.column_stack([log.sample_times(), log.data().T]), 9).tolist())
