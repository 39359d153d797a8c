"""The polytopic region-of-attraction certificate against the true model, simulation and the SOS one.

The exact decomposition of the tilt acceleration against the model evaluated point by point;
the interval rectangle against the coefficients at points of the box; the certificate against
V_dot of the true trigonometric model at dense samples, against Drake's simulation (the
recoverable tilt, and the issue's ratios: 0.6 saturated, 0.5 unsaturated), against a
falsification search, and against the independent SOS certificate of the same loop.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from edubal_drake.analysis import roa
from edubal_drake.analysis.nonlinear import paper_dynamics
from edubal_drake.analysis.roa_falsification import falsify_certificate
from edubal_drake.analysis.roa_lmi import Interval, linearization, q_coefficients
from edubal_drake.analysis.roa_polytopic import certify_roa_polytopic, coefficient_corners
from edubal_drake.controllers import ControllerConfig, design_controller
from edubal_drake.params import Params

from .test_roa import true_vdot

P = Params()
K = design_controller(ControllerConfig(type="lqr4", design="continuous"), P).state_feedback


@pytest.fixture(scope="module", params=[True, False], ids=["saturated", "unsaturated"])
def certificate(request):
    return certify_roa_polytopic(P, K, saturation=request.param)


def test_the_tilt_acceleration_is_its_linearization_plus_q_exactly():
    A, B = linearization(P)
    rng = np.random.default_rng(0)
    for _ in range(200):
        x = rng.uniform(-1, 1, 4) * np.array([3.0, 20.0, 1.4, 8.0])
        a = rng.uniform(-40, 40)
        theta_dd = paper_dynamics(P, x, a)[3]
        point = Interval(np.array([x[2]]))
        c_theta, c_p = q_coefficients(P, A, point, Interval(np.array([x[3]])))
        phi_dd = (P.servo.K * a - x[1]) / P.servo.t_em
        for v in (c_theta.lo, c_theta.hi):  # the point interval: lo and hi one ulp apart
            for w in (c_p.lo, c_p.hi):
                linear = A[3] @ x + B[3, 0] * a
                assert theta_dd == pytest.approx(linear + v[0] * x[2] + w[0] * phi_dd,
                                                 rel=1e-9, abs=1e-9)


def test_the_rectangle_encloses_the_coefficients_over_the_box():
    A, _ = linearization(P)
    corners = coefficient_corners(P, A, 0.9, 6.0)
    lo, hi = corners.min(axis=0), corners.max(axis=0)
    rng = np.random.default_rng(1)
    th = rng.uniform(-0.9, 0.9, 2000)
    w = rng.uniform(-6.0, 6.0, 2000)
    m, r, l, g = P.robot.m, P.robot.r, P.robot.l, P.robot.g
    D = m * (2 * l**2 + 2 * r * l * np.cos(th) + r**2)
    c_theta = (g * l * m + r * l * m * w**2) * np.sinc(th / np.pi) / D - A[3, 2]
    h = -r * m * (l * np.cos(th) + r) / D
    c_p = h + r * m * (l + r) / (m * (2 * l**2 + 2 * r * l + r**2))
    assert np.all((lo[0] <= c_theta) & (c_theta <= hi[0]))
    assert np.all((lo[1] <= c_p) & (c_p <= hi[1]))
    assert coefficient_corners(P, A, math.pi / 2, 1.0) is None  # beyond 90 deg: refused


def test_v_decreases_on_dense_samples_of_the_true_dynamics(certificate):
    c = certificate
    rng = np.random.default_rng(2)
    inside = c.sample(100000, rng)
    boundary = inside / np.sqrt(c.value(inside) / c.rho)[:, None]
    for X in (inside, boundary):
        X = X[np.linalg.norm(X, axis=1) > 1e-6]
        assert np.all(true_vdot(c, X) < 0)
    if c.u_max is not None:
        assert c.largest_input > c.u_max  # the set reaches into saturation (both regions)


def test_the_ratios_of_the_issue_against_drakes_simulation(certificate):
    """Certified tilt from rest against the recoverable tilt found by Drake's simulation
    (bisection): at least 0.6 of it saturated, 0.5 without saturation; below it of course."""
    c = certificate
    sim = roa.ClosedLoopSimulator(P, c.K, c.u_max)
    simulated = sim.boundary_along([0, 0, 1, 0], limit=math.pi / 2 - 1e-3)
    target = 0.6 if c.u_max is not None else 0.5
    assert target * simulated <= c.certified_tilt < simulated
    rng = np.random.default_rng(3)
    assert all(sim.converges(x) for x in c.sample(20, rng))


def test_the_falsifier_finds_nothing_and_finds_an_inflated_set(certificate):
    found = falsify_certificate(P, certificate, budget=1500, trajectories=20, refine=20)
    assert not found.counterexample, found.to_dict()
    inflated = dataclasses.replace(certificate, rho=certificate.rho * 4)
    found = falsify_certificate(P, inflated, budget=1500, trajectories=20, refine=20)
    assert found.counterexample


def test_the_sos_certificate_of_the_same_loop_lies_below_the_simulation_too():
    """Two proofs of the same claim by different means (SOS with trigonometric sector boxes;
    LMI with exact coefficients): both below the simulated tilt; the LMI's is the larger."""
    sos = roa.certify_roa(P, K, saturation=False)
    lmi = certify_roa_polytopic(P, K, saturation=False)
    simulated = roa.ClosedLoopSimulator(P, K, None).boundary_along(
        [0, 0, 1, 0], limit=math.pi / 2 - 1e-3)
    assert sos.certified_tilt < lmi.certified_tilt < simulated


def test_a_dynamic_law_on_the_augmented_state():
    """A PID law (two states) by its continuous equivalent: the certificate's V decreases on
    dense samples of the augmented true field, and the samples converge in simulation."""
    from edubal_drake.controllers import load_controller

    from .conftest import REPO

    designed = design_controller(load_controller(REPO / "examples/controllers/pid.yaml"), P)
    law = roa.continuous_law(designed)
    c = certify_roa_polytopic(P, None, saturation=True, law=law)
    assert c.states == 4 + law[0].shape[0]
    rng = np.random.default_rng(4)
    Z = c.sample(50000, rng)
    Z = Z[np.linalg.norm(Z, axis=1) > 1e-6]
    f = roa.closed_loop_field(P, c, Z)
    assert np.all(np.einsum("ni,ij,nj->n", Z, c.P, f) < 0)
    sim = roa.ClosedLoopSimulator(P, None, c.u_max, law=c.law)
    assert all(sim.converges(z) for z in c.sample(10, rng))
    assert c.certified_tilt > math.radians(5)
