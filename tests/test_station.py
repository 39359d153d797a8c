"""The station: plants against closed-form mechanics and against each other, sensors, ports."""

from __future__ import annotations

import math

import numpy as np
import pytest

from edubal_drake.params import Params, replace
from edubal_drake.station import BUTTON_COUNT, TRUE_STATE_NAMES, StationOptions, make_station

EQ = Params().robot.equilibrium_tilt


def free_run(params: Params, kind: str, theta0: float, duration: float, voltage=(0.0, 0.0)):
    from pydrake.systems.analysis import Simulator

    station = make_station(params, StationOptions(plant=kind, initial_theta=theta0))
    context = station.diagram.CreateDefaultContext()
    station.set_initial_state(context)
    station.diagram.GetInputPort("motor_voltage").FixValue(context, list(voltage))
    sim = Simulator(station.diagram, context)
    station.configure_simulator(sim)
    out = []
    for t in np.arange(0.0, duration + 1e-9, 0.05):
        sim.AdvanceTo(t)
        out.append(station.diagram.GetOutputPort("true_state").Eval(context).copy())
    return station, context, np.array(out)


def test_ports():
    station = make_station(Params())
    d = station.diagram
    sizes = {"wheel_angle": 2, "imu_accel": 3, "imu_gyro": 3, "battery_cell_voltage": 3,
             "buttons": BUTTON_COUNT, "true_state": len(TRUE_STATE_NAMES)}
    for name, size in sizes.items():
        assert d.GetOutputPort(name).size() == size
    assert d.GetInputPort("motor_voltage").size() == 2


def test_rolling_and_contact_plants_agree_while_falling():
    """Coupler-constrained rolling and friction contact give the same fall (no slip at mu 0.9)."""
    th = EQ + math.radians(2)
    _, _, rolling = free_run(Params(), "rolling", th, 0.5)
    _, _, contact = free_run(Params(), "contact", th, 0.5)
    i = TRUE_STATE_NAMES.index
    for name in ("theta", "x", "phi_left", "theta_dot"):
        assert rolling[:, i(name)] == pytest.approx(contact[:, i(name)], abs=2e-3 + 1e-2 * np.abs(
            rolling[:, i(name)]).max()), name


def test_rolling_plant_initial_fall_acceleration_closed_form():
    """theta_dd at rest from the Lagrangian with wheel and reflected rotor inertia:
    M = [[m + m_w + J_w/r^2 + J_R/r^2, m l c - J_R/r], [m l c - J_R/r, m l^2 + I + J_R]],
    Q = (0, m g l sin(dtheta)); both wheels' masses m_w, inertias J_w, rotors J_R = 2 N^2 J_rotor.
    The plant alone (no motor torque), one 10 us step: the back-EMF joint damping acts on the
    velocity only, so over so short a step from rest it changes the result by < 0.1 %."""
    from pydrake.multibody.parsing import Parser
    from pydrake.multibody.plant import MultibodyPlant

    from edubal_drake.plant import render_urdf

    p = Params()
    rp = p.robot
    d = math.radians(3.0)
    m, l, r, g, I = rp.m, rp.l, rp.r, rp.g, rp.pitch_inertia
    mw = 2 * rp.wheel_mass
    Jw = mw * r**2 / 2
    JR = 2 * p.motor.reflected_inertia
    M = np.array([[m + mw + Jw / r**2 + JR / r**2, m * l * math.cos(d) - JR / r],
                  [m * l * math.cos(d) - JR / r, m * l**2 + I + JR]])
    qdd = np.linalg.solve(M, [0.0, m * g * l * math.sin(d)])

    h = 1e-5
    plant = MultibodyPlant(time_step=h)
    Parser(plant).AddModelsFromString(render_urdf(p, "rolling"), "urdf")
    plant.AddCouplerConstraint(plant.GetJointByName("x"), plant.GetJointByName("psi"), r, 0.0)
    plant.Finalize()
    context = plant.CreateDefaultContext()
    psi = EQ + d  # phi = 0: theta = psi
    plant.GetJointByName("x").set_translation(context, r * psi)
    plant.GetJointByName("psi").set_angle(context, psi)
    plant.get_actuation_input_port().FixValue(context, [0.0])
    from pydrake.systems.analysis import Simulator

    Simulator(plant, context).AdvanceTo(h)
    v = plant.GetVelocities(context)
    x_d, psi_d, phi_d = (v[plant.GetJointByName(name).velocity_start()] for name in ("x", "psi", "phi"))
    assert (psi_d - phi_d) / h == pytest.approx(qdd[1], rel=0.01)  # theta_dd
    assert x_d / h == pytest.approx(qdd[0], rel=0.01)  # p_dd
    # Rolling without slip, up to the compliance of SAP's near-rigid coupler constraint.
    assert x_d == pytest.approx(r * psi_d, rel=2e-3)


def test_imu_at_rest_measures_gravity_and_bias():
    from pydrake.systems.analysis import Simulator

    params = replace(Params(), **{"sensors.gyro_bias": [0.0, 0.01, 0.0]})
    from pydrake.common import RandomGenerator

    station = make_station(params, StationOptions(plant="contact"))
    context = station.diagram.CreateDefaultContext()
    # A random context, as simulations set one (the IMU noise itself is seeded by
    # params.sensors.noise_seed).
    station.diagram.SetRandomContext(context, RandomGenerator(params.sensors.noise_seed))
    station.set_initial_state(context)
    station.diagram.GetInputPort("motor_voltage").FixValue(context, [0.0, 0.0])
    sim = Simulator(station.diagram, context)
    accel, gyro = [], []
    for t in np.arange(0.001, 0.4, 0.001):  # the robot is at its equilibrium: it stays put
        sim.AdvanceTo(t)
        accel.append(station.diagram.GetOutputPort("imu_accel").Eval(context).copy())
        gyro.append(station.diagram.GetOutputPort("imu_gyro").Eval(context).copy())
    accel, gyro = np.array(accel[50:]), np.array(gyro[50:])
    g = params.robot.g
    assert accel.mean(axis=0) == pytest.approx([-g * math.sin(EQ), 0, g * math.cos(EQ)], abs=0.05)
    assert gyro.mean(axis=0) == pytest.approx([0.0, 0.01, 0.0], abs=2e-3)
    # White noise from the sample-to-sample differences (std of a difference is sqrt(2) sigma),
    # which leaves out the slow start of the fall from the unstable equilibrium.
    noise = np.diff(gyro, axis=0).std(axis=0) / math.sqrt(2)
    assert noise == pytest.approx([params.sensors.gyro_noise_std] * 3, rel=0.2)


def test_encoders_are_quantized():
    params = replace(Params(), **{"sensors.encoder_counts_per_rev": 360.0})
    station, context, _ = free_run(params, "rolling", EQ + 0.05, 0.3)
    angles = station.diagram.GetOutputPort("wheel_angle").Eval(context)
    q = 2 * math.pi / 360.0
    assert np.allclose(angles / q, np.round(angles / q))


def test_bad_station_options():
    with pytest.raises(ValueError, match="plant"):
        make_station(Params(), StationOptions(plant="hover"))
    with pytest.raises(ValueError, match="button"):
        make_station(Params(), StationOptions(button_presses=[(0.0, 1.0, 7)]))


@pytest.mark.parametrize("scenario", ["paper-fig7", "siso-step"])
def test_trajectories_converge_in_the_plant_time_step(scenario):
    """The paper scenarios with the plant stepped at 1 ms and at 0.25 ms: theta, phi and the
    position differ by less than 2 % RMS of their excursion (the back-EMF is continuous, the
    firmware acts within its sample, so nothing depends on the plant step but the integration)."""
    import dataclasses as dc

    from edubal_drake.params import copy_params
    from edubal_drake.scenarios import _simulate, get_scenario

    sc = get_scenario(scenario)
    runs = {}
    for h in (1e-3, 0.25e-3):
        p = copy_params(Params())
        sc.configure(p)
        p.validate()
        runs[h] = _simulate(dc.replace(sc, duration=4.0), p, sc.default_controller(), 4.0, None,
                           time_step=h)
    for signal in ("theta", "phi_left", "x"):
        coarse, fine = runs[1e-3].get(signal), runs[0.25e-3].get(signal)
        spread = np.sqrt(np.mean((fine - fine.mean()) ** 2))
        assert np.sqrt(np.mean((coarse - fine) ** 2)) < 0.02 * spread, signal


@pytest.mark.slow
def test_the_margin_edge_does_not_depend_on_the_integration_step():
    """The balancing loop at 1.05x its upper gain margin at the voltage (the as-run model's):
    the growth rate of its fast oscillation is the same at 1 ms and 0.25 ms integration steps
    (within 2 %), and positive. (With the former SAP coupler plant it went from -2.0 to +2.4 1/s.)"""
    from edubal_drake.analysis.margins import broken_loop_margins
    from edubal_drake.analysis.models.as_run import as_run_model
    from edubal_drake.controllers import design_controller

    from .test_as_run import PAPER_LQR, _oscillation_growth, _quiet_params, _simulate_tilt

    params = _quiet_params(**{"motor.voltage_limit": 1e4})
    gains = design_controller(PAPER_LQR, params)
    edge = broken_loop_margins(as_run_model(params, gains).broken("plant input")).gain_margin_upper
    rates = [_oscillation_growth(_simulate_tilt(params, PAPER_LQR, math.radians(0.5), 2.0,
                                                time_step=h, gain=1.05 * edge), params)
             for h in (1e-3, 0.25e-3)]
    assert rates[0] > 0
    assert rates[1] == pytest.approx(rates[0], rel=0.02)
