"""Certified robust stability margins (edubal_drake.analysis.robust), checked against exact
arithmetic, closed forms, a published toolbox example and the project's other models."""

from __future__ import annotations

import itertools
import math
from fractions import Fraction

import numpy as np
import pytest

from edubal_drake.analysis.robust import (
    AffineFamily,
    FormulaFamily,
    certify_box,
    destabilizing_point,
    robust_stability_margin,
)
from edubal_drake.analysis.robust.interval import (
    Interval,
    IntervalMatrix,
    certainly_positive_definite,
    dual_variables,
    expm,
)


def _inside(lo, hi, exact) -> bool:
    return Fraction(float(lo)) <= exact <= Fraction(float(hi))


# ---------------------------------------------------------------------------- intervals
def test_interval_operations_enclose_the_exact_rational_results():
    rng = np.random.default_rng(0)
    for _ in range(300):
        a, b, c, d = rng.normal(size=4) * 10.0 ** rng.integers(-8, 8, 4)
        x, y = Interval(min(a, b), max(a, b)), Interval(min(c, d), max(c, d))
        X = [Fraction(float(v)) for v in (x.lo, x.hi)]
        Y = [Fraction(float(v)) for v in (y.lo, y.hi)]
        for op, f in (("+", lambda p, q: p + q), ("-", lambda p, q: p - q),
                      ("*", lambda p, q: p * q)):
            z = f(x, y)
            for p, q in itertools.product(X, Y):
                assert _inside(z.lo, z.hi, f(p, q)), op
        if not (y.lo <= 0 <= y.hi):
            z = x / y
            for p, q in itertools.product(X, Y):
                assert _inside(z.lo, z.hi, p / q)


def test_interval_matrix_product_encloses_exact_products_of_its_members():
    rng = np.random.default_rng(1)
    A = IntervalMatrix(rng.normal(size=(5, 5)), np.abs(rng.normal(size=(5, 5))) * 1e-3)
    B = IntervalMatrix(rng.normal(size=(5, 5)) * 1e3, np.abs(rng.normal(size=(5, 5))))
    C = A @ B
    for _ in range(20):
        a = A.mid + A.rad * rng.choice([-1.0, 1.0], size=(5, 5))
        b = B.mid + B.rad * rng.choice([-1.0, 1.0], size=(5, 5))
        for i, j in itertools.product(range(5), range(5)):
            exact = sum(Fraction(float(a[i, k])) * Fraction(float(b[k, j])) for k in range(5))
            assert _inside(C.mid[i, j] - C.rad[i, j], C.mid[i, j] + C.rad[i, j], exact)


def _exact_expm(M: np.ndarray, terms: int = 60) -> list:
    """exp(M) by the Taylor series in exact rationals (M small: the tail is below 1e-40)."""
    n = len(M)
    F = [[Fraction(float(v)) for v in row] for row in M]
    power = [[Fraction(int(i == j)) for j in range(n)] for i in range(n)]
    total = [row[:] for row in power]
    for k in range(1, terms):
        power = [[sum(power[i][m] * F[m][j] for m in range(n)) / k for j in range(n)]
                 for i in range(n)]
        total = [[total[i][j] + power[i][j] for j in range(n)] for i in range(n)]
    return total


@pytest.mark.parametrize("scale", [0.3, 2.5])
def test_interval_expm_encloses_the_exact_exponential(scale):
    rng = np.random.default_rng(2)
    M = rng.normal(size=(3, 3))
    M *= scale / np.abs(M).sum(axis=1).max()
    E = expm(IntervalMatrix(M))
    exact = _exact_expm(M, terms=60 if scale < 1 else 90)
    for i, j in itertools.product(range(3), range(3)):
        assert _inside(E.mid[i, j] - E.rad[i, j], E.mid[i, j] + E.rad[i, j], exact[i][j])
    assert E.rad.max() < 1e-12


def test_positive_definiteness_is_proved_only_when_every_member_is_definite():
    mid = np.diag([1e-3, 1.0, 2.0])
    assert certainly_positive_definite(IntervalMatrix(mid, np.full((3, 3), 1e-5)))
    rad = np.zeros((3, 3))
    rad[0, 0] = 2e-3   # holds diag(-1e-3, 1, 2), indefinite
    assert not certainly_positive_definite(IntervalMatrix(mid, rad))
    assert not certainly_positive_definite(IntervalMatrix(np.diag([1.0, -1e-12, 1.0])))


def test_dual_numbers_enclose_the_exact_partial_derivatives_over_the_box():
    lo, hi = np.array([[1.0, 2.0]]), np.array([[1.2, 2.5]])
    x, y = dual_variables(lo, hi)
    f = x * y / ((x + y) ** 2)          # df/dx = y (y - x) / (x + y)^3
    rng = np.random.default_rng(3)
    for px, py in rng.uniform(lo[0], hi[0], (50, 2)):
        assert f.value.lo[0] <= px * py / (px + py) ** 2 <= f.value.hi[0]
        dx = py * (py - px) / (px + py) ** 3
        dy = px * (px - py) / (px + py) ** 3
        assert f.grad.lo[0, 0] <= dx <= f.grad.hi[0, 0]
        assert f.grad.lo[1, 0] <= dy <= f.grad.hi[1, 0]


# ---------------------------------------------------------------------------- closed forms
def _cubic_family():
    """The companion matrix of s^3 + a2 s^2 + a1 s + a0 around (3, 3, 1), half widths (1, 1, 0.5)."""
    M0 = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, 0.0]])
    Ms = [np.zeros((3, 3)) for _ in range(3)]
    Ms[0][2, 2], Ms[1][2, 1], Ms[2][2, 0] = -1.0, -1.0, -1.0
    return AffineFamily(M0, Ms, [3.0, 3.0, 1.0], [1.0, 1.0, 0.5], keys=("a2", "a1", "a0"))


def test_interval_cubic_margin_brackets_the_kharitonov_routh_closed_form():
    """Kharitonov (1978): an interval polynomial of degree 3 is Hurwitz iff its Kharitonov
    polynomials are; the binding one has a2, a1 low and a0 high, and Routh-Hurwitz
    (a2 a1 > a0) gives (3 - k)^2 = 1 + 0.5 k, k* = (6.5 - sqrt(10.25)) / 2 = 1.64922."""
    exact = (6.5 - math.sqrt(10.25)) / 2
    result = robust_stability_margin(_cubic_family(), tolerance=0.02, seconds=60)
    assert result.lower <= exact <= result.upper
    assert result.gap <= 0.02
    point = result.destabilizing.values
    assert point["a2"] < 3 and point["a1"] < 3 and point["a0"] > 1
    # Dense Monte Carlo inside the certified box finds no unstable loop.
    fam = _cubic_family()
    rng = np.random.default_rng(4)
    pts = fam.centre + result.lower * fam.half_width * rng.uniform(-1, 1, (100_000, 3))
    assert np.linalg.eigvals(fam.matrices(pts)).real.max() < 0


def test_second_order_discrete_margin_brackets_the_jury_closed_form():
    """z^2 + a1 z + a0 is Schur iff |a0| < 1 and 1 +- a1 + a0 > 0 (Jury); around (-0.5, 0.2)
    with half widths (0.3, 0.2) the binding condition is 1 + a1 + a0 = 0.7 - 0.5 k: k* = 1.4."""
    M0 = np.zeros((2, 2))
    M0[0, 1] = 1.0
    Ms = [np.array([[0.0, 0.0], [0.0, -1.0]]), np.array([[0.0, 0.0], [-1.0, 0.0]])]
    fam = AffineFamily(M0, Ms, [-0.5, 0.2], [0.3, 0.2], discrete=True, keys=("a1", "a0"))
    result = robust_stability_margin(fam, tolerance=0.02, seconds=60)
    assert result.lower <= 1.4 <= result.upper
    assert result.gap <= 0.02
    assert result.destabilizing.mode["frequency_rad_s"] == pytest.approx(0.0, abs=1e-6)  # z = 1


def test_published_robstab_example_two_masses_and_a_spring():
    """MathWorks, Robust Control Toolbox, "Robust Stability and Worst-Case Gain of Uncertain
    System": m1, m2, k = 1 +- 20 %, C = 100 ((s + 1) / (0.001 s + 1))^3, unity feedback;
    robstab: margin in [2.8826, 2.8864], critical frequency 575.0339 rad/s, wcu k = 1.5773."""
    import control

    s = control.tf("s")
    C = control.ss(100 * ((s + 1) / (0.001 * s + 1)) ** 3)
    Ac, Bc, Cc, Dc = (np.asarray(M, dtype=float) for M in (C.A, C.B, C.C, C.D))

    def closed_loop(k, m1, m2):
        # m1 x1'' = u - k (x1 - x2), m2 x2'' = k (x1 - x2), u = C (0 - x2).
        d = float(Dc[0, 0])
        rows = [[0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0],
                [-(k / m1), 0.0, k / m1 - d / m1, 0.0] + [float(Cc[0, j]) / m1 for j in range(3)],
                [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0],
                [k / m2, 0.0, -(k / m2), 0.0, 0.0, 0.0, 0.0]]
        for i in range(3):
            rows.append([0.0, 0.0, -float(Bc[i, 0]), 0.0] + [float(Ac[i, j]) for j in range(3)])
        return rows

    fam = FormulaFamily(closed_loop, ("k", "m1", "m2"), [1.0, 1.0, 1.0], [0.2, 0.2, 0.2],
                        max_scale=4.9)
    found = destabilizing_point(fam)
    assert 2.8826 - 1e-3 <= found.scale <= 2.8864 + 1e-3
    assert found.values["k"] == pytest.approx(1.5773, abs=1e-3)
    assert found.mode["frequency_rad_s"] == pytest.approx(575.0339, rel=1e-3)
    assert found.measure >= 0
    # Just inside the destabilizing point the loop is stable.
    inside = fam.centre + 0.99 * (np.array(list(found.values.values())) - fam.centre)
    assert np.linalg.eigvals(fam.matrices(inside[None])[0]).real.max() < 0


@pytest.mark.parametrize("method", ["both", "zero exclusion", "lyapunov"])
def test_the_lower_bound_never_exceeds_the_upper_bound_on_random_families(method):
    rng = np.random.default_rng(5)
    for trial in range(4):
        discrete = bool(trial % 2)
        n = 3
        M0 = rng.normal(size=(n, n))
        lam = np.linalg.eigvals(M0)
        M0 = M0 / (1.5 * np.abs(lam).max()) if discrete else M0 - (lam.real.max() + 1.0) * np.eye(n)
        Ms = [0.2 * rng.normal(size=(n, n)) for _ in range(2)]
        fam = AffineFamily(M0, Ms, [0.0, 0.0], [1.0, 1.0], discrete=discrete)
        result = robust_stability_margin(fam, seconds=8, k_max=20, method=method)
        assert result.lower <= result.upper
        if result.lower > 0:
            pts = result.lower * rng.uniform(-1, 1, (5000, 2))
            eig = np.linalg.eigvals(fam.matrices(pts))
            assert (np.abs(eig).max() < 1) if discrete else (eig.real.max() < 0)


def test_an_unstable_sub_box_centre_stops_the_proof():
    cert = certify_box(_cubic_family(), 1.8)
    assert not cert.certified and cert.unstable_centre is not None


# ---------------------------------------------------------------------------- EduBal's loops
@pytest.fixture(scope="module")
def paper_lqr4():
    from edubal_drake.controllers import design_controller
    from edubal_drake.verify.spec import load_spec, spec_params, spec_uncertainty

    spec = load_spec("examples/specs/paper_lqr4.yaml")
    params = spec_params(spec)
    return params, design_controller(spec.controller, params), spec_uncertainty(spec)


def test_ideal_family_is_the_ideal_model_drake_linearizes(paper_lqr4):
    """The family's loop at a point equals the ideal model built on Drake's linearization of
    that robot (IdealModel of linearize_servo_plant), and its enclosures hold sampled loops."""
    from edubal_drake.analysis.models.as_run import IdealModel
    from edubal_drake.analysis.robust.families import IdealFamily
    from edubal_drake.linearize import linearize_servo_plant
    from edubal_drake.params import copy_params

    params, designed, uncertain = paper_lqr4
    fam = IdealFamily(params, uncertain, designed)
    rng = np.random.default_rng(6)
    pts = fam.centre + fam.half_width * rng.uniform(-1, 1, (3, len(fam.keys)))
    mats = fam.matrices(pts)
    for point, F in zip(pts, mats):
        p = copy_params(params, {k: float(v) for k, v in zip(fam.keys, point)}).validate()
        model = linearize_servo_plant(p)
        ref = IdealModel(np.asarray(model.A), np.asarray(model.B), designed.linear_law(),
                         designed.delay_samples, p.robot.r).closed_loop()
        assert np.allclose(F, ref, rtol=1e-7, atol=1e-9)
    lo, hi = fam.centre - 0.1 * fam.half_width, fam.centre + 0.1 * fam.half_width
    inside = lo + (hi - lo) * rng.random((200, len(fam.keys)))
    enclosure = fam.enclosure(lo[None], hi[None])
    assert enclosure.contains(fam.matrices(inside)).all()
    Fc, J = fam.centred(lo[None], hi[None])
    c = 0.5 * (lo + hi)
    bound = Fc.rad[0] + sum((hi[i] - c[i]) * J[i, 0].magnitude() for i in range(len(fam.keys)))
    assert np.all(np.abs(fam.matrices(inside) - Fc.mid[0]) <= bound)


def test_as_run_family_is_the_as_run_model_on_each_robot(paper_lqr4):
    """The family (the generated rolling equations on intervals, the lifted frame composed in
    interval arithmetic) equals AsRunModel.with_plant (numba kernels, scipy expm, the frame
    code the margins use) on sampled robots; the enclosures hold them; the interval rolling
    parameters hold Drake's reading of each robot's URDF."""
    from edubal_drake.analysis.models.as_run import as_run_model
    from edubal_drake.analysis.robust.families import AsRunFamily, rolling_parameter_enclosure
    from edubal_drake.params import copy_params
    from edubal_drake.rolling import rolling_parameters

    params, designed, uncertain = paper_lqr4
    model = as_run_model(params, designed)
    box = [u for u in uncertain if u.key.startswith("robot.")]
    from edubal_drake.analysis.robust.sampled import Uncertain

    box += [Uncertain("robot.r", 0.038, 0.042), Uncertain("robot.g", 9.7, 9.9)]
    fam = AsRunFamily(params, box, model)
    rng = np.random.default_rng(7)
    lo, hi = fam.centre - 0.05 * fam.half_width, fam.centre + 0.05 * fam.half_width
    pts = lo + (hi - lo) * rng.random((3, len(fam.keys)))
    mats = fam.matrices(pts)
    enclosure = fam.enclosure(lo[None], hi[None])
    for point, F in zip(pts, mats):
        p = copy_params(params, {k: float(v) for k, v in zip(fam.keys, point)}).validate()
        ref = model.with_plant(p).closed_loop()
        assert np.allclose(F, ref, rtol=1e-8, atol=1e-8 * np.abs(ref).max())
        assert enclosure.contains(ref[None]).all()
        values = {k: Interval(float(v)) for k, v in zip(fam.keys, point)}
        enclosed, _ = rolling_parameter_enclosure(params, values)
        drake = rolling_parameters(p)
        for e, d in zip(enclosed, drake):
            e = e if isinstance(e, Interval) else Interval(e)
            assert e.lo - 1e-12 * abs(d) <= d <= e.hi + 1e-12 * abs(d)


def test_destabilizing_points_are_unstable_in_the_projects_other_models(paper_lqr4):
    """The upper bounds' points: the ideal one is unstable by robust.sampled.stability_measure
    (the Monte Carlo's batched model) and stable just inside; the as-run one by
    as_run_stability_measure (the firmware as built on that robot's plant)."""
    from edubal_drake.analysis.models.as_run import as_run_model
    from edubal_drake.analysis.robust.families import AsRunFamily, IdealFamily
    from edubal_drake.analysis.robust.sampled import as_run_stability_measure, stability_measure

    params, designed, uncertain = paper_lqr4
    law = designed.linear_law()
    fam = IdealFamily(params, uncertain, designed)
    found = destabilizing_point(fam, random_directions=16)
    assert 1.0 < found.scale < 64
    point = np.array([found.values[k] for k in fam.keys])

    def ideal(p):
        return stability_measure(params, {k: np.array([v]) for k, v in zip(fam.keys, p)}, law,
                                 1.0 / designed.period, designed.delay_samples)[0]

    assert ideal(point) >= -1e-9
    assert ideal(fam.centre + 0.98 * (point - fam.centre)) < 0
    model = as_run_model(params, designed)
    ar = AsRunFamily(params, [u for u in uncertain if u.key.startswith("robot.")], model)
    found = destabilizing_point(ar, random_directions=8)
    assert found is not None and found.scale > 1.0
    values = {k: np.array([v]) for k, v in found.values.items()}
    assert as_run_stability_measure(params, values, model)[0] >= -1e-9
    inside = {k: np.array([c + 0.98 * (found.values[k] - c)]) for k, c in zip(ar.keys, ar.centre)}
    assert as_run_stability_measure(params, inside, model)[0] < 0
    assert found.mode["frequency_rad_s"] >= 0 and found.mode["growth_rate_per_s"] >= -1e-6


@pytest.mark.slow
def test_the_as_run_destabilizing_robot_oscillates_as_predicted_in_the_full_diagram():
    """The as-run upper bound's robot, 10 % beyond and inside it along its ray: the full
    nonlinear diagram (station and firmware, the firmware built for the nominal robot, voltage
    limit lifted: a small-signal test) oscillates at the critical mode's frequency, growing
    outside and decaying inside at the rates of the family's eigenvalue, to 10 % (measured:
    265.6 rad/s against 263.9, -4.59 and 4.64 1/s against -4.61 and 4.68)."""
    from edubal_drake.analysis.models.as_run import as_run_model
    from edubal_drake.analysis.robust.families import AsRunFamily
    from edubal_drake.closed_loop import build_closed_loop, simulate
    from edubal_drake.controllers import design_controller
    from edubal_drake.params import copy_params
    from edubal_drake.station import StationOptions
    from edubal_drake.verify.spec import load_spec, spec_params, spec_uncertainty

    spec = load_spec("examples/specs/paper_lqr4.yaml")
    quiet = {"motor.backlash_deg": 0.0, "sensors.accel_noise_std": 0.0,
             "sensors.gyro_noise_std": 0.0, "sensors.gyro_bias": [0.0, 0.0, 0.0],
             "sensors.encoder_counts_per_rev": 1e12, "supervisor.start_armed": True,
             "supervisor.soft_start_time": 0.0, "motor.voltage_limit": 1e4}
    params = copy_params(spec_params(spec), quiet).validate()
    designed = design_controller(spec.controller, params)
    fam = AsRunFamily(params, [u for u in spec_uncertainty(spec) if u.key.startswith("robot.")],
                      as_run_model(params, designed))
    found = destabilizing_point(fam, random_directions=8)
    omega = found.mode["frequency_rad_s"]
    assert omega > 50   # a fast mode of the 1 kHz pipeline, not the slow balance
    point = np.array([found.values[k] for k in fam.keys])
    for scale in (0.9, 1.1):
        q = fam.centre + scale * (point - fam.centre)
        eig = np.linalg.eigvals(fam.matrices(q[None])[0])
        angle = omega * fam.period
        lam = eig[np.argmin(np.abs(np.abs(np.angle(eig)) - angle))]
        predicted = math.log(abs(lam)) / fam.period
        robot = copy_params(params, dict(zip(fam.keys, map(float, q))))
        options = StationOptions(plant="rolling", time_step=0.5e-3,
                                 initial_theta=robot.robot.equilibrium_tilt + math.radians(0.5))
        loop = build_closed_loop(robot, designed, options, None, log_period=0.001,
                                 firmware_params=params)
        run = simulate(loop, 1.3)
        theta = run.get("theta") - robot.robot.equilibrium_tilt
        fast = theta - np.convolve(theta, np.ones(25) / 25, mode="same")   # slow motion out
        t = run.time
        window = (t > 0.3) & (t < 1.2)
        spectrum = np.abs(np.fft.rfft(fast[window] * np.hanning(window.sum())))
        freqs = 2 * math.pi * np.fft.rfftfreq(window.sum(), d=float(t[1] - t[0]))
        assert freqs[np.argmax(spectrum)] == pytest.approx(omega, rel=0.05), scale
        early = np.sqrt(np.mean(fast[(t > 0.3) & (t < 0.6)] ** 2))
        late = np.sqrt(np.mean(fast[(t > 0.9) & (t < 1.2)] ** 2))
        rate = math.log(late / early) / 0.6
        assert np.sign(rate) == np.sign(predicted) == (1 if scale > 1 else -1), (scale, rate)
        print(f"scale {scale}: frequency {freqs[np.argmax(spectrum)]:.1f} (mode {omega:.1f}) rad/s, "
              f"growth {rate:.2f} (eigenvalue {predicted:.2f}) 1/s")
        assert rate == pytest.approx(predicted, rel=0.1), (scale, rate, predicted)
