"""The ``hinf`` controller type against independent numbers: the paper's transfer function, the
weighted closed loop evaluated by hand from G, K and the weights, python-control's own
``mixsyn``, the optimality of gamma against other stabilizing laws, and the continuous cascade
the sampled law must reproduce."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from edubal_drake.controllers import Hinf, design_controller, dump_controller, load_controller
from edubal_drake.controllers.hinf import residualize_fast_modes
from edubal_drake.controllers.transfer_function import TfTerm
from edubal_drake.linearize import linearize_servo_plant
from edubal_drake.params import Params, ParamsError

from .conftest import REPO

PARAMS = Params()
EXAMPLE = REPO / "examples" / "controllers" / "hinf_mixsyn.yaml"
FREQUENCIES = np.logspace(-4, 3.5, 4000)


def _response(system, s: complex) -> np.ndarray:
    A, B, C, D = (np.asarray(m, dtype=float) for m in (system.A, system.B, system.C, system.D))
    if not A.size:
        return D.astype(complex)
    return C @ np.linalg.solve(s * np.eye(A.shape[0]) - A, B) + D


def _tf(term: TfTerm | None, s: complex) -> complex:
    if term is None:
        return 0.0
    return np.polyval(term.num, s) / np.polyval(term.den, s)


def _weighted_norm(config: Hinf, G, K_at, frequencies=FREQUENCIES) -> float:
    """max over the grid of the largest singular value of the weighted closed loop
    [[W1 S, -W1 S G Wd], [W2 K S, -W2 K S G Wd], [W3 T, W3 S G Wd]], from the formulas."""
    worst = 0.0
    for w in frequencies:
        s = 1j * w
        g = _response(G, s)[0, 0]
        k = K_at(s)
        S = 1.0 / (1.0 + g * k)
        T = g * k * S
        wd = _tf(config.Wd, s)
        M = np.array([[_tf(config.W1, s) * S, -_tf(config.W1, s) * S * g * wd],
                      [_tf(config.W2, s) * k * S, -_tf(config.W2, s) * k * S * g * wd],
                      [_tf(config.W3, s) * T, _tf(config.W3, s) * S * g * wd]])
        worst = max(worst, np.linalg.svd(M, compute_uv=False)[0])
    return worst


@pytest.fixture(scope="module")
def example_design():
    config = load_controller(EXAMPLE)
    return config, config.outer_design(PARAMS)


def test_the_synthesis_plant_is_the_papers_transfer_function(example_design):
    """G(s) = P / theta_ref with the paper's inner LQR, against the paper's printed
    (-27.96 s^2 + 1297) / (s^4 + 22.11 s^3 + 157.6 s^2 + 365.3 s)."""
    _config, design = example_design
    for w in (0.1, 1.0, 6.0, 30.0):
        s = 1j * w
        paper = (-27.96 * s**2 + 1297) / (s**4 + 22.11 * s**3 + 157.6 * s**2 + 365.3 * s)
        assert _response(design["plant"], s)[0, 0] == pytest.approx(paper, rel=5e-3)


def test_gamma_bounds_the_weighted_closed_loop_it_was_designed_for(example_design):
    """The reported gamma against the weighted closed loop formed by hand on a frequency grid:
    never above it, and close to it (an H-infinity optimal loop is nearly all-pass at its peak)."""
    config, design = example_design
    K = design["outer"]
    achieved = _weighted_norm(config, design["plant"], lambda s: _response(K, s)[0, 0])
    assert achieved <= design["gamma"] * (1 + 1e-3)
    assert achieved >= 0.97 * design["gamma"]
    assert design["gamma"] < 1.0     # the example's weights are met


def test_gamma_is_not_beaten_by_other_stabilizing_laws(example_design):
    """Optimality: the paper's P gain 0.58 and other P and filtered PD position laws
    kp + kd s / (0.01 s + 1) that stabilize the loop all have a weighted norm above gamma."""
    config, design = example_design
    G = design["plant"]
    Ap, Bp, Cp = (np.asarray(m) for m in (G.A, G.B, G.C))
    tried = 0
    for kp, kd in ((0.58, 0.0), (0.3, 0.0), (1.0, 0.0), (0.58, 0.2), (1.4, 0.5), (2.0, 1.0)):
        # x' = -100 x + e, theta_cmd = -1e4 kd x + (kp + 100 kd) e
        Ak, Bk, Ck, Dk = (np.array([[v]]) for v in (-100.0, 1.0, -1e4 * kd, kp + 100 * kd))
        loop = np.block([[Ap - Bp @ Dk @ Cp, Bp @ Ck], [-Bk @ Cp, Ak]])
        if np.max(np.linalg.eigvals(loop).real) >= 0:
            continue
        tried += 1
        assert _weighted_norm(config, G, lambda s, kp=kp, kd=kd: kp + kd * s / (0.01 * s + 1)) \
            >= design["gamma"]
    assert tried >= 4


def test_without_the_disturbance_channel_it_is_pythoncontrols_mixsyn():
    """Wd: null is the classic S / KS / T problem: the same gamma as python-control's
    ``mixsyn`` (augw) on the shifted plant, and the stable-pole cancellation the docstring
    warns about: a loop mode at about -pole_shift, which the disturbance channel removes."""
    import control

    config = Hinf(Wd=None, pole_shift=1e-3)
    design = config.outer_design(PARAMS)
    G = design["plant"]
    shifted = control.ss(G.A - 1e-3 * np.eye(G.nstates), G.B, G.C, G.D)
    W1, W2, W3, _ = config.weights()
    _K, _cl, info = control.mixsyn(shifted, W1, W2, W3)
    assert design["gamma"] == pytest.approx(info[0], rel=1e-4)
    assert design["slowest_decay_rate"] == pytest.approx(1e-3, rel=0.3)
    assert Hinf().outer_design(PARAMS)["slowest_decay_rate"] > 0.1


def test_the_sampled_law_is_the_continuous_cascade(example_design):
    """The firmware's law on y against the cascade written out: theta_cmd = K(s) e,
    e = -r (y_phi + y_theta), u = -K3 (y_phi_dot, y_theta - theta_cmd, y_theta_dot), at
    frequencies well below Nyquist (Tustin's warping error ~ (w h)^2 / 12)."""
    config, design = example_design
    law = design_controller(config, PARAMS).linear_law()
    r = PARAMS.robot.r
    k1, k2, k3 = design["inner_gains"]
    h = law.dt
    for w in (0.05, 0.5, 5.0):
        kc = _response(design["outer"], 1j * w)[0, 0]
        cascade = np.array([-k2 * kc * r, -k1, -k2 - k2 * kc * r, -k3])
        sampled = _response(law, np.exp(1j * w * h))[0]
        assert np.allclose(sampled, cascade, rtol=max(1e-4, (w * h) ** 2), atol=1e-9)


def test_a_static_outer_law_is_the_papers_siso_row():
    """The cascade with K(s) = 0.58 (the paper's P gain) is the paper's SISO controller as the
    lqr type builds it (lqr3_siso, continuous design): the same gain row."""
    import control

    config = Hinf(rate_hz=200)
    law = config._law(control.ss([], [], [], [[0.58]]), config.outer_design(PARAMS)["inner_gains"],
                      PARAMS.robot.r)
    from edubal_drake.controllers import Lqr

    paper = design_controller(Lqr(type="lqr3_siso", kp_position=0.58, design="continuous",
                                  rate_hz=200), PARAMS).state_feedback
    assert law.states == 0
    assert -law.D[0] == pytest.approx(paper, rel=1e-12)


def test_residualizing_keeps_the_response_below_the_removed_modes():
    """A 3-state law with one far mode (-1e6) against its residualization: the same DC gain, the
    same response to 1e-5 at 100 rad/s, one mode fewer."""
    import control

    system = control.ss(control.tf([1.0, 3.0], [1.0, 2.0]) * control.tf([2e6], [1.0, 1e6])
                        * control.tf([1.0, 1.0], [1.0, 0.5, 4.0]))
    reduced, removed = residualize_fast_modes(system, 1e3)
    assert removed == 1 and reduced.nstates == system.nstates - 1
    for w in (0.0, 0.1, 10.0, 100.0):
        assert _response(reduced, 1j * w)[0, 0] == pytest.approx(_response(system, 1j * w)[0, 0],
                                                                 rel=1e-5 if w <= 10 else 2e-4)


def test_the_example_loads_dumps_and_reports_gamma(example_design):
    config, design = example_design
    assert load_controller(text=dump_controller(config)) == config
    info = design_controller(config, PARAMS).info
    assert info["gamma"] == pytest.approx(design["gamma"])
    assert "SB10AD" in info["synthesis"]


@pytest.mark.parametrize("text, key", [
    ("W1: {num: [1, 2, 3], den: [1, 2]}", "controller.W1: improper"),
    ("W3: {num: [1], den: [1, -2]}", "controller.W3.den: the weight must be stable"),
    ("W2: {num: [1], den: [1, 2]}", "controller.W2: must have a nonzero gain at high frequency"),
    ("Wd: {num: [], den: [1]}", "controller.Wd.num"),
    ("W1: {num: [1], den: [0]}", "controller.W1.den"),
    ("pole_shift: 0.5", "controller.pole_shift"),
    ("Q: [1, 2]", "controller.Q"),
    ("discretization: foh", "controller.discretization"),
    ("W1: {num: [.inf], den: [1]}", "controller.W1"),
])
def test_bad_weights_are_named(text, key):
    with pytest.raises(ParamsError) as err:
        load_controller(text=f"controller: {{type: hinf, {text}}}")
    assert str(err.value).startswith(f"<string>: {key}")
    assert "\n" not in str(err.value)


def test_the_classic_problem_without_a_shift_says_what_to_do():
    config = load_controller(text="controller: {type: hinf, Wd: null}")
    with pytest.raises(ParamsError, match="pole_shift > 0"):
        design_controller(config, PARAMS)


def test_a_changed_robot_changes_the_design():
    """The design is made on the robot's own model: a longer pendulum moves the plant's
    right-half-plane zero and gives another law (and still meets the example's weights)."""
    from edubal_drake.params import replace

    other = replace(PARAMS, **{"robot.l": 0.095})
    config = load_controller(EXAMPLE)
    a, b = config.outer_design(PARAMS), config.outer_design(other)
    assert not np.allclose(a["inner_gains"], b["inner_gains"])
    assert b["gamma"] < 1.0
    assert linearize_servo_plant(other).A[3, 2] != linearize_servo_plant(PARAMS).A[3, 2]


def test_verify_reports_gamma_and_judges_the_loop_as_run():
    """The verify report of a spec with an hinf law: gamma in the Markdown and the JSON, the
    phase margin checked at the plant input of both models."""
    from edubal_drake.verify import load_spec, run_verification

    spec = load_spec(text="name: hinf-gamma\ncontroller: {type: hinf, rate_hz: 200, delay_samples: 1}\n"
                          "requirements: {phase_margin_deg: {min: 10, at: plant_input, model: both}}\n")
    result = run_verification(spec)
    gamma = Hinf(rate_hz=200, delay_samples=1).outer_design(PARAMS)["gamma"]
    assert f"H-infinity gamma {gamma:.4g} (the weights are met" in result.to_markdown()
    assert result.data["controller"]["info"]["gamma"] == pytest.approx(gamma)
    assert {r.model for r in result.requirements if r.name.startswith("phase margin")} == \
        {"ideal", "as_run"}


def test_the_bounded_synthesis_gives_pythoncontrols_hinfsyn_gamma(example_design):
    """Bisection alone ends where python-control's hinfsyn (bisection and scan) ends on the
    example's generalized plant: the same gamma and a law with the same response."""
    import control

    from edubal_drake.controllers.hinf import bounded_hinfsyn, generalized_plant

    config, design = example_design
    P = generalized_plant(design["plant"], *config.weights())
    K_ref, _cl, gamma_ref, _rcond = control.hinfsyn(P, 1, 1)
    K, gamma = bounded_hinfsyn(P, 1, 1)
    assert gamma == pytest.approx(gamma_ref, rel=1e-9)
    for w in (0.01, 0.3, 3.0, 30.0):
        assert _response(K, 1j * w)[0, 0] == pytest.approx(_response(K_ref, 1j * w)[0, 0], rel=1e-6)


@pytest.mark.parametrize("weight, message", [
    # Each of these kept `edubal verify` in SB10AD's gamma scan for over 120 s (session 17).
    ("W1: {num: [1e6, 1], den: [1, 1e-6]}", "controller.W1.den: a pole at"),
    ("W3: {num: [1, 0, 0], den: [1, 1e-6, 1]}", "controller.W3.den: a pole at"),
    ("W2: {num: [1e-6], den: [1]}", "controller: the H-infinity synthesis failed"),
    ("Wd: {num: [1e6], den: [1]}", "controller: the synthesized position loop is unstable"),
    # A huge weight on S with its pole in range: gamma ~5e9, and the law SB10AD returns does
    # not stabilize its own generalized plant.
    ("W1: {num: [1e6, 1], den: [1, 1e-4]}", "numerically unreliable"),
])
def test_extreme_weights_end_in_one_line_before_any_work(tmp_path, weight, message):
    spec = tmp_path / "spec.yaml"
    spec.write_text(f"controller:\n  type: hinf\n  {weight}\nrequirements:\n  phase_margin_deg: 10\n")
    out = tmp_path / "report"
    done = subprocess.run([sys.executable, "-m", "edubal_drake", "verify", str(spec), "--out", str(out)],
                          capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert done.returncode == 2, done.stderr
    assert message in done.stderr and done.stderr.count("\n") == 1 and "Traceback" not in done.stderr
    assert not out.exists()


@pytest.mark.parametrize("text, message", [
    # Drake's Riccati solvers stopped the process on these (exit 1, no field named)
    ("{type: lqr4, Q: [0, 0, 0, 0], R: 1, design: dlqr, delay_samples: 1}", "not detectable"),
    # transfer-function coefficients that made SLICOT's TD04AD hang or overflow
    ("{type: transfer_function, terms: {theta: {num: [1e10], den: [1e-300, 1]}}}",
     "controller.terms.theta.den: a coefficient of magnitude 1e-300"),
    ("{type: transfer_function, terms: {theta: {num: [1e300, 1], den: [1, 1]}}}",
     "controller.terms.theta.num: a coefficient of magnitude 1e+300"),
    ("{type: hinf, W1: {num: [1e10], den: [1e-300, 1e-300]}}", "controller.W1.den"),
])
def test_degenerate_designs_end_in_one_line(tmp_path, text, message):
    spec = tmp_path / "spec.yaml"
    spec.write_text(f"controller: {text}\nrequirements:\n  phase_margin_deg: 10\n")
    done = subprocess.run([sys.executable, "-m", "edubal_drake", "verify", str(spec), "--out",
                           str(tmp_path / "out")], capture_output=True, text=True, timeout=120,
                          cwd=tmp_path)
    assert done.returncode == 2, done.stderr
    assert message in done.stderr and done.stderr.count("\n") == 1 and "Traceback" not in done.stderr


def test_an_unstabilizable_sampled_plant_is_named_not_left_to_drake():
    """At 1 Hz the unstable mode grows by about e^6 a sample: with 5 samples of delay the
    augmented model is not stabilizable in floating point; Drake's solver stopped the process."""
    with pytest.raises(ParamsError, match="not stabilizable"):
        design_controller(load_controller(text="controller: {type: lqr4, rate_hz: 1, delay_samples: 5}"),
                          PARAMS)
