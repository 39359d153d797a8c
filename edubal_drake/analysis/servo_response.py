"""The wheel-speed servo as the firmware runs it, against the paper's first-order servo.

The paper identifies the motor as ``G_EM = 2.6 / (0.038 s + 1)`` (Eq. 5),
closes a PI speed loop placed by poles (a dominant pole for 0.5 s settling,
natural frequency 30 1/s) and then models the closed loop as the first-order
lag ``K / (t_EM s + 1)``, ``t_EM = 0.0994 s`` (Eq. 6). The PI's zero sits next
to its dominant pole, so most of the step response follows the fast pole:
the first-order lag is the paper's approximation, the PI loop what the robot
runs. :func:`wheel_servo_step` simulates the firmware's own blocks (odometry
with its speed filter, the 1 kHz PI, the motor model with the voltage limit)
on a free wheel in Drake; :func:`continuous_pi_step` is the same PI on G_EM in
continuous time (python-control), :func:`first_order_step` the paper's model.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..params import Params

__all__ = ["ServoStep", "wheel_servo_step", "continuous_pi_step", "first_order_step",
           "rise_time"]


@dataclass
class ServoStep:
    """A step response of the wheel speed: times [s], reference and speed [rad/s]."""

    t: np.ndarray
    reference: np.ndarray
    speed: np.ndarray


def wheel_servo_step(params: Params, step: float = 5.0, duration: float = 0.6,
                     log_period: float = 1e-3) -> ServoStep:
    """The firmware's PI speed loop on a free wheel (the robot held in the air), in Drake.

    The wheel is the identified motor load: J w_dot = (k / R) U - b w, J the
    wheel plus reflected rotor inertia, b the back-EMF damping (continuous);
    the voltage is held by the motors between the PI's samples.
    """
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import (
        ConstantVectorSource,
        LinearSystem,
        LogVectorOutput,
        MatrixGain,
        ZeroOrderHold,
    )

    from ..design import motor_pi_for
    from ..systems.estimators import WheelOdometry
    from ..systems.motor import Gearmotors
    from ..systems.pi import WheelSpeedPi

    p = params
    J = p.robot.wheel_inertia + p.motor.reflected_inertia
    b = p.back_emf_damping
    h = 1.0 / p.firmware.pi_rate_hz
    pi = motor_pi_for(p)
    builder = DiagramBuilder()
    # Two free wheels, state (angle, speed) each: x_dot = A x + B torque.
    A = np.kron(np.eye(2), [[0.0, 1.0], [0.0, -b / J]])
    B = np.kron(np.eye(2), [[0.0], [1.0 / J]])
    wheels = builder.AddSystem(LinearSystem(A, B, np.eye(4), np.zeros((4, 2))))
    angles = builder.AddSystem(MatrixGain(np.eye(4)[[0, 2]]))
    speeds = builder.AddSystem(MatrixGain(np.eye(4)[[1, 3]]))
    builder.Connect(wheels.get_output_port(), angles.get_input_port())
    builder.Connect(wheels.get_output_port(), speeds.get_input_port())
    motors = builder.AddSystem(Gearmotors(p.motor, p.robot.wheel_inertia, period=h))
    builder.Connect(speeds.get_output_port(), motors.GetInputPort("wheel_speed"))
    builder.Connect(motors.GetOutputPort("wheel_torque"), wheels.get_input_port())
    odometry = builder.AddSystem(WheelOdometry(h, p.firmware.speed_filter_hz))
    builder.Connect(angles.get_output_port(), odometry.get_input_port())
    controller = builder.AddSystem(WheelSpeedPi(pi.kp, pi.ki, h, p.motor.voltage_limit))
    pick = builder.AddSystem(MatrixGain(np.eye(6)[3:5]))
    builder.Connect(odometry.get_output_port(), pick.get_input_port())
    builder.Connect(pick.get_output_port(), controller.GetInputPort("wheel_speed"))
    ref = builder.AddSystem(ConstantVectorSource([step, step]))
    builder.Connect(ref.get_output_port(), controller.GetInputPort("wheel_speed_ref"))
    enable = builder.AddSystem(ConstantVectorSource([1.0]))
    builder.Connect(enable.get_output_port(), controller.GetInputPort("enable"))
    hold = builder.AddSystem(ZeroOrderHold(h, 2))
    builder.Connect(controller.get_output_port(), hold.get_input_port())
    builder.Connect(hold.get_output_port(), motors.GetInputPort("motor_voltage"))
    log = LogVectorOutput(speeds.get_output_port(), builder, log_period)
    diagram = builder.Build()
    simulator = Simulator(diagram)
    simulator.AdvanceTo(duration)
    data = log.FindLog(simulator.get_context())
    t = data.sample_times()
    return ServoStep(t, np.full_like(t, step), data.data()[0].copy())


def continuous_pi_step(params: Params, t: np.ndarray, step: float = 5.0) -> np.ndarray:
    """The PI on G_EM in continuous time (python-control), no sampling, no speed filter."""
    import control

    from ..design import motor_pi_for

    pi = motor_pi_for(params)
    C = control.tf([pi.kp, pi.ki], [1, 0])
    G = control.tf([params.motor.gain], [params.motor.tau, 1])
    return step * np.squeeze(control.step_response(control.feedback(C * G, 1), T=t).outputs)


def first_order_step(params: Params, t: np.ndarray, step: float = 5.0) -> np.ndarray:
    """The paper's servo K / (t_EM s + 1) (Eq. 6)."""
    K, tau = params.servo.K, params.servo.t_em
    return step * K * (1.0 - np.exp(-t / tau))


def rise_time(t: np.ndarray, y: np.ndarray, final: float, fraction: float = 1 - np.exp(-1)) -> float:
    """First time y reaches ``fraction`` of ``final`` (63 % by default) [s]."""
    idx = np.flatnonzero(y >= fraction * final)
    return float(t[idx[0]]) if idx.size else float("nan")
