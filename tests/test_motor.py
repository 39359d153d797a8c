"""DC gearmotors: the identified free response, saturation, backlash, identification."""

from __future__ import annotations

import numpy as np
import pytest

from edubal_drake.identify import identify_first_order
from edubal_drake.params import Params, replace


def lifted_wheels(params: Params, voltage_fn, duration: float, dt: float = 1e-3):
    """The full robot welded in the air, both motors driven by ``voltage_fn(t)``.

    Returns times, voltages, wheel speeds (left) and gearbox offsets from a
    Drake simulation of the URDF plant (wheel + reflected rotor inertia) and
    the ``Gearmotors`` system.
    """
    from pydrake.math import RigidTransform
    from pydrake.multibody.parsing import Parser
    from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlantConfig
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import LogVectorOutput, MatrixGain, TrajectorySource
    from pydrake.trajectories import PiecewisePolynomial

    from edubal_drake.plant import render_urdf
    from edubal_drake.systems.motor import Gearmotors

    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlant(MultibodyPlantConfig(time_step=dt), builder)
    Parser(plant).AddModelsFromString(render_urdf(params, "full"), "urdf")
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("body"), RigidTransform([0, 0, 0.5]))
    plant.Finalize()
    joints = [plant.GetJointByName(f"{s}_wheel_joint") for s in ("left", "right")]
    select = np.zeros((2, plant.num_multibody_states()))
    for k, j in enumerate(joints):
        select[k, plant.num_positions() + j.velocity_start()] = 1
    speeds = builder.AddSystem(MatrixGain(select))
    builder.Connect(plant.get_state_output_port(), speeds.get_input_port())
    wheel_inertia = params.robot.wheel_mass * params.robot.r**2 / 2
    motors = builder.AddSystem(Gearmotors(params.motor, wheel_inertia, dt))
    t = np.arange(0, duration + dt, dt)
    u = np.array([voltage_fn(ti) for ti in t])
    source = builder.AddSystem(TrajectorySource(
        PiecewisePolynomial.ZeroOrderHold(t, np.vstack([u, u]))))
    builder.Connect(source.get_output_port(), motors.GetInputPort("motor_voltage"))
    builder.Connect(speeds.get_output_port(), motors.GetInputPort("wheel_speed"))
    order = [plant.GetJointActuatorByName(n).input_start() for n in ("left_motor", "right_motor")]
    to_plant = builder.AddSystem(MatrixGain(np.eye(2)[order].T))
    builder.Connect(motors.GetOutputPort("wheel_torque"), to_plant.get_input_port())
    builder.Connect(to_plant.get_output_port(), plant.get_actuation_input_port())
    log_speed = LogVectorOutput(speeds.get_output_port(), builder, dt)
    log_gap = LogVectorOutput(motors.GetOutputPort("gearbox_output_angle_offset"), builder, dt)
    log_u = LogVectorOutput(source.get_output_port(), builder, dt)
    diagram = builder.Build()
    sim = Simulator(diagram)
    sim.AdvanceTo(duration)
    ctx = sim.get_context()
    lu, ls, lg = (log.FindLog(ctx) for log in (log_u, log_speed, log_gap))
    return ls.sample_times(), lu.data()[0], ls.data()[0], lg.data()[0]


def steps(t: float) -> float:
    levels = [0.0, 3.0, 6.0, -4.0, 9.0, 0.0, 12.0, 2.0]
    return levels[min(int(t / 0.25), len(levels) - 1)]


def test_free_response_is_the_identified_model():
    """Voltage steps on the lifted robot, fitted: gain 2.6 rad/s/V, tau 0.038 s (paper Eq. 5)."""
    params = replace(Params(), **{"motor.backlash_deg": 0.0})
    t, u, w, _ = lifted_wheels(params, steps, 2.0)
    # The motor applies the voltage of the previous sample (one-step delay): align.
    fit = identify_first_order(t[1:], u[:-1], w[1:])
    assert fit.gain == pytest.approx(2.6, rel=0.01)
    assert fit.tau == pytest.approx(0.038, rel=0.05)


def test_identification_on_noisy_motor_data():
    """The paper's procedure: step sequence, noisy speed measurement, least squares."""
    params = replace(Params(), **{"motor.backlash_deg": 0.0})
    t, u, w, _ = lifted_wheels(params, steps, 2.0)
    rng = np.random.default_rng(7)
    noisy = w + rng.normal(0.0, 0.3, size=w.shape)
    fit = identify_first_order(t[1:], u[:-1], noisy[1:])
    assert fit.gain == pytest.approx(2.6, rel=0.02)
    assert fit.tau == pytest.approx(0.038, rel=0.08)


def test_voltage_saturates_at_the_limit():
    params = replace(Params(), **{"motor.backlash_deg": 0.0})
    _, _, w, _ = lifted_wheels(params, lambda t: 50.0, 0.5)
    assert w[-1] == pytest.approx(2.6 * 12.0, rel=0.01)  # 12 V, not 50 V


def test_backlash_gap_is_traversed_on_reversal():
    params = replace(Params(), **{"motor.backlash_deg": 2.0})
    half = np.radians(2.0) / 2
    t, _, w, gap = lifted_wheels(params, lambda t: 6.0 if t < 0.3 else -6.0, 0.6)
    before = t < 0.3
    assert np.allclose(gap[before], half)  # pushing on the + flank
    assert gap[-1] == pytest.approx(-half)  # ends on the - flank
    crossing = (gap > -half + 1e-9) & (gap < half - 1e-9)
    assert crossing.any()
    # While the gearbox output crosses the gap no torque reaches the wheel: it coasts.
    idx = np.flatnonzero(crossing)
    assert np.ptp(w[idx[0] + 1: idx[-1]]) < 0.05 * abs(w[idx[0]])


def test_derived_constants():
    from edubal_drake.systems.motor import motor_constants

    p = Params()
    J = p.robot.wheel_mass * p.robot.r**2 / 2
    c = motor_constants(p.motor, J)
    assert c.k == pytest.approx(1 / 2.6)
    # tau = J R / k^2 by construction; stall torque at 12 V is k 12 / R.
    assert c.J * c.R / c.k**2 == pytest.approx(0.038)
    # Stall torque [N m]: plausible for a 30:1 gearmotor (paper: 0.18 N m at maximum efficiency).
    assert 0.3 < c.k * 12 / c.R < 1.5


def test_free_wheel_follows_g_em_in_closed_form():
    """Voltage steps on the lifted robot at a 0.1 ms plant step: the wheel speed is the
    identified G_EM = 2.6 / (0.038 s + 1) to 1 % of its range (exact first-order response)."""
    params = replace(Params(), **{"motor.backlash_deg": 0.0})
    dt = 1e-4
    t, u, w, _ = lifted_wheels(params, steps, 1.5, dt=dt)
    expected = np.zeros_like(w)
    for k in range(1, len(t)):  # exact ZOH solution of tau w_dot = 2.6 U - w
        a = np.exp(-dt / 0.038)
        expected[k] = a * expected[k - 1] + (1 - a) * 2.6 * u[k - 1]
    assert np.max(np.abs(w - expected)) < 0.01 * np.ptp(expected)


def test_station_servo_is_the_papers_pi_loop_not_its_first_order_model():
    """The firmware's 1 kHz PI with its speed filter on the free wheel follows the continuous
    PI loop on G_EM (python-control) to 3 % RMS of the step, and reaches 63 % in a fifth of the
    paper's t_EM: the first-order servo is the paper's approximation (docs/modeling.md)."""
    from edubal_drake.analysis.servo_response import (
        continuous_pi_step,
        first_order_step,
        rise_time,
        wheel_servo_step,
    )

    params = Params()
    run = wheel_servo_step(params, step=5.0)
    pi = continuous_pi_step(params, run.t, step=5.0)
    first = first_order_step(params, run.t, step=5.0)
    assert np.sqrt(np.mean((run.speed - pi) ** 2)) < 0.03 * 5.0
    assert np.sqrt(np.mean((run.speed - first) ** 2)) > 0.15 * 5.0
    assert rise_time(run.t, run.speed, 5.0) < 0.2 * params.servo.t_em
    assert run.speed[-1] == pytest.approx(5.0, rel=0.01)  # integral action: K = 1
