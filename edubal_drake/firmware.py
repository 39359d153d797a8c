"""The EduBal *firmware*: estimators, wheel-speed PI loops, state feedback and the safety supervisor.

This is the diagram that the paper's Simulink model implements on the
robot. It talks only through the station's sensor ports, so it runs
unchanged against the simulated station, the emulator or the robot.

Input ports
-----------
wheel_angle : 2, imu_accel : 3, imu_gyro : 3, battery_cell_voltage : 3, buttons : 4
    The station's sensor outputs (see :mod:`edubal_drake.station`).
command : 4
    (theta_ref [rad], position_ref [m], velocity_ref [m/s], yaw_rate [rad/s]).

Output ports
------------
motor_voltage : 2
    Armature voltage commands [V].
status : 8
    Supervisor status, see :data:`edubal_drake.systems.supervisor.STATUS_NAMES`.
estimated_state : 4
    (phi, phi_dot, theta - theta_eq, theta_dot) as the controller sees it.
tilt : 2
    Estimated body-axis pitch and rate [rad, rad/s].
wheel_speed_ref : 1
    The controller output phi_dot_ref [rad/s].
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .params import Params
from .ports import FIRMWARE_INPUTS, firmware_input_sizes

__all__ = ["Firmware", "make_firmware", "make_supervisor", "check_firmware_code", "FIRMWARE_INPUTS"]


@dataclass
class Firmware:
    """A built firmware diagram and its parts."""

    diagram: object
    controller: object
    pi_gains: tuple[float, float]


def _blocks(params: Params, controller, pi_gains: tuple[float, float]) -> dict:
    """The firmware's blocks as built for ``params`` (unwired), by name."""
    from .systems.controllers import ControlDelay, ControllerInputs
    from .systems.estimators import (
        ComplementaryFilter,
        KalmanTiltFilter,
        WheelOdometry,
        kalman_tilt_gain,
    )
    from .systems.pi import WheelSpeedPi

    fw = params.firmware
    rp = params.robot
    pi_period = 1.0 / fw.pi_rate_hz
    imu_period = 1.0 / params.sensors.imu_rate_hz
    if fw.estimator == "complementary":
        tilt = ComplementaryFilter(imu_period, fw.complementary_time_constant, rp.equilibrium_tilt)
    else:
        L = kalman_tilt_gain(imu_period, fw.kalman_gyro_noise, fw.kalman_bias_walk,
                             fw.kalman_accel_angle_noise)
        tilt = KalmanTiltFilter(imu_period, L, rp.equilibrium_tilt)
    kp, ki = pi_gains
    return {
        "odometry": WheelOdometry(pi_period, fw.speed_filter_hz),
        "tilt_estimator": tilt,
        "supervisor": make_supervisor(params),
        "controller_inputs": ControllerInputs(controller.period, rp.equilibrium_tilt, rp.r),
        "controller": controller.make_law(),
        "compute_delay": ControlDelay(controller.delay_samples, controller.period),
        "wheel_speed_pi": WheelSpeedPi(kp, ki, pi_period, params.motor.voltage_limit),
    }


def make_supervisor(params: Params):
    """The firmware's safety supervisor as built for ``params`` (at the PI rate)."""
    from .systems.supervisor import SafetySupervisor

    rp = params.robot
    return SafetySupervisor(
        params.supervisor, rp.equilibrium_tilt, rp.r, params.battery.warning_cell_voltage,
        params.battery.cutoff_cell_voltage, 1.0 / params.firmware.pi_rate_hz,
        cells=params.battery.cells, imu_position=tuple(params.sensors.imu_position),
        accel_filter_hz=params.sensors.accel_filter_hz)


def fusable(params: Params, controller, law=None) -> str | None:
    """Why the firmware cannot run as one block, or None when it can.

    The fused block (:class:`~edubal_drake.systems.fused_firmware.FusedFirmware`) and the C
    firmware in its place run LTI and PID laws with the IMU and controller periods whole
    multiples of the PI period. ``law``: the law's system when the caller has built it already.
    """
    from .systems.fused_firmware import law_of
    from .systems.sampled import whole_multiple

    h = 1.0 / params.firmware.pi_rate_hz
    for name, period in (("sensors.imu_rate_hz", 1.0 / params.sensors.imu_rate_hz),
                         ("controller.rate_hz", controller.period)):
        if not whole_multiple(period, h):
            return f"{name}: its period is not a whole number of PI periods"
    if law_of(law if law is not None else controller.make_law()) is None:
        return "controller: only LTI and PID laws run as one block (fused or in C)"
    return None


def check_firmware_code(params: Params, designed, key: str = "firmware.code") -> None:
    """ParamsError in one line, naming ``key``, when ``params.firmware.code`` cannot run the
    ``designed`` controller: the C firmware runs LTI and PID laws at whole multiples of the PI
    period within its capacities (``firmware/edubal_fw.h``), and needs a C compiler the first
    time it is built. The firmware is built once here, so nothing fails later."""
    from .params import ParamsError

    code = params.firmware.code
    if code == "python":
        return
    from .design import motor_pi_gains
    from .systems.c_firmware import FirmwareBuildError

    fix = "use --firmware python" if key.startswith("--") else f"set {key}: python"
    reason = fusable(params, designed)
    if reason is not None:
        raise ParamsError(f"{key} {code}: the C firmware cannot run this controller ({reason}); "
                          f"{fix}")
    try:
        make_firmware(params, designed, motor_pi_gains(params))
    except FirmwareBuildError as err:
        raise ParamsError(str(err)) from None
    except ValueError as err:
        raise ParamsError(f"{key} {code}: {err}; {fix}") from None


def make_firmware(params: Params, controller, pi_gains: tuple[float, float],
                  fused: bool = False) -> Firmware:
    """Build the firmware diagram.

    Parameters
    ----------
    params : Params
        Robot, firmware and supervisor parameters.
    controller : DesignedController
        The balancing controller (:func:`edubal_drake.controllers.design_controller`): the
        firmware runs :class:`~edubal_drake.systems.controllers.ControllerInputs`, the law
        (subsystem ``controller``) and :class:`~edubal_drake.systems.controllers.ControlDelay`.
    pi_gains : (kp, ki)
        Wheel-speed PI gains [V s/rad, V/rad] (see
        :func:`edubal_drake.design.design_motor_pi`).
    fused : bool
        Run every block in one compiled sampled block (same ports and the same numbers; for
        fast simulation, see :func:`fusable`) instead of one Drake system per block.

    ``params.firmware.code`` chooses the code: ``"python"`` (these blocks, modular or fused),
    ``"c"`` / ``"c-double"`` (the C firmware of ``firmware/``, software in the loop, one block
    with the fused block's ports: :class:`~edubal_drake.systems.c_firmware.CFirmware`).
    """
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import MatrixGain, Multiplexer, PassThrough

    rp = params.robot
    blocks = _blocks(params, controller, pi_gains)
    builder = DiagramBuilder()
    if params.firmware.code != "python":
        return _make_fused(builder, params, controller, pi_gains, blocks, code=params.firmware.code)
    if fused:
        return _make_fused(builder, params, controller, pi_gains, blocks)
    inputs = {name: builder.AddNamedSystem(f"in_{name}", PassThrough(size))
              for name, size in firmware_input_sizes(params).items()}
    for name, system in inputs.items():
        builder.ExportInput(system.get_input_port(), name)

    odometry = builder.AddNamedSystem("odometry", blocks["odometry"])
    builder.Connect(inputs["wheel_angle"].get_output_port(), odometry.get_input_port())
    tilt = builder.AddNamedSystem("tilt_estimator", blocks["tilt_estimator"])
    builder.Connect(inputs["imu_accel"].get_output_port(), tilt.GetInputPort("imu_accel"))
    builder.Connect(inputs["imu_gyro"].get_output_port(), tilt.GetInputPort("imu_gyro"))

    supervisor = builder.AddNamedSystem("supervisor", blocks["supervisor"])
    builder.Connect(tilt.GetOutputPort("tilt"), supervisor.GetInputPort("tilt"))
    builder.Connect(odometry.get_output_port(), supervisor.GetInputPort("wheel"))
    for name in ("imu_accel", "battery_cell_voltage", "buttons"):
        builder.Connect(inputs[name].get_output_port(), supervisor.GetInputPort(name))

    enable = supervisor.GetOutputPort("enable")
    measured = builder.AddNamedSystem("controller_inputs", blocks["controller_inputs"])
    builder.Connect(odometry.get_output_port(), measured.GetInputPort("wheel"))
    builder.Connect(tilt.GetOutputPort("tilt"), measured.GetInputPort("tilt"))
    builder.Connect(inputs["command"].get_output_port(), measured.GetInputPort("command"))
    builder.Connect(enable, measured.GetInputPort("enable"))
    law = builder.AddNamedSystem("controller", blocks["controller"])
    builder.Connect(measured.GetOutputPort("y"), law.GetInputPort("y"))
    if law.HasInputPort("command"):
        builder.Connect(inputs["command"].get_output_port(), law.GetInputPort("command"))
    if law.HasInputPort("enable"):
        builder.Connect(enable, law.GetInputPort("enable"))
    delay = builder.AddNamedSystem("compute_delay", blocks["compute_delay"])
    builder.Connect(law.GetOutputPort("wheel_speed_ref"), delay.GetInputPort("u"))
    builder.Connect(enable, delay.GetInputPort("enable"))

    # Per-wheel speed references: u -+ yaw_rate * track / (2 r) (left wheel on +y).
    mux = builder.AddNamedSystem("speed_ref_mux", Multiplexer([1, 4]))
    builder.Connect(delay.GetOutputPort("wheel_speed_ref"), mux.get_input_port(0))
    builder.Connect(inputs["command"].get_output_port(), mux.get_input_port(1))
    yaw = rp.track_width / (2 * rp.r)
    mixer = builder.AddNamedSystem("speed_ref_mixer", MatrixGain(np.array(
        [[1.0, 0, 0, 0, -yaw], [1.0, 0, 0, 0, yaw]])))
    builder.Connect(mux.get_output_port(), mixer.get_input_port())

    pi = builder.AddNamedSystem("wheel_speed_pi", blocks["wheel_speed_pi"])
    builder.Connect(mixer.get_output_port(), pi.GetInputPort("wheel_speed_ref"))
    wheel_speeds = builder.AddNamedSystem("wheel_speeds", MatrixGain(np.eye(6)[3:5]))
    builder.Connect(odometry.get_output_port(), wheel_speeds.get_input_port())
    builder.Connect(wheel_speeds.get_output_port(), pi.GetInputPort("wheel_speed"))
    builder.Connect(supervisor.GetOutputPort("enable"), pi.GetInputPort("enable"))

    builder.ExportOutput(pi.GetOutputPort("motor_voltage"), "motor_voltage")
    builder.ExportOutput(supervisor.GetOutputPort("status"), "status")
    builder.ExportOutput(measured.GetOutputPort("estimated_state"), "estimated_state")
    builder.ExportOutput(tilt.GetOutputPort("tilt"), "tilt")
    builder.ExportOutput(delay.GetOutputPort("wheel_speed_ref"), "wheel_speed_ref")
    diagram = builder.Build()
    diagram.set_name("edubal_firmware")
    return Firmware(diagram, controller, pi_gains)


def _make_fused(builder, params: Params, controller, pi_gains, blocks: dict,
                code: str = "python") -> Firmware:
    """The fused firmware diagram (see :func:`make_firmware`): the same ports; ``code`` "c" or
    "c-double" puts the C firmware in the block's place."""
    from pydrake.systems.primitives import Demultiplexer, Multiplexer

    from .systems.fused_firmware import OUTPUT_SIZES, FusedFirmware

    reason = fusable(params, controller, blocks["controller"])
    if reason is not None:
        what = "fused firmware" if code == "python" else f"firmware.code {code}"
        raise ValueError(f"{what}: {reason}")
    rp = params.robot
    options = {"yaw_gain": rp.track_width / (2 * rp.r), "cells": params.battery.cells}
    if code == "python":
        block = FusedFirmware.from_blocks(blocks, **options)
    else:
        from .systems.c_firmware import CFirmware

        block = CFirmware.from_blocks(blocks, **options,
                                      precision="float" if code == "c" else "double")
    block = builder.AddNamedSystem("fused_firmware", block)
    names = ("wheel_angle", "imu_accel", "imu_gyro", "battery_cell_voltage", "buttons", "command")
    sizes = firmware_input_sizes(params)
    mux = builder.AddNamedSystem("fused_inputs", Multiplexer([sizes[n] for n in names]))
    builder.Connect(mux.get_output_port(), block.get_input_port())
    for name in FIRMWARE_INPUTS:
        builder.ExportInput(mux.get_input_port(names.index(name)), name)
    demux = builder.AddNamedSystem("fused_outputs", Demultiplexer(list(OUTPUT_SIZES.values())))
    builder.Connect(block.get_output_port(), demux.get_input_port())
    for k, name in enumerate(OUTPUT_SIZES):
        builder.ExportOutput(demux.get_output_port(k), name)
    diagram = builder.Build()
    diagram.set_name("edubal_firmware")
    return Firmware(diagram, controller, pi_gains)
