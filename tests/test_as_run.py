"""The loop as it runs: the lifted linear model against the full Drake diagram and second methods."""

from __future__ import annotations

import math

import numpy as np
import pytest

from edubal_drake.analysis.margins import analyse_as_run_margins, broken_loop_margins
from edubal_drake.analysis.models.as_run import as_run_model
from edubal_drake.controllers import ControllerConfig, design_controller
from edubal_drake.linearize import linearize_servo_plant
from edubal_drake.params import Params, copy_params

#: Off at the equilibrium, so off for the small-signal comparison.
QUIET = {"motor.backlash_deg": 0.0, "sensors.accel_noise_std": 0.0, "sensors.gyro_noise_std": 0.0,
         "sensors.gyro_bias": [0.0, 0.0, 0.0], "sensors.encoder_counts_per_rev": 1e12,
         "supervisor.start_armed": True, "supervisor.soft_start_time": 0.0}
PAPER_LQR = ControllerConfig(type="lqr4", design="continuous", delay_samples=1)


def _quiet_params(**changes):
    return copy_params(Params(), {**QUIET, **changes}).validate()


def _oscillation_growth(run, params) -> float:
    """Growth rate [1/s] of the fast oscillation of theta (minus its 0.1 s running mean),
    from its RMS over 0.5-1.0 s and 1.4-1.9 s."""
    theta = run.get("theta") - params.robot.equilibrium_tilt
    fast = theta - np.convolve(theta, np.ones(20) / 20, mode="same")
    t = run.time
    early = np.sqrt(np.mean(fast[(t > 0.5) & (t < 1.0)] ** 2))
    late = np.sqrt(np.mean(fast[(t > 1.4) & (t < 1.9)] ** 2))
    return math.log(late / early) / 0.9


def _simulate_tilt(params, config, tilt, duration, time_step=1e-3, gain=1.0, K=None):
    from edubal_drake.closed_loop import build_closed_loop, simulate
    from edubal_drake.station import StationOptions

    if K is not None:
        config = ControllerConfig(type="lqr4", K=list(K), rate_hz=config.rate_hz,
                                  delay_samples=config.delay_samples)
    options = StationOptions(plant="rolling", time_step=time_step,
                             initial_theta=params.robot.equilibrium_tilt + tilt)
    loop = build_closed_loop(params, config, options, None, log_period=0.005, plant_input_gain=gain)
    return simulate(loop, duration)


def _linear_tilt_response(model, tilt, frames):
    """The as-run model from rest at a tilt, the estimators started at it (as their first sample)."""
    F = model.closed_loop()
    X = np.zeros(model.state_size)
    X[1] = tilt
    # The station starts the IMU filter at the resting specific force (-g sin, 0, g cos)(theta).
    g, eq = 9.81, Params().robot.equilibrium_tilt
    X[4:7] = np.array([-g * math.cos(eq), 0.0, -g * math.sin(eq)]) * tilt
    tilt_states = 4 + 3 + len(model.odometry.A)
    X[tilt_states] = tilt        # Kalman theta
    X[tilt_states + 3] = tilt    # its output
    xs = [X]
    for _ in range(frames):
        xs.append(F @ xs[-1])
    return np.arange(frames + 1) * model.frame_period, np.array(xs)


def test_small_signal_response_matches_the_full_diagram():
    """1 deg initial tilt: theta and phi of the lifted model within 5 % RMS of Drake's diagram."""
    params = _quiet_params()
    gains = design_controller(PAPER_LQR, params)
    model = as_run_model(params, gains)
    tilt = math.radians(1.0)
    t_lin, xs = _linear_tilt_response(model, tilt, 400)
    run = _simulate_tilt(params, PAPER_LQR, tilt, 2.0, time_step=0.5e-3)
    theta = run.get("theta") - params.robot.equilibrium_tilt
    for sim, lin in ((theta, xs[:, 1]), (run.get("phi_left"), xs[:, 0])):
        lin = np.interp(run.time, t_lin, lin)
        assert np.sqrt(np.mean((sim - lin) ** 2)) < 0.05 * np.sqrt(np.mean(lin**2))


@pytest.mark.parametrize("cut,edge", [("controller output", "upper"), ("plant input", "upper")])
def test_gain_margins_confirmed_by_simulation(cut, edge):
    """The loop gain at a cut scaled to 0.95x / 1.05x of a predicted edge: the full diagram's
    oscillation decays inside and grows outside (voltage limit lifted: a small-signal test).
    The controller output is scaled through the gains (u = -K x, the paper's continuous LQR),
    the plant input by a gain on the voltage."""
    params = _quiet_params(**{"motor.voltage_limit": 1e4})
    gains = design_controller(PAPER_LQR, params)
    m = broken_loop_margins(as_run_model(params, gains).broken(cut))
    k = m.gain_margin_lower if edge == "lower" else m.gain_margin_upper
    inside, outside = (1.05 * k, 0.95 * k) if edge == "lower" else (0.95 * k, 1.05 * k)
    growth = {}
    for label, scale in (("inside", inside), ("outside", outside)):
        if cut == "controller output":
            run = _simulate_tilt(params, PAPER_LQR, math.radians(0.5), 2.0, K=scale * gains.state_feedback)
        else:
            run = _simulate_tilt(params, PAPER_LQR, math.radians(0.5), 2.0, gain=scale)
        growth[label] = _oscillation_growth(run, params)
    assert growth["inside"] < 0 < growth["outside"], growth


@pytest.mark.parametrize("period", [None, 0.005])
def test_margin_engine_matches_python_control_on_a_siso_loop(period):
    """The ideal loop at the plant input, continuous and sampled with a sample of delay: upper
    the classical gain and phase margins from python-control's frequency response on a dense
    grid (its ``stability_margins`` goes through a transfer function and reports a spurious
    crossover at 0.33 rad/s here, where |L| = 2), the disk margin from its ``disk_margins``, and
    the gain edges bracketed by closed-loop eigenvalues."""
    import control

    from edubal_drake.analysis.margins import closed_loop_stable, ideal_loops

    params = Params()
    model = linearize_servo_plant(params)
    gains = design_controller(PAPER_LQR, params)
    delay = 1 if period else 0
    loop = ideal_loops(model, gains.state_feedback, period, delay)[0]
    m = broken_loop_margins(loop)
    L = control.ss(loop.A, loop.B, -loop.C, -loop.D, loop.dt or 0)
    top = math.pi / loop.dt if loop.dt else 1e4
    omega = np.geomspace(1e-3, top, 200000)[:-1]
    resp = np.squeeze(control.frequency_response(L, omega).complex)
    # Classical margins from the Nyquist curve: gain crossovers |L| = 1 and real-axis crossings.
    mag = np.abs(resp)
    i = np.flatnonzero(np.diff(np.sign(mag - 1.0)))
    pm = np.abs(np.degrees(np.angle(-resp[i])))
    j = np.flatnonzero((np.diff(np.sign(resp.imag)) != 0) & (resp.real[:-1] < 0))
    gains = -1.0 / resp.real[j]
    assert m.phase_margin_deg == pytest.approx(pm.min(), abs=0.05)
    above = gains[gains > 1]
    if above.size:
        assert m.gain_margin_upper == pytest.approx(above.min(), rel=1e-3)
    else:  # the continuous LQR: no crossing beyond -1
        assert m.gain_margin_upper == math.inf
    assert m.gain_margin_lower == pytest.approx(gains[gains < 1].max(), rel=1e-3)
    dm, _, _ = control.disk_margins(L, omega)
    assert m.disk_margin == pytest.approx(float(np.squeeze(dm)), rel=2e-3)
    K = -loop.C
    assert closed_loop_stable(loop.A, loop.B, K, loop.dt, 1.01 * m.gain_margin_lower)
    assert not closed_loop_stable(loop.A, loop.B, K, loop.dt, 0.99 * m.gain_margin_lower)
    if math.isfinite(m.gain_margin_upper):
        assert closed_loop_stable(loop.A, loop.B, K, loop.dt, 0.99 * m.gain_margin_upper)
        assert not closed_loop_stable(loop.A, loop.B, K, loop.dt, 1.01 * m.gain_margin_upper)


def test_delay_margin_in_samples_by_explicit_delay():
    """d extra samples at the ideal plant input: stable for the reported count, unstable for one
    more, checked on the closed loop with the delay line written out by hand."""
    from edubal_drake.design import delay_augment, zoh_discretize

    params = Params()
    model = linearize_servo_plant(params)
    gains = design_controller(PAPER_LQR, params)
    from edubal_drake.analysis.margins import analyse_margins

    d = int(analyse_margins(model, gains.state_feedback, gains.period, 1).loops[0].delay_margin_samples)

    def stable_with(extra):
        Ad, Bd = zoh_discretize(model.A, model.B, gains.period)
        for _ in range(1 + extra):
            Ad, Bd = delay_augment(Ad, Bd)
        K = np.zeros((1, Ad.shape[0]))
        K[0, :4] = gains.state_feedback
        return np.max(np.abs(np.linalg.eigvals(Ad - Bd @ K))) < 1

    assert stable_with(d) and not stable_with(d + 1)


def test_paper_lqr_as_run_margins_against_the_ideal_model():
    """The findings: the paper's LQR at 200 Hz with a sample of delay, as it runs, has less than
    30 deg of phase margin at the wheel-speed sensor, and tolerates far less gain at the
    wheel-speed reference than the ideal model promises (below 2x against above 10x)."""
    params = Params()
    model = linearize_servo_plant(params)
    gains = design_controller(ControllerConfig(type="lqr4", delay_samples=1), params)
    report = analyse_as_run_margins(as_run_model(params, gains), gains)
    assert all(loop.stable for loop in report.loops)
    assert report.loop("sensor phi_dot").phase_margin_deg < 30
    assert report.loop("controller output").gain_margin_upper < 2.0
    from edubal_drake.analysis.margins import analyse_margins

    ideal = analyse_margins(model, gains.state_feedback, gains.period, 1)
    assert ideal.loop("plant input").gain_margin_upper > 10.0


@pytest.mark.parametrize("config", [PAPER_LQR, ControllerConfig(type="lqr4", delay_samples=0),
                                    ControllerConfig(type="lqr4", delay_samples=1),
                                    ControllerConfig(type="lqr3_siso", delay_samples=0),
                                    ControllerConfig(type="lqr3_siso", delay_samples=1)])
def test_ideal_model_is_the_limit_of_the_lifted_frame(config):
    """The as-run frame with the PI loop, motors and filters made ideal (the paper's servo,
    exact states) gives the ideal model's margins at every point: the lifting, the cuts and the
    controller block's linearization against the ZOH-sampled paper model."""
    from edubal_drake.analysis.margins import ideal_loops
    from edubal_drake.analysis.models.as_run import ideal_limit_model

    params = Params()
    model = linearize_servo_plant(params)
    gains = design_controller(config, params)
    limit = ideal_limit_model(params, gains)
    ideal = {lp.name: lp for lp in ideal_loops(model, gains.state_feedback, gains.period,
                                                 gains.delay_samples)}
    for point, ideal_point in (("controller output", "plant input"), ("sensor phi", "sensor phi"),
                               ("sensor phi_dot", "sensor phi_dot"),
                               ("sensor theta", "sensor theta"),
                               ("sensor theta_dot", "sensor theta_dot")):
        got = broken_loop_margins(limit.broken(point))
        want = broken_loop_margins(ideal[ideal_point])
        assert got.stable == want.stable
        for field in ("gain_margin_lower", "gain_margin_upper", "phase_margin_deg", "disk_margin"):
            assert getattr(got, field) == pytest.approx(getattr(want, field), rel=1e-6, abs=1e-9), \
                (point, field)


@pytest.mark.slow
def test_lower_gain_margin_confirmed_by_simulation():
    """The lower edge at the controller output is a slow mode (0.6 rad/s): at 0.95x of it the
    full diagram's oscillation of phi grows, at 1.05x it decays, and the simulated rate of
    growth agrees with the lifted model's eigenvalue (0.09 1/s) to 25 %."""
    from edubal_drake.analysis.margins import _closed

    params = _quiet_params(**{"motor.voltage_limit": 1e4})
    gains = design_controller(PAPER_LQR, params)
    model = as_run_model(params, gains)
    loop = model.broken("controller output")
    k = broken_loop_margins(loop).gain_margin_lower
    rates = {}
    for scale in (0.95, 1.05):
        run = _simulate_tilt(params, PAPER_LQR, math.radians(0.5), 25.0, K=scale * k * gains.state_feedback)
        phi, t = run.get("phi_left"), run.time
        early, late = np.ptp(phi[(t > 5) & (t < 15)]), np.ptp(phi[(t > 15) & (t < 25)])
        rates[scale] = math.log(late / early) / 10.0
    eig = np.linalg.eigvals(_closed(loop, 0.95 * k))
    oscillating = eig[np.abs(np.angle(eig)) > 1e-4]
    predicted = math.log(np.max(np.abs(oscillating))) / model.frame_period
    assert rates[1.05] < 0 < rates[0.95]
    assert rates[0.95] == pytest.approx(predicted, rel=0.25)


def test_firmware_on_another_plant_is_the_as_run_model_of_that_plant():
    """with_plant (the firmware as built, the plant rebuilt) against the whole as-run builder run
    on the other robot with the nominal firmware (its PI gains and controller)."""
    from edubal_drake.design import motor_pi_for

    params = Params()
    designed = design_controller(ControllerConfig(type="lqr4", delay_samples=1), params)
    nominal = as_run_model(params, designed)
    heavy = copy_params(params, {"robot.m": 1.2, "robot.l": 0.1})
    pi = motor_pi_for(params)
    fresh = as_run_model(heavy, designed, (pi.kp, pi.ki))
    swapped = nominal.with_plant(heavy)
    assert swapped.closed_loop() == pytest.approx(fresh.closed_loop(), rel=1e-9, abs=1e-12)
    assert not np.allclose(swapped.closed_loop(), nominal.closed_loop())


@pytest.mark.slow
def test_as_run_stability_edge_over_the_body_length_by_simulation():
    """The firmware as built on longer bodies: the as-run model's edge in robot.l for the
    paper's LQR (about 0.34 m), against the full diagram. 10 % inside and outside it the
    oscillation (about 2 Hz) decays and grows at the rates of the model's eigenvalue, to 30 %."""
    from edubal_drake.analysis.robust.sampled import as_run_stability_measure

    params = _quiet_params(**{"motor.voltage_limit": 1e4})
    designed = design_controller(PAPER_LQR, params)
    model = as_run_model(params, designed)

    def measure(l):
        return as_run_stability_measure(params, {"robot.l": np.array([l])}, model)[0]

    lo, hi = params.robot.l, 0.6
    assert measure(lo) < 0 < measure(hi)
    for _ in range(30):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if measure(mid) < 0 else (lo, mid)
    edge = 0.5 * (lo + hi)
    for scale in (0.9, 1.1):
        p = copy_params(params, {"robot.l": scale * edge})
        eig = np.linalg.eigvals(model.with_plant(p).closed_loop())
        oscillating = eig[np.abs(np.angle(eig)) > 0.02]
        predicted = math.log(np.max(np.abs(oscillating))) / model.frame_period
        run = _simulate_tilt(p, designed, math.radians(0.5), 2.0)
        theta = run.get("theta") - p.robot.equilibrium_tilt
        fast = theta - np.convolve(theta, np.ones(100) / 100, mode="same")  # 0.5 s mean out
        t = run.time
        early = np.sqrt(np.mean(fast[(t > 0.6) & (t < 1.2)] ** 2))
        late = np.sqrt(np.mean(fast[(t > 1.3) & (t < 1.9)] ** 2))
        rate = math.log(late / early) / 0.7
        assert np.sign(rate) == np.sign(predicted) == (1 if scale > 1 else -1)
        assert rate == pytest.approx(predicted, rel=0.3), scale
