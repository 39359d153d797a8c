"""The firmware diagram against a robot over the link: ``edubal run``.

``build_hardware_loop`` wires the same firmware diagram that runs against the
simulated station (:func:`edubal_drake.firmware.make_firmware`) to a
:class:`~edubal_drake.hardware.interface.HardwareInterface` and a command
source; ``run_hardware_loop`` runs it under Drake's ``Simulator`` at real-time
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
from .interface import LINK_STATS_NAMES, LINK_STATUS_NAMES, HardwareInterface

__all__ = ["HardwareLoop", "build_hardware_loop", "run_hardware_loop", "HARDWARE_SIGNALS",
           "RobotNotAnswering", "write_csv"]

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
    diagram: object
    interface: HardwareInterface
    firmware: object
    log: object = None
    command: object = None
    params: object = None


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


class RobotNotAnswering(RuntimeError):
    """No telemetry arrived within the connect timeout."""


def run_hardware_loop(loop: HardwareLoop, duration: float = math.inf, realtime_rate: float = 1.0,
                      on_step=None, step: float = 0.05, connect_timeout: float = 5.0):
    """Connect, then run in real time for ``duration`` seconds; ``on_step(context)`` each ``step``.

    Raises :class:`RobotNotAnswering` when no telemetry arrives within
    ``connect_timeout``. Returns (time, {signal: array (N, n)}) of the logged signals.
    """
    import gc

    from pydrake.systems.analysis import Simulator

    from ..closed_loop import warm_up

    if loop.params is not None:
        warm_up(loop.params, loop.firmware.controller)  # the kernels loaded before real time
    # Real time in Python: move everything built so far out of the collector's reach, so that
    # a full collection cannot stall the loop for tens of milliseconds mid-run.
    gc.collect()
    gc.freeze()
    if not loop.interface.connect(connect_timeout):
        raise RobotNotAnswering(f"no telemetry from the robot within {connect_timeout:g} s: is it "
                                "on, the address/robot id/key right?")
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
    with open(path, "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(columns)
        writer.writerows(np.round(data, 9).tolist())
