"""Robust stability by zero exclusion (edubal_drake.analysis.robust.zero_exclusion) against closed
forms, brute-force eigenvalues, the Lyapunov test and dense Monte Carlo on EduBal's ideal loop."""

from __future__ import annotations

import numpy as np
import pytest

from edubal_drake.analysis.robust import AffineFamily, certify_box, robust_stability_margin
from edubal_drake.analysis.robust.interval import IntervalMatrix
from edubal_drake.analysis.robust.zero_exclusion import (
    certify_box_zero_exclusion,
    modal_basis,
    nonsingular_on_cells,
)


def _jury_family():
    """z^2 + a1 z + a0 around (-0.5, 0.2), half widths (0.3, 0.2): Schur exactly for k < 1.4
    (Jury: the binding condition 1 + a1 + a0 = 0.7 - 0.5 k)."""
    M0 = np.zeros((2, 2))
    M0[0, 1] = 1.0
    Ms = [np.array([[0.0, 0.0], [0.0, -1.0]]), np.array([[0.0, 0.0], [-1.0, 0.0]])]
    return AffineFamily(M0, Ms, [-0.5, 0.2], [0.3, 0.2], discrete=True, keys=("a1", "a0"))


@pytest.mark.parametrize("scale, stable", [(1.2, True), (1.38, True), (1.42, False), (2.0, False)])
def test_zero_exclusion_proves_the_jury_box_exactly_where_it_is_stable(scale, stable):
    cert = certify_box_zero_exclusion(_jury_family(), scale, max_boxes=4000)
    if stable:
        assert cert.certified
    else:
        assert not cert.certified


def test_a_cell_where_a_member_has_an_eigenvalue_on_the_circle_is_never_passed():
    """Members M = A + s I of an interval matrix (s in [-d, d] on the diagonal), A with the pair
    rho e^{+-i t0} in a rotated basis: the member with |rho e^{i t0} + s| = 1 has its
    eigenvalue on the circle at t* = angle(rho e^{i t0} + s); the cell holding t* must fail.
    With the radius too small to reach the circle, most cells pass."""
    rng = np.random.default_rng(3)
    edges = np.linspace(0, np.pi, 129)
    centre, half = 0.5 * (edges[:-1] + edges[1:]), 0.5 * np.diff(edges) * (1 + 1e-12)
    for trial in range(20):
        t0, rho = rng.uniform(0.2, 2.9), rng.uniform(0.9, 0.98)
        Q = np.linalg.qr(rng.normal(size=(5, 5)))[0]
        D = np.zeros((5, 5))
        D[0:2, 0:2] = rho * np.array([[np.cos(t0), -np.sin(t0)], [np.sin(t0), np.cos(t0)]])
        D[2:, 2:] = np.diag(rng.uniform(-0.5, 0.5, 3))
        A = Q @ D @ Q.T
        lam = rho * np.exp(1j * t0)
        # the real shift s > 0 that puts lam + s on the unit circle
        s_star = -lam.real + np.sqrt(lam.real**2 - (abs(lam)**2 - 1))
        t_star = np.angle(lam + s_star)
        T, X = modal_basis(A, True)
        XT = IntervalMatrix(X) @ IntervalMatrix(T)
        # A is normal: no member moves an eigenvalue by more than ||E||_2 <= d (Bauer-Fike), so
        # with d = (1 - rho) / 2 none reaches the circle
        for d, reaches in ((1.05 * s_star, True), (0.5 * (1 - rho), False)):
            members = IntervalMatrix(A, d * np.eye(5))
            modal = IntervalMatrix(X) @ members @ IntervalMatrix(T)
            ok = nonsingular_on_cells(XT, modal, np.exp(1j * centre), half)
            if reaches:
                holding = (edges[:-1] <= t_star) & (t_star <= edges[1:])
                assert holding.any() and not ok[holding].any()
            else:
                assert ok.mean() > 0.5     # the test is not vacuous


def test_the_margin_with_zero_exclusion_brackets_the_jury_closed_form():
    result = robust_stability_margin(_jury_family(), tolerance=0.02, seconds=30,
                                     method="zero exclusion")
    assert result.lower <= 1.4 <= result.upper
    assert result.gap <= 0.02
    assert result.certificate.method == "zero exclusion"
    assert "no eigenvalue on the stability boundary" in result.statement()


@pytest.fixture(scope="module")
def ideal_family():
    from edubal_drake.analysis.robust.families import IDEAL_KEYS, IdealFamily
    from edubal_drake.controllers import design_controller
    from edubal_drake.verify.spec import load_spec, spec_params, spec_uncertainty

    spec = load_spec("examples/specs/paper_lqr4.yaml")
    params = spec_params(spec)
    box = [u for u in spec_uncertainty(spec) if u.key in IDEAL_KEYS]
    return IdealFamily(params, box, design_controller(spec.controller, params))


def test_edubals_ideal_box_is_proved_where_the_lyapunov_test_is_not(ideal_family):
    """The paper LQR's ideal loop over half its box (l, m, t_em, K): zero exclusion proves it;
    one quadratic Lyapunov function a sub-box does not in the same time (its slow wheel mode
    leaves a decrease margin of about 4e-4); 1e5 robots of the box sample stable."""
    import time

    start = time.perf_counter()
    cert = certify_box_zero_exclusion(ideal_family, 0.5, max_boxes=6000)
    spent = time.perf_counter() - start
    assert cert.certified
    # the same wall time (a bound on the effort, not a timing assertion: the Lyapunov test
    # would need orders of magnitude more)
    assert not certify_box(ideal_family, 0.5, max_boxes=10**6,
                           deadline=time.perf_counter() + spent).certified
    rng = np.random.default_rng(8)
    pts = ideal_family.centre + 0.5 * ideal_family.half_width * rng.uniform(-1, 1, (100_000, 4))
    radius = np.abs(np.linalg.eigvals(ideal_family.matrices(pts))).max()
    assert radius < 1
