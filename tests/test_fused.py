"""The fused station and firmware against the modular diagrams they replace for speed.

The reference is the modular loop (one Drake system per part, the rolling plant
integrated by Drake's RK3). The fused loop must give the same trajectories, to the
last bit, on every logged signal: over the paper scenarios (noise off, and with the
sensor noise), other controller types, the chaotic backlash cycle and a finer time step.
"""

from __future__ import annotations

import dataclasses as dc
import math
from pathlib import Path

import numpy as np
import pytest

from edubal_drake.closed_loop import build_closed_loop, simulate
from edubal_drake.controllers import Lqr
from edubal_drake.params import Params, copy_params
from edubal_drake.scenarios import get_scenario
from edubal_drake.station import StationOptions

REPO = Path(__file__).resolve().parents[1]
TOLERANCE = 0.0  # bit for bit


def _quiet(params: Params) -> Params:
    params = copy_params(params)
    params.sensors.accel_noise_std = 0.0
    params.sensors.gyro_noise_std = 0.0
    return params


def _both(params, controller, options, commands, duration):
    runs = {}
    for fused in (False, True):
        loop = build_closed_loop(params, controller, options, commands, fused=fused)
        runs[fused] = (loop.fused, simulate(loop, duration))
    return runs


def _max_differences(a, b) -> dict:
    n = min(len(a.time), len(b.time))
    assert abs(len(a.time) - len(b.time)) <= 1
    return {name: float(np.max(np.abs(a.signals[name][:n] - b.signals[name][:n])))
            for name in a.signals}


def _assert_same(runs, expect_parts=("station", "firmware")):
    assert runs[False][0] == ()
    assert runs[True][0] == expect_parts
    diff = _max_differences(runs[False][1], runs[True][1])
    worst = max(diff, key=diff.get)
    assert diff[worst] <= TOLERANCE, f"{worst} differs by {diff[worst]:.2e}"
    # The runs did something: the robot moved.
    assert np.ptp(runs[False][1].get("theta")) > 1e-3


def _scenario_case(name: str, duration: float):
    scenario = get_scenario(name)
    params = copy_params(Params())
    scenario.configure(params)
    return (_quiet(params), scenario.default_controller(), scenario.station(params),
            scenario.command_schedule(), duration)


@pytest.mark.parametrize("name", ["paper-fig7", "siso-step", "push", "low-battery", "backlash"])
def test_fused_loop_reproduces_the_modular_loop_on_the_paper_scenarios(name):
    # Long enough for each scenario's event: the siso step at 1 s, the push at 1 s.
    _assert_same(_both(*_scenario_case(name, 2.5)))


@pytest.mark.parametrize("name", ["push", "backlash"])
def test_fused_loop_reproduces_the_modular_loop_with_sensor_noise(name):
    """Noise on: both stations draw the same counter-based noise (sensors.ImuNoise)."""
    params, controller, options, commands, duration = _scenario_case(name, 2.5)
    noisy = copy_params(Params())
    get_scenario(name).configure(noisy)
    assert noisy.sensors.gyro_noise_std > 0
    _assert_same(_both(noisy, controller, options, commands, duration))


def test_rolling_body_motion_is_the_plants_kinematics():
    """The body's pose and velocity the disturbance callable gets, against the rolling plant's
    own forward kinematics at random states."""
    from edubal_drake.rolling import make_rolling_dynamics
    from edubal_drake.station import rolling_body_motion

    params = Params()
    dyn = make_rolling_dynamics(params)
    plant, context = dyn.plant, dyn.plant.CreateDefaultContext()
    body = plant.GetBodyByName("body")
    rng = np.random.default_rng(3)
    for _ in range(5):
        s = rng.normal(size=4)
        plant.SetPositions(context, dyn.T @ s[:2])
        plant.SetVelocities(context, dyn.T @ s[2:])
        X, V = rolling_body_motion(s, params.robot.r)
        np.testing.assert_allclose(X.GetAsMatrix4(),
                                   plant.EvalBodyPoseInWorld(context, body).GetAsMatrix4(),
                                   atol=1e-12)
        np.testing.assert_allclose(V.get_coeffs(),
                                   plant.EvalBodySpatialVelocityInWorld(context, body).get_coeffs(),
                                   atol=1e-12)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["paper-fig7", "siso-step", "push", "low-battery", "backlash"])
def test_fused_loop_reproduces_the_modular_loop_over_whole_scenarios(name):
    _assert_same(_both(*_scenario_case(name, get_scenario(name).duration)))


@pytest.mark.parametrize("controller_file", ["pid.yaml", "lqg_observer.yaml",
                                             "lead_transfer_function.yaml", "dlqr4_delay.yaml"])
def test_fused_loop_reproduces_other_controller_types(controller_file):
    """A PID, an observer (law with state), a transfer function, a delayed dLQR; with drive
    and yaw commands, the complementary filter and the default backlash."""
    from edubal_drake.controllers import load_controller

    params = _quiet(Params())
    params.supervisor.start_armed = True
    params.firmware.estimator = "complementary"
    controller = load_controller(REPO / "examples" / "controllers" / controller_file)
    options = StationOptions(initial_theta=params.robot.equilibrium_tilt + math.radians(4))
    commands = [(0.0, [0, 0, 0, 0]), (0.8, [0, 0, 0.2, 1.0]), (1.6, [0.01, 0.05, 0, -0.5])]
    _assert_same(_both(params, controller, options, commands, 2.4))


def test_fused_loop_reproduces_a_finer_station_step_and_a_slower_controller():
    """Station at 0.25 ms under the 1 kHz firmware; the controller at 100 Hz."""
    params = _quiet(Params())
    params.supervisor.start_armed = True
    params.motor.backlash_deg = 0.0
    options = StationOptions(time_step=2.5e-4,
                             initial_theta=params.robot.equilibrium_tilt + math.radians(3))
    _assert_same(_both(params, Lqr(type="lqr4", rate_hz=100.0), options, None, 1.5))


@pytest.mark.parametrize("controller_file", ["lqg_observer.yaml", "pid.yaml"])
def test_fused_loop_reproduces_the_backlash_limit_cycle(controller_file):
    """With backlash the loop's limit cycle is chaotic: any difference in the last bit would
    grow until the trajectories part. They do not: the fused loop does the modular loop's
    arithmetic (the same expression tree, Runge-Kutta sums and step lengths)."""
    from edubal_drake.controllers import load_controller

    params = _quiet(Params())
    params.supervisor.start_armed = True
    params.motor.backlash_deg = 1.0
    controller = load_controller(REPO / "examples" / "controllers" / controller_file)
    runs = _both(params, controller, StationOptions(), None, 6.0)
    _assert_same(runs)
    late = runs[False][1].time > 2.0
    assert np.std(runs[False][1].get("voltage_left")[late]) > 0.05  # there is a cycle


def test_fused_loop_keeps_the_supervisor_reactions():
    """A fall trips the angle limiter at the same sample in both (and the motors go off)."""
    params = _quiet(Params())
    params.supervisor.start_armed = True
    options = StationOptions(initial_theta=params.robot.equilibrium_tilt + math.radians(3),
                             disturbance=lambda t, X, V: (np.zeros(3), np.array(
                                 [25.0 if 0.2 <= t < 0.4 else 0.0, 0, 0]), np.array([0, 0, 0.12])))
    runs = _both(params, Lqr(type="lqr4"), options, None, 1.0)
    for fused in (False, True):
        result = runs[fused][1]
        assert result.get("fault_angle").max() == 1.0
    diff = _max_differences(runs[False][1], runs[True][1])
    assert max(diff.values()) <= TOLERANCE


def test_what_cannot_be_fused_stays_modular():
    from edubal_drake.controllers import load_controller

    params = Params()
    python_law = load_controller(REPO / "examples" / "controllers" / "python_filtered_rate.yaml")
    loop = build_closed_loop(params, python_law, StationOptions(), fused=True)
    assert loop.fused == ("station",)
    loop = build_closed_loop(params, Lqr(type="lqr4"), StationOptions(plant="contact"), fused=True)
    assert loop.fused == ("firmware",)
    odd = copy_params(params)
    odd.sensors.imu_rate_hz = 300.0
    loop = build_closed_loop(odd, Lqr(type="lqr4"), StationOptions(), fused=True)
    assert loop.fused == ()


def test_rolling_kernel_source_is_generated_from_the_plant():
    """The committed kernel module is what the generator prints from the symbolic plant."""
    from edubal_drake.rolling_kernel import generate_source

    committed = (REPO / "edubal_drake" / "systems" / "_rolling_equations.py").read_text()
    assert generate_source() == committed, ("regenerate: python -m edubal_drake.rolling_kernel > "
                                            "edubal_drake/systems/_rolling_equations.py")


def _other_robot(rng) -> Params:
    """A robot with other mass, COM height, radius, gravity, IMU place, rotor and motor."""
    params = Params()
    params.robot.m *= rng.uniform(0.6, 1.6)
    params.robot.l *= rng.uniform(0.5, 1.5)
    params.robot.r *= rng.uniform(0.8, 1.3)
    params.robot.g *= rng.uniform(0.2, 1.2)
    params.sensors.imu_position = list(rng.uniform(-0.05, 0.1, 3))
    params.motor.rotor_inertia *= rng.uniform(0.5, 2.0)
    params.motor.tau *= rng.uniform(0.7, 1.3)
    return params


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_rolling_kernel_matches_the_symbolic_plant_of_other_robots(seed):
    """The parametric kernels against Drake's evaluation of the numeric symbolic plant of a
    robot with other mass, COM, radius, gravity, IMU place and motor."""
    from pydrake.symbolic import Evaluate

    from edubal_drake.rolling import make_rolling_dynamics, rolling_parameters
    from edubal_drake.rolling_kernel import kernels

    rng = np.random.default_rng(seed)
    params = _other_robot(rng)
    dyn = make_rolling_dynamics(params)
    p = rolling_parameters(params)
    k = kernels()
    s_vars, u_vars, a_vars = dyn.variables
    xidd, accel = dyn.expressions
    for _ in range(5):
        s, u, a = rng.normal(size=4), rng.normal(size=6), rng.normal(size=2)
        env = dict(zip(np.concatenate([s_vars, u_vars]), np.concatenate([s, u])))
        expected = Evaluate(xidd.reshape(-1, 1), env)[:, 0]
        np.testing.assert_allclose(k.acceleration(s, u, p, np.zeros(2)), expected,
                                   rtol=1e-10, atol=1e-10)
        env = {**dict(zip(s_vars, s)), **dict(zip(a_vars, a))}
        expected = Evaluate(accel.reshape(-1, 1), env)[:, 0]
        np.testing.assert_allclose(k.specific_force(s, a, p, np.zeros(3)), expected,
                                   rtol=1e-10, atol=1e-10)


def test_fused_noise_is_gaussian_and_reproducible():
    """The counter-based generator: standard normal (Kolmogorov-Smirnov), independent of the
    channel and index order, the same for the same seed."""
    from scipy import stats

    from edubal_drake.systems.sensors import gaussian

    draws = np.array([gaussian(7, i, c) for i in range(4000) for c in range(6)])
    assert stats.kstest(draws, "norm").pvalue > 1e-3
    assert abs(np.corrcoef(draws[:-1], draws[1:])[0, 1]) < 0.05
    assert gaussian(7, 123, 4) == gaussian(7, 123, 4) != gaussian(8, 123, 4)


def test_fused_station_noise_has_the_configured_spread():
    """Gyro noise at rest on the fused station: the sample spread of the pitch rate equals
    gyro_noise_std within its chi-square interval, around the configured bias."""
    from scipy import stats

    params = Params()
    params.supervisor.start_armed = False  # motors off, at rest on the equilibrium: no motion
    options = dc.replace(StationOptions(), initial_theta=params.robot.equilibrium_tilt)
    loop = build_closed_loop(params, Lqr(type="lqr4"), options, fused=True)
    assert "station" in loop.fused
    from pydrake.systems.analysis import Simulator

    context = loop.diagram.CreateDefaultContext()
    loop.station.set_initial_state(context)
    simulator = Simulator(loop.diagram, context)
    station = loop.diagram.GetSubsystemByName("station")
    simulator.AdvanceTo(0.0)
    rates = []
    port = station.GetOutputPort("imu_gyro")
    for k in range(1, 400):
        simulator.AdvanceTo(k * 1e-3)
        rates.append(port.Eval(station.GetMyContextFromRoot(context)).copy())
    rates = np.array(rates)
    spread = np.std(rates[:, 0], ddof=1)  # the roll rate is zero on the rolling plant
    n = len(rates)
    low, high = (np.sqrt(stats.chi2.ppf(q, n - 1) / (n - 1)) for q in (1e-4, 1 - 1e-4))
    sigma = params.sensors.gyro_noise_std
    assert low * sigma < spread < high * sigma
    assert abs(np.mean(rates[:, 1]) - params.sensors.gyro_bias[1]) < 5 * sigma / np.sqrt(n)


@pytest.mark.parametrize("seed", [0, 1])
def test_generated_plant_jacobians_match_drake_linearize(seed):
    """The as-run model's plant from the generated symbolic Jacobians against Drake's
    Linearize (automatic differentiation) of the simulated rolling system, other robots."""
    from edubal_drake.analysis.models.as_run import rolling_plant_model

    params = _other_robot(np.random.default_rng(seed + 10))
    fast, drake = rolling_plant_model(params), rolling_plant_model(params, method="drake")
    for name in ("A", "B", "accel_C", "accel_D", "gyro_C"):
        np.testing.assert_allclose(getattr(fast, name), getattr(drake, name), rtol=1e-9,
                                   atol=1e-9, err_msg=name)


def _tuned_run(fused: bool, writes: dict, duration: float = 2.0, at: float = 0.5):
    """The closed loop (complementary filter, a drive command from 0.5 s) with the parameter
    table's ``writes`` {id: value} applied between two samples at ``at`` seconds, the way the
    robot applies them while it runs."""
    from pydrake.common import RandomGenerator
    from pydrake.systems.analysis import Simulator

    from edubal_drake.hardware.robot_params import OnboardParameters

    params = _quiet(Params())
    params.supervisor.start_armed = True
    params.firmware.estimator = "complementary"
    options = StationOptions(initial_theta=params.robot.equilibrium_tilt + math.radians(3))
    loop = build_closed_loop(params, Lqr(type="lqr4"), options,
                             [(0.0, [0, 0, 0, 0]), (0.5, [0, 0, 0.3, 0.5])], fused=fused)
    assert ("firmware" in loop.fused) == fused
    context = loop.diagram.CreateDefaultContext()
    loop.diagram.SetRandomContext(context, RandomGenerator(params.sensors.noise_seed))
    loop.station.set_initial_state(context)
    table = OnboardParameters(params, {1: 100.0, 2: 1000.0, 3: 12.0}, loop.firmware)
    simulator = Simulator(loop.diagram, context)
    loop.station.configure_simulator(simulator)
    simulator.AdvanceTo(at)
    for pid, value in writes.items():
        assert table.set(pid, value, context)[1] == 0, pid
    simulator.AdvanceTo(duration)
    return loop.log.read(context)[1]


def test_live_writes_change_the_fused_firmware_as_they_change_the_modular_one():
    """PI gains, a gain of K and the filter's time constant written through the robot's
    parameter table while the loop runs (together they make it fall), and the supervisor's
    angle limits narrowed around the equilibrium tilt: the fused block (which the emulator
    runs) gives the modular firmware's trajectories bit for bit, and they are not the untuned
    ones; the narrowed limits trip the supervisor (the untuned loop's never does)."""
    from edubal_drake.controllers import design_controller

    K = design_controller(Lqr(type="lqr4"), Params()).state_feedback
    untuned = _tuned_run(True, {})
    tunings = {"gains": {32: 0.2, 33: 2.0, 18: 0.8 * K[2], 40: 0.3}}
    eq = math.degrees(Params().robot.equilibrium_tilt)
    tunings["limits"] = {48: eq - 0.2, 49: eq + 0.2}
    for what, writes in tunings.items():
        modular, fused = _tuned_run(False, writes), _tuned_run(True, writes)
        for name in modular:
            assert np.max(np.abs(modular[name] - fused[name])) <= TOLERANCE, (what, name)
        assert np.max(np.abs(fused["true_state"] - untuned["true_state"])) > 1e-4, what
    # the narrowed limits trip the supervisor (enabled is the status' first entry), in both
    assert np.all(untuned["status"][:, 0] > 0.5) and not np.all(fused["status"][:, 0] > 0.5)
