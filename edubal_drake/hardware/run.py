"""A robot over the link: ``edubal run``.

Two loops, one log layout (:data:`HARDWARE_SIGNALS`):

* ``build_remote_loop`` (``--loop robot``, the default): the robot runs its
  firmware; a :class:`~edubal_drake.hardware.remote_firmware.RemoteFirmware`
  (the firmware's ports over the link) takes the command source's references
  and reports the robot's signals: External mode.
* ``build_hardware_loop`` (``--loop host``): the same firmware diagram that
  runs against the simulated station (:func:`edubal_drake.firmware.make_firmware`)
  runs here, wired to a :class:`~edubal_drake.hardware.interface.HardwareInterface`.

``run_hardware_loop`` runs either under Drake's ``Simulator`` at real-time
rate and returns the logged signals. Optional Meshcat controls: sliders for
the references and the LQR gains (live tuning: the gains are a parameter of
the controller's context) and key bindings to drive.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..params import Params
from ..ports import COMMAND_NAMES, ESTIMATED_STATE_NAMES, STATUS_NAMES, TILT_NAMES, WHEEL_NAMES
from .host_link import LINK_STATS_NAMES, RobotNotAnswering
from .interface import LINK_STATUS_NAMES, HardwareInterface

__all__ = ["HardwareLoop", "build_hardware_loop", "build_remote_loop", "run_hardware_loop",
           "HARDWARE_SIGNALS", "RobotNotAnswering", "write_csv"]

#: Signals logged by ``edubal run``: name -> element names.
HARDWARE_SIGNALS = {
    "estimated_state": ESTIMATED_STATE_NAMES,
    "tilt": TILT_NAMES,
    "motor_voltage": tuple(f"voltage_{w}" for w in WHEEL_NAMES),
    "command": COMMAND_NAMES,
    "status": STATUS_NAMES,
    "link_status": LINK_STATUS_NAMES,
    "link_stats": LINK_STATS_NAMES,
}


@dataclass
class HardwareLoop:
    """A built loop: ``interface`` is the link's system (HardwareInterface or RemoteFirmware),
    ``firmware`` the host's firmware (None when it runs on the robot)."""

    diagram: object
    interface: object
    firmware: object
    log: object = None
    command: object = None
    params: object = None
    #: How the run was scheduled (``timing.realtime_priority``).
    scheduling: str = ""


def build_hardware_loop(params: Params, controller,
                        interface: HardwareInterface, log_period: float = 0.01,
                        command_source=None) -> HardwareLoop:
    """Firmware + interface (+ a command source, default all-zero references)."""
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import ConstantVectorSource

    from ..closed_loop import add_loop, add_signal_log

    builder = DiagramBuilder()
    hw, fw, firmware, cmd = add_loop(builder, params, controller, interface,
                                     command_source or ConstantVectorSource(np.zeros(4)),
                                     station_name="hardware")
    sources = {"estimated_state": fw.GetOutputPort("estimated_state"),
               "tilt": fw.GetOutputPort("tilt"), "motor_voltage": fw.GetOutputPort("motor_voltage"),
               "command": cmd.get_output_port(), "status": fw.GetOutputPort("status"),
               "link_status": hw.GetOutputPort("status"),
               "link_stats": hw.GetOutputPort("link_stats")}
    log = add_signal_log(builder, sources, log_period)
    diagram = builder.Build()
    diagram.set_name("edubal_hardware_loop")
    return HardwareLoop(diagram, interface, firmware, log, cmd, params)


def build_remote_loop(remote, log_period: float = 0.01, command_source=None) -> HardwareLoop:
    """A :class:`~.remote_firmware.RemoteFirmware` and a command source (default all-zero
    references), logged like the host loop."""
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import ConstantVectorSource

    from ..closed_loop import add_signal_log

    builder = DiagramBuilder()
    fw = builder.AddNamedSystem("robot", remote)
    cmd = builder.AddNamedSystem("commands", command_source
                                 or ConstantVectorSource(np.zeros(len(COMMAND_NAMES))))
    builder.Connect(cmd.get_output_port(), fw.GetInputPort("command"))
    sources = {name: fw.GetOutputPort(name) for name in
               ("estimated_state", "tilt", "motor_voltage", "status", "link_status", "link_stats")}
    sources["command"] = cmd.get_output_port()
    log = add_signal_log(builder, {name: sources[name] for name in HARDWARE_SIGNALS}, log_period)
    diagram = builder.Build()
    diagram.set_name("edubal_remote_loop")
    return HardwareLoop(diagram, remote, None, log, cmd, None)


def run_hardware_loop(loop: HardwareLoop, duration: float = math.inf, realtime_rate: float = 1.0,
                      on_step=None, step: float = 0.05, connect_timeout: float = 5.0,
                      on_connect=None):
    """Connect, then run in real time for ``duration`` seconds; ``on_step(context)`` each ``step``.

    Raises :class:`RobotNotAnswering` when no telemetry arrives within
    ``connect_timeout``, :class:`~.host_link.WrongLoopMode` when the robot runs its loop
    elsewhere. ``on_connect(loop)`` runs once the robot answered, before the loop starts
    (parameter writes, say; the robot is not armed yet). Returns (time, {signal: array (N, n)})
    of the logged signals.
    """
    import gc

    from ..closed_loop import warm_up

    if loop.firmware is not None:
        warm_up(loop.params, loop.firmware.controller)  # the kernels loaded before real time
    # Real time in Python: move everything built so far out of the collector's reach, so that
    # a full collection cannot stall the loop for tens of milliseconds mid-run.
    gc.collect()
    gc.freeze()
    loop.interface.connect(connect_timeout)  # RobotNotAnswering, WrongLoopMode
    if on_connect is not None:
        try:
            on_connect(loop)
        except BaseException:
            loop.interface.disarm()
            raise
    from .timing import realtime_priority

    with realtime_priority() as scheduling:
        loop.scheduling = scheduling
        return _run(loop, duration, realtime_rate, on_step, step)


def _run(loop: HardwareLoop, duration: float, realtime_rate: float, on_step, step: float):
    from pydrake.systems.analysis import Simulator

    simulator = Simulator(loop.diagram)
    simulator.set_target_realtime_rate(realtime_rate)
    context = simulator.get_mutable_context()
    loop.interface.initialize_context(context)
    simulator.Initialize()
    try:
        while context.get_time() < duration:
            simulator.AdvanceTo(min(duration, context.get_time() + step))
            if on_step is not None:
                on_step(context)
    except KeyboardInterrupt:
        pass
    finally:
        loop.interface.disarm()  # motors off on the way out (the robot's timeout would too)
    return loop.log.read(context)


def write_csv(path, time: np.ndarray, signals: dict) -> None:
    """CSV of the logged signals (one row per log time)."""
    import csv

    columns = ["time"] + [f"{s}.{e}" for s in HARDWARE_SIGNALS for e in HARDWARE_SIGNALS[s]
                          if s in signals]
    data = np.column_stack([time, *[signals[s] for s in HARDWARE_SIGNALS if s in signals]])
    from ..files import atomic_output

    with atomic_output(path, newline="") as f:  # whole or not at all
        writer = csv.writer(f)
        writer.writerow(columns)
        writer.writerows(np.round(data, 9).tolist())
