"""The sampled-data region of attraction: each step of the proof against something independent.

The linearization against the paper's matrices written out by hand; the interval enclosures
against Drake's symbolic derivatives of the model at points inside the box; the exact
decomposition of q and the remainder bound against the flow integrated by scipy; the
certificate against Drake's simulation of the sampled loop (one period and to convergence),
against the recoverable tilt from simulation, and against a falsification search that must
come up empty for the certificate and find the counterexamples of an inflated set.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from edubal_drake.analysis.models.nonlinear import paper_dynamics
from edubal_drake.analysis.roa import sampled as S
from edubal_drake.analysis.roa.falsification import falsify_sampled_certificate
from edubal_drake.controllers import design_controller, load_controller
from edubal_drake.linearize import closed_form_model
from edubal_drake.params import Params

from .conftest import REPO

PARAMS = Params()


def paper_lqr4():
    """The paper's gains as the firmware runs them: 200 Hz, one sample of compute delay."""
    return design_controller(load_controller(REPO / "examples/controllers/paper_lqr4.yaml"),
                             PARAMS)


@pytest.fixture(scope="module", params=[True, False], ids=["saturated", "unsaturated"])
def certified(request):
    loop = S.sampled_loop(PARAMS, paper_lqr4(), saturation=request.param)
    return loop, S.certify_sampled_roa(PARAMS, loop)


def test_the_linearization_is_the_papers():
    A, B = S.linearization(PARAMS)
    model = closed_form_model(PARAMS)
    np.testing.assert_allclose(A, model.A, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(B, model.B, rtol=1e-12, atol=1e-12)


def test_the_loop_is_the_firmwares_row_rate_and_delay():
    loop = S.sampled_loop(PARAMS, paper_lqr4())
    assert loop.period == pytest.approx(0.005) and loop.delay == 1
    # the command -K4 x - k5 mu into the delay line (no k5 given), the oldest one applied
    np.testing.assert_allclose(-loop.G[-1], [-0.1, -2.04, -90.23, -14.97])
    np.testing.assert_allclose(loop.F, [[0.0]])
    np.testing.assert_allclose(loop.Hc, [1.0])
    np.testing.assert_allclose(loop.Hx, 0.0)
    assert loop.u_max == pytest.approx(PARAMS.motor.gain * PARAMS.motor.voltage_limit)


def _drake_jacobian():
    """d theta_dd / d(phi, phi_d, theta, theta_d, a) of the model, by Drake's symbolic
    differentiation (nothing shared with the hand-written interval derivatives)."""
    from pydrake.symbolic import Evaluate, Jacobian, Variable, cos, sin

    x = [Variable(n) for n in ("phi", "phi_d", "theta", "theta_d")]
    u = Variable("a")
    f = paper_dynamics(PARAMS, x, u, sin=sin, cos=cos)
    J = Jacobian(np.array([f[3]]), [*x, u])

    def at(point):
        env = dict(zip([*x, u], point))
        return Evaluate(J, env).ravel()

    return at, f, x, u


def test_interval_enclosures_contain_the_true_derivatives():
    at, *_ = _drake_jacobian()
    A, B = S.linearization(PARAMS)
    rng = np.random.default_rng(0)
    for box in ([2.0, 8.0, 0.2, 2.0, 10.0], [10.0, 30.0, 1.2, 6.0, 31.2]):
        box = np.array(box)
        Lf, lo, hi = S.model_jacobian_bounds(PARAMS, box, A, B)
        lin = np.concatenate([A[3], B[3]])
        for _ in range(300):
            point = (2 * rng.random(5) - 1) * box
            J = at(point)
            assert np.all(np.abs(J) <= Lf[3] * (1 + 1e-12) + 1e-12)
            assert np.all(J - lin >= lo - 1e-12) and np.all(J - lin <= hi + 1e-12)


def _flow(x0, a):
    """The true flow over one period with a held (scipy, tight tolerances)."""
    sol = solve_ivp(lambda t, x: paper_dynamics(PARAMS, x, a), (0.0, 0.005), x0,
                    method="DOP853", rtol=1e-12, atol=1e-14, dense_output=True)
    return sol


def test_q_is_a_combination_of_the_corners_and_the_remainder_is_bounded():
    """For states in the start box: q = delta . xi0 with delta in the hull of the corners
    (so min over corners <= q <= max), |R'| <= gamma |xi0|, and the period stays in the reach
    box; R' from the flow integrated by scipy."""
    A, B = S.linearization(PARAMS)
    loop = S.sampled_loop(PARAMS, paper_lqr4())
    _, _, b, _, Ad, Bd = loop.matrices()
    rng = np.random.default_rng(1)
    box = np.array([4.0, 15.0, 0.35, 3.0, 25.0])
    bounds = S.remainder_bounds(PARAMS, box, A, B, 0.005)
    corners = bounds.corners
    worst_r = 0.0
    for _ in range(150):
        xi0 = (2 * rng.random(5) - 1) * box
        x0, a = xi0[:4], xi0[4]
        f = paper_dynamics(PARAMS, x0, a)
        q = f[3] - A[3] @ x0 - B[3, 0] * a
        values = corners @ xi0
        assert values.min() - 1e-9 <= q <= values.max() + 1e-9
        sol = _flow(x0, a)
        R = sol.y[:, -1] - Ad @ x0 - Bd[:, 0] * a - b * q
        limit = bounds.gamma @ np.abs(xi0)
        assert np.all(np.abs(R) <= limit + 1e-10), (R, limit)
        worst_r = max(worst_r, float(np.max(np.abs(R) / np.maximum(limit, 1e-300))))
        path = np.abs(sol.sol(np.linspace(0, 0.005, 21)))
        assert np.all(path.max(axis=1) <= bounds.reach[:4])
    assert worst_r > 1e-3  # the bound is not vacuous: R' reaches a visible part of it


@pytest.mark.parametrize("substeps", [40, 10])  # 10: the falsifier's and the volume's
def test_one_period_map_agrees_with_drakes_simulation(certified, substeps):
    loop, cert = certified
    sim = S.SampledLoopSimulator(PARAMS, loop)
    Z = cert.sample(10, np.random.default_rng(2))
    ours = S.one_period_map(PARAMS, loop, Z, substeps=substeps)
    drake = np.array([sim.step(z) for z in Z])
    np.testing.assert_allclose(ours, drake, rtol=1e-8, atol=1e-9)


def test_v_decreases_over_a_period_in_drakes_simulation(certified):
    """The claim itself, on 150 states inside the set and 150 on its boundary, each one
    period of Drake's simulation of the sampled loop (plant, discrete controller, saturation)."""
    loop, cert = certified
    sim = S.SampledLoopSimulator(PARAMS, loop)
    rng = np.random.default_rng(3)
    Z = np.vstack([cert.sample(150, rng), cert.sample(150, rng, surface=True)])
    for z in Z:
        z1 = sim.step(z)
        assert cert.value(z1)[0] < cert.value(z)[0]
    # and the set reaches where the firmware's command saturates
    if loop.u_max is not None:
        assert np.max(np.abs(Z[:, 4])) > 0.3 * loop.u_max


def test_the_certified_tilt_is_below_what_simulation_recovers(certified):
    loop, cert = certified
    simulated = S.sampled_recoverable_tilt(PARAMS, loop, steps=8)
    assert 0.05 < cert.certified_tilt < simulated  # 2.9 deg and more: not a vacuous set
    sim = S.SampledLoopSimulator(PARAMS, loop)
    rng = np.random.default_rng(4)
    assert all(sim.converges(z) for z in cert.sample(15, rng, surface=True))


@pytest.mark.parametrize("saturation", [True, False], ids=["saturated", "unsaturated"])
def test_the_recoverable_tilt_is_that_of_runs_to_convergence(saturation):
    """Issue 23.2: the sampled loop's recoverable tilt is where runs simulated all the way
    (900 s, no linear-tail shortcut) stop converging: 1 % below it they converge, 1 % above
    they do not. The old 60 s horizon called the run 1 % below it not converged (the wheel
    angle's slow return had not settled): 35.2 deg where the loop recovers 36.5."""
    loop = S.sampled_loop(PARAMS, paper_lqr4(), saturation=saturation)
    tilt = S.sampled_recoverable_tilt(PARAMS, loop, steps=12)
    brute = S.SampledLoopSimulator(PARAMS, loop, horizon=900.0, linear_tilt=0.0)
    z = np.zeros(loop.n)
    z[2] = 0.99 * tilt
    assert brute.converges(z)
    if tilt < 0.99 * (math.pi / 2 - 1e-3):  # a boundary below the fall limit
        z[2] = 1.01 * tilt
        assert not brute.converges(z)


def test_the_certificate_is_a_property_of_the_loop_not_of_a_search_path():
    """Issue 23.2: the gain row changed by 1e-9 (relative) either way, or rounded to 8
    decimals, moves the certified tilt by under 1 % (the alternation it replaced moved from
    17.3 deg to 9.1 and 13.8 deg at 1 +- 1e-9 and 13.0 deg rounded, measured 2026-12-22)."""
    designed = paper_lqr4()
    gain = np.asarray(designed.state_feedback, dtype=float)
    tilts = [S.certify_sampled_roa(PARAMS, S.sampled_loop(
                 PARAMS, K=k, period=designed.period, delay=designed.delay_samples)).certified_tilt
             for k in (gain, gain * (1 + 1e-9), gain * (1 - 1e-9), np.round(gain, 8))]
    assert max(tilts) - min(tilts) < 0.01 * min(tilts), np.degrees(tilts)


@pytest.mark.parametrize("saturation", [True, False], ids=["saturated", "unsaturated"])
def test_a_box_programs_set_lies_in_the_box_its_bounds_hold_for(saturation):
    """The set a box program's answer certifies lies inside the box its remainder bounds were
    computed for, checked on 4000 points of its boundary (not by its extents): for the
    solver's W, for W stretched along the applied input H z by half its extent (a smaller
    level, or refused) and fifteenfold (past the saturation: refused), with the input's box
    below the saturation."""
    loop = S.sampled_loop(PARAMS, paper_lqr4(), saturation=saturation)
    lmi, poles = S._sampled_lmi(loop, S.DEFAULT_SCALE)
    program = S._BoxProgram(lmi, PARAMS, 0.02 * (1 - np.max(np.abs(poles)) ** 2))
    theta = math.radians(30)
    a = 0.8 * loop.u_max if saturation else 100.0
    box = np.array([1.0, a * PARAMS.servo.K, theta, 6 * theta, a])
    solved = program.solve(box)
    assert solved is not None
    W = np.linalg.inv(solved[0])
    w = W @ lmi.H
    rng = np.random.default_rng(8)
    levels = []
    for stretch in (0.0, 0.5, 15.0):
        candidate = np.linalg.inv(W + stretch * np.outer(w, w) / float(lmi.H @ w))
        program.solve = lambda _box, c=candidate: (c, *solved[1:])
        got, _ = program.certify(box)
        levels.append(None if got is None else got[2])
        if got is None:
            continue
        tilt, P_ok, rho = got[:3]
        Si = np.diag(1 / lmi.scale)
        cert = S.SampledRoaCertificate(P=Si @ P_ok @ Si, rho=rho, loop=loop,
                                       certified_tilt=tilt, reach=np.zeros(5), margin=0.0)
        Z = cert.sample(4000, rng, surface=True)
        assert np.all(np.abs(Z[:, 1:4]) <= box[1:4] * (1 + 1e-9))
        assert np.all(np.abs(Z @ loop.H) <= box[4] * (1 + 1e-9)), np.max(np.abs(Z @ loop.H))
    assert levels[0] is not None and (levels[1] is None or levels[1] < levels[0])
    assert levels[2] is None


@pytest.mark.slow
@pytest.mark.parametrize("controller", ["paper_lqr4.yaml", "lqr_weights.yaml", "pid.yaml",
                                        "lead_transfer_function.yaml"])
@pytest.mark.parametrize("saturation", [True, False], ids=["saturated", "unsaturated"])
def test_the_box_optimum_is_not_below_the_alternation(controller, saturation):
    """The certified tilt of the box optimum against the alternation it replaced in verify,
    on example controllers (the paper's row with a delay; another row, where the alternation
    came closest, 32.1 against 33.5 deg unsaturated; a PID law and a lead transfer function
    with states of their own), saturated and not."""
    designed = design_controller(load_controller(REPO / "examples/controllers" / controller),
                                 PARAMS)
    loop = S.sampled_loop(PARAMS, designed, saturation=saturation)
    new = S.certify_sampled_roa(PARAMS, loop)
    old = S.certify_sampled_roa_alternation(PARAMS, loop)
    assert new.certified_tilt >= old.certified_tilt, (new.certified_tilt, old.certified_tilt)


def test_falsification_finds_nothing_in_the_set_and_finds_an_inflated_one(certified):
    loop, cert = certified
    found = falsify_sampled_certificate(PARAMS, cert, budget=1500, trajectories=60, seed=5)
    assert not found.counterexample, found.to_dict()
    inflated = dataclasses.replace(cert, rho=cert.rho * 8)
    found = falsify_sampled_certificate(PARAMS, inflated, budget=1500, trajectories=60, seed=5)
    assert found.counterexample and found.worst_decrease > 0


def test_a_loop_the_firmware_cannot_stabilize_is_refused():
    loop = S.sampled_loop(PARAMS, K=[0.1, 2.0, 90.0, 15.0], period=0.005, delay=1)
    with pytest.raises(ValueError, match="unstable"):
        S.certify_sampled_roa(PARAMS, loop)
    with pytest.raises(ValueError, match="entries"):
        S.sampled_loop(PARAMS, K=[1.0, 2.0, 3.0], period=0.005)


@pytest.mark.parametrize("delay", [0, 1, 2])
def test_one_period_map_is_the_firmwares_controller_chain(delay):
    """Against the firmware's own pieces: the law's memory (``state_feedback_law``, the last
    outputs oldest first) and the delay line (``delay_step`` of ``ControlDelay``); the plant
    integrated by scipy with the input the firmware applies, saturated."""
    from edubal_drake.controllers.state_feedback import state_feedback_law
    from edubal_drake.systems.controllers import delay_step

    rng = np.random.default_rng(10 + delay)
    K = np.concatenate([[-0.1, -2.04, -90.23, -14.97], rng.uniform(-0.2, 0.2, delay)])
    loop = S.sampled_loop(PARAMS, K=K, period=0.005, delay=delay)
    law = state_feedback_law(K, delay, 0.005)
    for _ in range(5):
        x = rng.uniform(-1, 1, 4) * np.array([1.0, 5.0, 0.3, 2.0])
        mu = rng.uniform(-30, 30, delay)
        u = float(np.ravel(law.C @ mu + law.D @ x)[0])
        mu_next = law.A @ mu + law.B @ x if delay else np.zeros(0)
        line = np.concatenate([[0.0], mu])  # ControlDelay: (applied, pending oldest first)
        applied = delay_step(line, u, 1.0)[0]
        a = float(np.clip(applied, -loop.u_max, loop.u_max))
        x_next = _flow(x, a).y[:, -1]
        ours = S.one_period_map(PARAMS, loop, np.concatenate([x, mu]))[0]
        np.testing.assert_allclose(ours[:4], x_next, rtol=1e-7, atol=1e-9)
        np.testing.assert_allclose(ours[4:], mu_next, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("delay", [0, 2])
def test_certificates_of_other_delays_hold_in_drakes_simulation(delay):
    """A dLQR designed for 0 or 2 samples of delay, saturated: V decreases over one period
    in Drake's simulation from states inside and on the boundary of its certified set."""
    from edubal_drake.controllers import ControllerConfig

    designed = design_controller(ControllerConfig(type="lqr4", rate_hz=200,
                                                  delay_samples=delay, design="dlqr"), PARAMS)
    loop = S.sampled_loop(PARAMS, designed)
    assert loop.n == 4 + delay
    cert = S.certify_sampled_roa(PARAMS, loop)
    sim = S.SampledLoopSimulator(PARAMS, loop)
    rng = np.random.default_rng(20 + delay)
    for z in np.vstack([cert.sample(30, rng), cert.sample(30, rng, surface=True)]):
        assert cert.value(sim.step(z))[0] < cert.value(z)[0]
    assert cert.certified_tilt > math.radians(2)


def test_interval_arithmetic_rounds_outwards():
    from edubal_drake.analysis.roa.lmi import Interval

    third = Interval(np.array([1.0])) / Interval(np.array([3.0]))
    assert third.lo[0] < 1 / 3 < third.hi[0]  # 1/3 is not a double: both sides strict
    square = Interval(np.array([-0.1]), np.array([0.2])).square()
    assert -1e-300 < square.lo[0] <= 0.0 and square.hi[0] >= 0.04  # 0, one ulp out
    total = Interval(np.array([0.1])) + Interval(np.array([0.2]))
    assert total.lo[0] <= 0.30000000000000004 - 1e-17 and total.hi[0] >= 0.3


def test_outward_rounding_is_numpys_nextafter_to_the_bit():
    """The interval arithmetic's one-ulp steps (by the floats' integer view, for speed)
    against numpy's nextafter: random magnitudes over the whole exponent range, both signs,
    both zeros, subnormals, the largest float, infinities and NaN, and 0-d arrays."""
    from edubal_drake.analysis.roa.lmi import next_down, next_up

    rng = np.random.default_rng(7)
    tiny, big = 5e-324, np.finfo(float).max
    values = np.concatenate([
        rng.standard_normal(5000) * 10.0 ** rng.integers(-320, 300, 5000),
        [0.0, -0.0, tiny, -tiny, 2.2250738585072014e-308, -2.2250738585072014e-308, big,
         -big, 1.0, -1.0]])
    with np.errstate(over="ignore"):
        for ours, direction in ((next_down, -np.inf), (next_up, np.inf)):
            expected = np.nextafter(values, direction)
            assert np.array_equal(ours(values).view(np.int64), expected.view(np.int64))
            odd = np.array([np.inf, -np.inf, np.nan, 1.0])
            assert np.array_equal(ours(odd), np.nextafter(odd, direction), equal_nan=True)
            assert ours(np.float64(-0.0)) == np.nextafter(-0.0, direction)
    assert next_down(0.0) < 0.0 < next_up(0.0) and next_down(-0.0) < 0.0 < next_up(-0.0)


def test_a_dynamic_law_runs_as_the_firmwares_block():
    """The PID example (its own Drake block, 5 discrete states, as the firmware runs it, and
    the delay line's ``delay_step``) against the sampled loop of its linear law (1 state):
    40 periods from a small tilt, the plant integrated by scipy on the firmware's side."""
    from edubal_drake.controllers import load_controller
    from edubal_drake.systems.controllers import delay_step

    from .conftest import step

    designed = design_controller(load_controller(REPO / "examples/controllers/pid.yaml"),
                                 PARAMS)
    loop = S.sampled_loop(PARAMS, designed)
    assert loop.kind == "pid" and loop.n == 4 + 1 + designed.delay_samples
    block = designed.make_law()
    ctx = block.CreateDefaultContext()
    block.get_input_port(1).FixValue(ctx, np.zeros(4))  # command: hold still
    block.get_input_port(2).FixValue(ctx, [1.0])  # enabled
    line = np.zeros(1 + designed.delay_samples)
    x = np.array([0.0, 0.0, math.radians(2.0), 0.0])
    z = np.concatenate([x, np.zeros(loop.n - 4)])
    for _ in range(40):
        # the firmware's tick (analysis.models.as_run's chain): the law samples y, then the delay
        # line takes the law's new output
        block.get_input_port(0).FixValue(ctx, x)
        step(block, ctx)
        u = block.get_output_port(0).Eval(ctx)[0]
        line = delay_step(line, u, 1.0)
        a = float(np.clip(line[0], -loop.u_max, loop.u_max))
        x = _flow(x, a).y[:, -1]
        z = S.one_period_map(PARAMS, loop, z)[0]
        np.testing.assert_allclose(z[:4], x, rtol=1e-6, atol=1e-8)


def test_a_dynamic_laws_sampled_certificate_holds_in_drakes_simulation():
    from edubal_drake.controllers import load_controller

    designed = design_controller(load_controller(REPO / "examples/controllers/pid.yaml"),
                                 PARAMS)
    loop = S.sampled_loop(PARAMS, designed)
    cert = S.certify_sampled_roa(PARAMS, loop)
    sim = S.SampledLoopSimulator(PARAMS, loop)
    rng = np.random.default_rng(30)
    for z in np.vstack([cert.sample(30, rng), cert.sample(30, rng, surface=True)]):
        assert cert.value(sim.step(z))[0] < cert.value(z)[0]
    assert cert.certified_tilt > math.radians(2)


def test_volume_of_the_sampled_loops_region(certified):
    """Sobol samples of the box, each iterated with the sampled loop: none inside the certified
    set fails to converge, some converge outside it, and the share is a fraction."""
    loop, cert = certified
    volume = S.sampled_volume_fraction(PARAMS, cert, samples=128, seed=6)
    assert volume.samples == 128 and volume.certified_diverging == 0
    assert volume.certified_converging >= 1
    assert volume.converging > volume.certified_converging  # the simulation shows more
    assert 0 < volume.fraction < 1


def test_the_volume_measures_verdicts_are_drakes_runs_to_convergence(certified):
    """The volume's batched numpy runs stop early once what is left is the linear loop's (a
    tail checked, not simulated); each sample's verdict is that of Drake's simulation of the
    sampled loop run until it falls or every scaled plant state is within 1e-3 (up to
    600 s, without the tail criterion): issue 23.4, the same result in a tenth of the time."""
    loop, cert = certified
    volume = S.sampled_volume_fraction(PARAMS, cert, samples=16, seed=3)
    from scipy.stats import qmc

    from edubal_drake.analysis.roa.continuous import VOLUME_BOX

    X = (2 * qmc.Sobol(4, scramble=True, seed=3).random_base2(4) - 1) * np.array(VOLUME_BOX)
    sim = S.SampledLoopSimulator(PARAMS, loop, tolerance=1e-3, linear_tilt=0.0)
    converged = [sim.converges(np.concatenate([x, np.zeros(loop.n - 4)])) for x in X]
    assert volume.converging == sum(converged) and 0 < sum(converged) < 16
