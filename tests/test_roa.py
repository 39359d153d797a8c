"""Region of attraction: the SOS certificate against the true dynamics and Drake simulation."""

from __future__ import annotations

import math

import numpy as np
import pytest

from edubal_drake.analysis.models.nonlinear import paper_dynamics
from edubal_drake.analysis.roa import continuous as roa
from edubal_drake.controllers import ControllerConfig, design_controller
from edubal_drake.params import Params

P = Params()
K = design_controller(ControllerConfig(type="lqr4", design="continuous"), P).state_feedback


@pytest.fixture(scope="module")
def certificate():
    return roa.certify_roa(P, K, saturation=True)


def true_vdot(cert: roa.RoaCertificate, X: np.ndarray) -> np.ndarray:
    """V_dot = 2 x' P f(x) with the trigonometric model and the saturated feedback (numpy)."""
    u = -X @ cert.K
    if cert.u_max is not None:
        u = np.clip(u, -cert.u_max, cert.u_max)
    f = np.array(paper_dynamics(P, X.T, u)).T
    return 2 * np.einsum("ni,ij,nj->n", X, cert.P, f)


def test_sector_box_bounds_the_true_functions():
    for tmax in (0.1, 0.5, 1.0, 2.0):
        (s_lo, s_hi), (k_lo, k_hi) = roa.sector_box(tmax)
        th = np.linspace(-tmax, tmax, 20001)
        th = th[th != 0]
        sig, kap = np.sin(th) / th, 2 * np.sin(th / 2) ** 2 / th**2  # no cancellation
        assert sig.min() >= s_lo - 1e-12 and sig.max() <= s_hi + 1e-12
        assert kap.min() >= k_lo - 1e-12 and kap.max() <= k_hi + 1e-12
        assert sig.min() == pytest.approx(s_lo, abs=1e-6)  # and tight
        assert kap.min() == pytest.approx(k_lo, abs=1e-6)


def test_corner_polynomials_enclose_the_true_field():
    """At random states, D z_dot of the true model lies between the box corners' values."""
    from edubal_drake.analysis.models.nonlinear import paper_dynamics_rational

    problem = roa._Problem(P, K, None, roa.DEFAULT_SCALE)
    sc = problem.scale
    tmax = 0.8
    corners = problem.corners(tmax)
    rng = np.random.default_rng(1)
    for _ in range(40):
        x = rng.uniform(-1, 1, 4) * np.array([3, 20, tmax, 4])
        u = -K @ x
        f, D = paper_dynamics_rational(P, x, u, math.sin(x[2]), math.cos(x[2]))
        true = np.array([D * f[0], D * f[1], D * f[2], f[3]]) / sc
        env = {v: x[i] / sc[i] for i, v in enumerate(problem.z)}
        values = np.array([[p.Evaluate(env) for p in Dzdot] for Dzdot, _ in corners])
        assert np.all(values.min(axis=0) <= true + 1e-9)
        assert np.all(values.max(axis=0) >= true - 1e-9)


def test_certificate_holds_on_dense_samples_of_the_true_dynamics(certificate):
    """V_dot < 0 in the certified set, checked point by point with sin/cos and saturation."""
    c = certificate
    rng = np.random.default_rng(0)
    inside = c.sample(100000, rng)
    boundary = inside / np.sqrt(c.value(inside) / c.rho)[:, None]  # scaled onto V = rho
    for X in (inside, boundary):
        X = X[np.linalg.norm(X, axis=1) > 1e-6]
        assert np.all(true_vdot(c, X) < 0)
    assert np.all(np.linalg.eigvalsh(c.P) > 0)
    # the set reaches into saturation: the checks above cover both saturated regions
    assert c.largest_input > c.u_max
    # the certified tilt from rest is where the theta axis leaves the set {V <= rho}; the set
    # reaches further in tilt with the other states nonzero (a numerical maximization)
    from scipy.optimize import minimize

    t = c.certified_tilt
    axis = np.array([[0.0, 0.0, (1 - 1e-6) * t, 0.0], [0.0, 0.0, (1 + 1e-6) * t, 0.0]])
    inside, outside = c.value(axis)
    assert inside < c.rho < outside
    res = minimize(lambda x: -x[2], np.array([0.0, 0.0, 0.01, 0.0]), method="SLSQP",
                   constraints=[{"type": "ineq", "fun": lambda x: c.rho - x @ c.P @ x}])
    assert -res.fun >= t * (1 - 1e-6)
    # the Lyapunov search improved on the first quadratic
    assert c.tilt_history[-1] > c.tilt_history[0]


def test_largest_input_in_the_set(certificate):
    """max |K x| over the ellipsoid in closed form, against samples on its boundary."""
    X = certificate.sample(20000, np.random.default_rng(2))
    X /= np.sqrt(certificate.value(X) / certificate.rho)[:, None]
    u = np.abs(X @ certificate.K)
    assert u.max() <= certificate.largest_input * (1 + 1e-9)
    assert u.max() == pytest.approx(certificate.largest_input, rel=0.02)


def test_simulation_confirms_the_certificate(certificate):
    check = roa.check_roa(P, certificate, samples=60, rays=4, seed=3)
    assert check.all_samples_converged
    # the certified set lies inside the simulated region: along every ray and from rest
    assert np.all(check.ray_radii_certified <= check.ray_radii_simulated)
    assert certificate.certified_tilt < check.simulated_tilt
    assert check.ratio == pytest.approx(certificate.certified_tilt / check.simulated_tilt)


def test_simulated_boundary_is_a_boundary():
    """Just inside the bisected tilt the loop recovers; just outside it falls (saturated loop)."""
    sim = roa.ClosedLoopSimulator(P, K, roa.wheel_speed_limit(P))
    tilt = sim.boundary_along([0, 0, 1, 0], limit=1.5)
    assert sim.converges([0, 0, 0.98 * tilt, 0])
    assert not sim.converges([0, 0, 1.02 * tilt, 0])
    # without saturation the same loop recovers from far beyond it
    free = roa.ClosedLoopSimulator(P, K, None)
    assert free.converges([0, 0, 1.5 * tilt, 0])


def test_delay_augmented_gain_and_unstable_loop():
    """The continuous equivalent of a delay-augmented gain is the firmware law's DC gain:
    u = -Kx y - k_mu u(k-1) evaluated at z = 1 (the law's own transfer function)."""
    from edubal_drake.controllers.state_feedback import state_feedback_law

    K5 = np.array([-0.3, -2.0, -95.0, -15.0, 0.06])
    law = state_feedback_law(K5, 1, 0.005)
    dc = law.D + law.C @ np.linalg.solve(np.eye(law.states) - law.A, law.B)
    assert -dc[0] == pytest.approx(roa.continuous_equivalent_gain(K5), rel=1e-12)
    with pytest.raises(ValueError, match="unstable"):
        roa.certify_roa(P, np.zeros(4))


def test_the_falsifier_finds_no_counterexample_to_the_certificate(certificate):
    """An optimizer over the certified set (V_dot / V of the true model) and over trajectories
    from its boundary (growth of V, then Drake's simulation to convergence) comes up empty."""
    from edubal_drake.analysis.roa.falsification import falsify_certificate

    found = falsify_certificate(P, certificate, budget=2000, trajectories=30, seed=1)
    assert not found.counterexample, found.to_dict()
    assert found.worst_vdot_ratio < 0 and found.worst_growth <= 1 + 1e-6
    assert len(found.confirmed) == 3 and all(found.confirmed)


def test_the_falsifier_has_teeth_on_an_inflated_set(certificate):
    """The same V at eight times the level (the tilt from rest sqrt(8) times further, past
    where simulation shows the saturated loop falls): the search must find where V grows."""
    import dataclasses

    from edubal_drake.analysis.roa.falsification import falsify_certificate

    inflated = dataclasses.replace(certificate, rho=8 * certificate.rho)
    found = falsify_certificate(P, inflated, budget=2000, trajectories=30, seed=1)
    assert found.counterexample
    assert found.worst_vdot_ratio > 0 and found.worst_growth > 1
    assert inflated.value(found.worst_point)[0] <= inflated.rho * (1 + 1e-9)  # in the set
    # the point is a counterexample of the true model: V_dot > 0 by the tests' own formula
    assert true_vdot(inflated, found.worst_point[None])[0] > 0


def test_volume_fraction_of_the_simulated_region(certificate):
    """Sobol samples of a box: none inside the certified set diverges; the sampled share of the
    box inside the ellipsoid matches its volume in closed form, pi^2 rho^2 / (2 sqrt(det P))."""
    box = 1.05 * np.sqrt(certificate.rho * np.diag(np.linalg.inv(certificate.P)))  # contains it
    vf = roa.simulated_volume_fraction(P, certificate, samples=256, box=tuple(box), seed=2)
    assert vf.samples == 256 and vf.certified_diverging == 0
    assert 0 < vf.certified_converging <= vf.converging <= vf.samples
    assert 0 < vf.fraction <= 1
    ellipsoid = math.pi**2 / 2 * certificate.rho**2 / math.sqrt(np.linalg.det(certificate.P))
    sampled = vf.certified_converging / vf.samples  # every certified sample converged
    assert sampled == pytest.approx(ellipsoid / np.prod(2 * box), rel=0.25)


def _designed(text: str):
    from edubal_drake.controllers import load_controller

    return design_controller(load_controller(text=text), P)


PID = ("controller: {type: pid, kp: 120, ki: 5, kd: 15, speed_gain: 2.5, kp_position: 0.4, "
       "rate_hz: 200}")


def test_the_continuous_law_is_the_inverse_of_the_zero_order_hold():
    """Sampling the continuous equivalent with python-control's zero-order hold gives the
    firmware's discrete law back."""
    import control

    designed = _designed(PID)
    A, B, C, D = roa.continuous_law(designed)
    lin = designed.linear_law().on_y()
    sampled = control.c2d(control.ss(A, B, C, D), lin.dt, method="zoh")
    for mine, theirs in ((sampled.A, lin.A), (sampled.B, lin.B), (sampled.C, lin.C),
                         (sampled.D, lin.D)):
        assert np.allclose(mine, theirs, rtol=1e-9, atol=1e-12)


@pytest.fixture(scope="module")
def dynamic_certificate():  # about a minute: degree-4 SOS in five indeterminates
    designed = _designed(PID)
    return roa.certify_roa(P, None, saturation=True, law=roa.continuous_law(designed))


@pytest.mark.slow
def test_a_dynamic_law_is_certified_on_the_augmented_state(dynamic_certificate):
    """The PID's integrator as a fifth state: V_dot < 0 in the set on dense samples (the true
    model and the law, written here independently), samples converge in Drake, the falsifier
    finds nothing, and the set lies inside what the loop recovers from. (The certified tilt is
    about 7 deg, the search for a law is sensitive to its states' scale; docs/verification.md)."""
    from edubal_drake.analysis.roa.falsification import falsify_certificate

    c = dynamic_certificate
    assert c.states == 5 and c.law is not None and c.certified_tilt > 0
    A, B, C, D = c.law
    Z = c.sample(50000, np.random.default_rng(4))
    Z = Z[np.linalg.norm(Z, axis=1) > 1e-6]
    x, xc = Z[:, :4], Z[:, 4:]
    u = np.clip(xc @ C.T + x @ D.T, -c.u_max, c.u_max)[:, 0]
    zdot = np.hstack([np.array(paper_dynamics(P, x.T, u)).T, xc @ A.T + x @ B.T])
    assert np.all(np.einsum("ni,ij,nj->n", Z, c.P, zdot) < 0)
    check = roa.check_roa(P, c, samples=30, rays=2, seed=5)
    assert check.all_samples_converged and c.certified_tilt < check.simulated_tilt
    found = falsify_certificate(P, c, budget=1500, trajectories=20, seed=2)
    assert not found.counterexample, found.to_dict()


def test_a_runs_verdict_does_not_depend_on_where_it_stops():
    """Issue 23.4: the closed-loop simulator looks at fall and convergence every 0.1 s and ends
    a run once what is left is the linear loop's (LinearTail). Its verdicts on states in and
    beyond the region of attraction are those of runs looked at every 5 ms, without the tail,
    to the 1e-2 neighbourhood (the slow wheel-angle return simulated out)."""
    from edubal_drake.analysis.roa.continuous import ClosedLoopSimulator, wheel_speed_limit

    fast = ClosedLoopSimulator(P, K, wheel_speed_limit(P))
    slow = ClosedLoopSimulator(P, K, wheel_speed_limit(P), check_period=0.005, linear_tilt=0.0)
    rng = np.random.default_rng(8)
    X = rng.uniform(-1, 1, (24, 4)) * np.array([1.0, 10.0, 0.8, 3.0])
    verdicts = [fast.converges(x) for x in X]
    assert verdicts == [slow.converges(x) for x in X]
    assert 0 < sum(verdicts) < len(X)  # both kinds of state
