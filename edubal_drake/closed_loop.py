"""Station + firmware + command schedule + logging: the closed loop that scenarios simulate."""

from __future__ import annotations

import csv
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .params import Params
from .ports import (
    COMMAND_NAMES,
    ESTIMATED_STATE_NAMES,
    STATUS_NAMES,
    TILT_NAMES,
    TRUE_STATE_NAMES,
    WHEEL_NAMES,
)
from .station import StationOptions, make_station

__all__ = ["LOGGED_SIGNALS", "ClosedLoop", "SimulationResult", "SignalLog", "build_closed_loop",
           "add_loop", "add_signal_log", "simulate", "warm_up"]

#: Signals logged in every simulation: name -> (element names).
LOGGED_SIGNALS = {
    "true_state": TRUE_STATE_NAMES,
    "estimated_state": ESTIMATED_STATE_NAMES,
    "tilt": TILT_NAMES,
    "wheel_speed_ref": ("phi_dot_ref",),
    "motor_voltage": tuple(f"voltage_{w}" for w in WHEEL_NAMES),
    "motor_current": tuple(f"current_{w}" for w in WHEEL_NAMES),
    "status": STATUS_NAMES,
    "command": COMMAND_NAMES,
    "battery_cell_voltage": ("cell_1", "cell_2", "cell_3"),  # the default 3 cells; see logged_signals
    "state_of_charge": ("soc",),
}


def logged_signals(params: Params) -> dict:
    """:data:`LOGGED_SIGNALS` with the battery's own cell count."""
    from .ports import battery_cell_names

    return {**LOGGED_SIGNALS, "battery_cell_voltage": battery_cell_names(params)}


@dataclass
class SimulationResult:
    """Logged signals of one simulation.

    Attributes
    ----------
    time : array, shape (N,)
        Log times [s].
    signals : dict of str -> array (N, k)
        Every entry of :data:`LOGGED_SIGNALS`.
    names : dict of str -> tuple of str
        The element names of each signal (:func:`logged_signals` of the run's parameters).
    """

    time: np.ndarray
    signals: dict = field(default_factory=dict)
    names: dict = field(default_factory=lambda: dict(LOGGED_SIGNALS))

    def get(self, name: str) -> np.ndarray:
        """One logged element by its name (e.g. ``"theta"``), shape (N,)."""
        for signal, names in self.names.items():
            if name in names and signal in self.signals:
                return self.signals[signal][:, names.index(name)]
        raise KeyError(f"no logged signal named {name!r}")

    def columns(self) -> list[str]:
        """All column names in CSV order."""
        return ["time", *[f"{s}.{n}" for s, names in self.names.items()
                          if s in self.signals for n in names]]

    def write_csv(self, path: str | Path) -> None:
        """Write every logged signal as CSV (one row per log time, SI units)."""
        data = np.column_stack([self.time, *[self.signals[s] for s in self.names
                                             if s in self.signals]])
        from .files import atomic_output

        with atomic_output(path, newline="") as f:  # whole or not at all
            writer = csv.writer(f)
            writer.writerow(self.columns())
            writer.writerows(np.round(data, 9).tolist())


@dataclass
class SignalLog:
    """One log sink for many signals: their ports side by side (a C++ ``Multiplexer``).

    Attributes
    ----------
    logger : VectorLogSink
    sizes : dict of str -> int
        The logged signals in column order and their sizes.
    """

    logger: object
    sizes: dict

    def read(self, root_context) -> tuple[np.ndarray, dict]:
        """(log times [s], {signal: array (N, size)}) from the diagram's context."""
        log = self.logger.FindLog(root_context)
        data = log.data().T
        signals, start = {}, 0
        for name, size in self.sizes.items():
            signals[name] = data[:, start:start + size].copy()
            start += size
        return log.sample_times().copy(), signals


def add_signal_log(builder, ports: dict, period: float) -> SignalLog:
    """Log every output port of ``ports`` (name -> port) every ``period`` seconds in one sink."""
    from pydrake.systems.primitives import LogVectorOutput, Multiplexer

    sizes = {name: port.size() for name, port in ports.items()}
    mux = builder.AddNamedSystem("log_signals", Multiplexer(list(sizes.values())))
    for k, port in enumerate(ports.values()):
        builder.Connect(port, mux.get_input_port(k))
    return SignalLog(LogVectorOutput(mux.get_output_port(), builder, period), sizes)


@dataclass
class ClosedLoop:
    """A built closed-loop diagram."""

    diagram: object
    station: object
    firmware: object
    log: SignalLog
    #: The parts built fused ("station", "firmware"); empty for the modular loop.
    fused: tuple = ()


def _command_source(command_schedule):
    from pydrake.systems.primitives import TrajectorySource
    from pydrake.trajectories import PiecewisePolynomial

    schedule = sorted(command_schedule or [(0.0, [0.0, 0.0, 0.0, 0.0])], key=lambda item: item[0])
    times = [t for t, _ in schedule]
    values = [np.asarray(v, dtype=float) for _, v in schedule]
    if times[0] > 0:
        times.insert(0, 0.0)
        values.insert(0, np.zeros(4))
    times.append(times[-1] + 1e6)
    values.append(values[-1])
    return TrajectorySource(PiecewisePolynomial.ZeroOrderHold(np.array(times), np.column_stack(values)))


def build_closed_loop(params: Params, controller,
                      station_options: StationOptions | None = None,
                      command_schedule: list | None = None, log_period: float = 0.005,
                      plant_input_gain: float = 1.0, fused: bool = False,
                      firmware_params: Params | None = None,
                      sensor_faults: list | None = None) -> ClosedLoop:
    """Wire station and firmware; log every signal of :data:`LOGGED_SIGNALS`.

    Parameters
    ----------
    params : Params
    controller : controller configuration, DesignedController or python-control system
        The balancing controller; designed on the paper's linear model before
        anything is wired (:func:`edubal_drake.controllers.design_controller`).
    station_options : StationOptions, optional
    command_schedule : list of (t [s], [theta_ref, position_ref, velocity_ref, yaw_rate])
        Piecewise-constant commands.
    log_period : float
        Sample time of the log sinks [s].
    plant_input_gain : float
        Loop gain inserted between the firmware's voltage command and the
        motors (1: the robot as it is); margin studies scale it to confirm the
        predicted gain margins at the plant input.
    fused : bool
        Build station and firmware fused where they can be (the same numbers, faster).
    firmware_params : Params, optional
        The robot the firmware was built for, when it runs on another robot ``params``.
    sensor_faults : list of SensorFault, optional
        Faults injected between the station's sensors and the firmware
        (:mod:`edubal_drake.systems.sensor_faults`).
    """
    from pydrake.systems.framework import DiagramBuilder

    from .controllers import design_controller
    from .firmware import fusable as firmware_fusable
    from .station import fusable as station_fusable
    from .systems.sensor_faults import SensorFaultInjector, fault_port

    firmware_params = firmware_params or params
    controller = design_controller(controller, firmware_params)
    station_options = station_options or StationOptions()
    parts = ()
    if fused:
        import dataclasses

        if station_fusable(params, station_options, firmware_params, controller.period,
                           log_period) is None:
            station_options = dataclasses.replace(station_options, fused=True)
            parts += ("station",)
        if firmware_fusable(firmware_params, controller) is None:
            parts += ("firmware",)
    station = make_station(params, station_options)
    builder = DiagramBuilder()
    between = {name: builder.AddNamedSystem(
                   f"sensor_fault_{name}",
                   SensorFaultInjector(station.diagram.GetOutputPort(name).size(), faults))
               for name, faults in fault_port(sensor_faults or [], params.battery.cells).items()}
    st, fw, firmware, commands = add_loop(builder, firmware_params, controller, station.diagram,
                                          _command_source(command_schedule), plant_input_gain,
                                          fused="firmware" in parts, between=between)
    sources = {"true_state": st, "battery_cell_voltage": st, "state_of_charge": st,
               "motor_current": st, "estimated_state": fw, "tilt": fw, "wheel_speed_ref": fw,
               "motor_voltage": fw, "status": fw}
    ports = {name: system.GetOutputPort(name) for name, system in sources.items()}
    ports["command"] = commands.get_output_port()
    log = add_signal_log(builder, {name: ports[name] for name in LOGGED_SIGNALS}, log_period)
    diagram = builder.Build()
    diagram.set_name("edubal_closed_loop")
    return ClosedLoop(diagram, station, firmware, log, parts)


def add_loop(builder, params: Params, controller, station_system, command_source,
             plant_input_gain: float = 1.0, station_name: str = "station", fused: bool = False,
             between: dict | None = None):
    """The loop both simulation and hardware run: design ``controller``, build the firmware,
    wire it to ``station_system`` and ``command_source`` in ``builder``.

    ``params`` are the firmware's. ``station_system`` is the simulated station's diagram or a
    :class:`~edubal_drake.hardware.interface.HardwareInterface`: the same ports
    (:data:`edubal_drake.ports.FIRMWARE_INPUTS` out, ``motor_voltage`` in). The controller is
    designed before anything is wired. Returns ``(station, firmware system, Firmware, commands)``
    as added to the builder. ``fused`` builds the fused firmware (same ports). ``between``:
    sensor port name -> a system already in ``builder`` (input ``u``, output ``y``) that the
    port passes through on its way to the firmware (injected sensor faults).
    """
    from .controllers import design_controller
    from .design import motor_pi_gains
    from .firmware import FIRMWARE_INPUTS, make_firmware

    designed = design_controller(controller, params)
    firmware = make_firmware(params, designed, motor_pi_gains(params), fused=fused)
    st = builder.AddNamedSystem(station_name, station_system)
    fw = builder.AddNamedSystem("firmware", firmware.diagram)
    commands = builder.AddNamedSystem("commands", command_source)
    for name in FIRMWARE_INPUTS[:-1]:
        if between and name in between:
            builder.Connect(st.GetOutputPort(name), between[name].GetInputPort("u"))
            builder.Connect(between[name].GetOutputPort("y"), fw.GetInputPort(name))
        else:
            builder.Connect(st.GetOutputPort(name), fw.GetInputPort(name))
    builder.Connect(commands.get_output_port(), fw.GetInputPort("command"))
    if plant_input_gain == 1.0:
        builder.Connect(fw.GetOutputPort("motor_voltage"), st.GetInputPort("motor_voltage"))
    else:
        from pydrake.systems.primitives import MatrixGain

        n = fw.GetOutputPort("motor_voltage").size()
        gain = builder.AddNamedSystem("plant_input_gain", MatrixGain(plant_input_gain * np.eye(n)))
        builder.Connect(fw.GetOutputPort("motor_voltage"), gain.get_input_port())
        builder.Connect(gain.get_output_port(), st.GetInputPort("motor_voltage"))
    return st, fw, firmware, commands


def warm_up(params: Params, controller=None) -> None:
    """Run the modular station and firmware for a few milliseconds in a throwaway loop, so that
    their compiled kernels are loaded (or compiled) before a real-time loop starts: the first
    call of a kernel would otherwise cost that loop tens of milliseconds (or seconds)."""
    from .controllers import Lqr

    for fused in (False, True):  # the modular blocks' kernels and the fused ticks
        loop = build_closed_loop(params, controller or Lqr(type="lqr4"), StationOptions(),
                                 fused=fused)
        simulate(loop, 0.01)


def simulate(loop: ClosedLoop, duration: float, realtime_rate: float = 0.0,
             meshcat=None) -> SimulationResult:
    """Simulate ``loop`` for ``duration`` seconds from the station's initial state.

    With a ``meshcat`` the run is recorded for :meth:`Meshcat.StaticHtml`.
    """
    from pydrake.common import RandomGenerator
    from pydrake.systems.analysis import Simulator

    context = loop.diagram.CreateDefaultContext()
    # The sensor noise is seeded by params.sensors.noise_seed (sensors.ImuNoise); a random
    # context still fixes anything random a user's system might add.
    loop.diagram.SetRandomContext(context, RandomGenerator(loop.station.params.sensors.noise_seed))
    loop.station.set_initial_state(context)
    simulator = Simulator(loop.diagram, context)
    loop.station.configure_simulator(simulator)
    simulator.set_target_realtime_rate(realtime_rate)
    simulator.Initialize()
    visualizer = None
    if meshcat is not None:
        from pydrake.geometry import MeshcatVisualizer

        visualizer = next((s for s in loop.station.diagram.GetSystems()
                           if isinstance(s, MeshcatVisualizer)), None)
        if visualizer is not None:
            visualizer.StartRecording(False)
    simulator.AdvanceTo(duration)
    if visualizer is not None:
        visualizer.StopRecording()
        visualizer.PublishRecording()
    time, signals = loop.log.read(context)
    return SimulationResult(time, signals, logged_signals(loop.station.params))
