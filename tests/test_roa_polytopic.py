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

from edubal_drake.analysis.models.nonlinear import paper_dynamics
from edubal_drake.analysis.roa import continuous as roa
from edubal_drake.analysis.roa.falsification import falsify_certificate
from edubal_drake.analysis.roa.lmi import Interval, linearization, q_coefficients
from edubal_drake.analysis.roa.polytopic import (
    certify_roa_box,
    certify_roa_polytopic,
    coefficient_corners,
)
from edubal_drake.controllers import ControllerConfig, design_controller
from edubal_drake.params import Params

from .test_roa import true_vdot

P = Params()
K = design_controller(ControllerConfig(type="lqr4", design="continuous"), P).state_feedback


METHODS = {"alternation": certify_roa_polytopic, "box optimum": certify_roa_box}


@pytest.fixture(scope="module", params=[(m, s) for m in METHODS for s in (True, False)],
                ids=[f"{m}-{'saturated' if s else 'unsaturated'}" for m in METHODS
                     for s in (True, False)])
def certificate(request):
    method, saturation = request.param
    return METHODS[method](P, K, saturation=saturation)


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
        vdot = true_vdot(c, X)
        assert np.all(vdot < 0)
        # and by the margin the certificate states: V_dot <= -eps |z / scale|^2
        assert c.margin > 0
        scaled = X / np.asarray(roa.DEFAULT_SCALE)
        assert np.all(vdot <= -c.margin * np.einsum("ni,ni->n", scaled, scaled) * (1 - 1e-9))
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


@pytest.mark.parametrize("method", list(METHODS))
def test_a_dynamic_law_on_the_augmented_state(method):
    """A PID law (two states) by its continuous equivalent: the certificate's V decreases on
    dense samples of the augmented true field, and the samples converge in simulation."""
    from edubal_drake.controllers import load_controller

    from .conftest import REPO

    designed = design_controller(load_controller(REPO / "examples/controllers/pid.yaml"), P)
    law = roa.continuous_law(designed)
    c = METHODS[method](P, None, saturation=True, law=law)
    assert c.states == 4 + law[0].shape[0]
    rng = np.random.default_rng(4)
    Z = c.sample(50000, rng)
    Z = Z[np.linalg.norm(Z, axis=1) > 1e-6]
    f = roa.closed_loop_field(P, c, Z)
    assert np.all(np.einsum("ni,ij,nj->n", Z, c.P, f) < 0)
    sim = roa.ClosedLoopSimulator(P, None, c.u_max, law=c.law)
    assert all(sim.converges(z) for z in c.sample(10, rng))
    assert c.certified_tilt > math.radians(5)


def test_the_box_optimum_is_a_property_of_the_loop_not_of_a_search_path():
    """Issue 23.2: the gain row changed by 1e-9 (relative) either way, or rounded to 8
    decimals, moves the certified tilt by under 1 % (the alternation moved by up to 8 %:
    25.8 deg nominal, 23.8 deg at 1 + 1e-9 for the 200 Hz dLQR the paper spec runs)."""
    from edubal_drake.verify import load_spec
    from edubal_drake.verify.checks import spec_params

    from .conftest import REPO

    spec = load_spec(REPO / "examples/specs/paper_lqr4.yaml")
    params, gain = spec_params(spec), np.asarray(spec.designed.state_feedback, dtype=float)
    tilts = [certify_roa_box(params, k).certified_tilt
             for k in (gain, gain * (1 + 1e-9), gain * (1 - 1e-9), np.round(gain, 8))]
    assert max(tilts) - min(tilts) < 0.01 * min(tilts), np.degrees(tilts)


@pytest.mark.parametrize("controller", ["paper_lqr4.yaml", "lqr_weights.yaml", "pid.yaml"])
def test_the_box_optimum_is_not_below_the_alternation(controller):
    """The certified tilt of the box optimum against the alternation it replaces in verify,
    on example controllers (a static row, another row, a law with two states)."""
    from edubal_drake.controllers import load_controller

    from .conftest import REPO

    designed = design_controller(load_controller(REPO / "examples/controllers" / controller), P)
    gain = designed.state_feedback
    law = roa.continuous_law(designed) if gain is None else None
    old = certify_roa_polytopic(P, gain, law=law)
    new = certify_roa_box(P, gain, law=law)
    assert new.certified_tilt >= old.certified_tilt
