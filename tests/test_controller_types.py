"""Every controller type against a second method: its own block, python-control, closed forms."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from edubal_drake.analysis.margins import broken_loop_margins
from edubal_drake.analysis.models.as_run import ideal_limit_model, ideal_model, law_as_lti
from edubal_drake.controllers import (
    CONTROLLER_TYPES,
    MAX_DELAY_SAMPLES,
    Lqr,
    Pid,
    design_controller,
    dump_controller,
    from_control,
    load_controller,
)
from edubal_drake.linearize import linearize_servo_plant
from edubal_drake.params import Params, ParamsError

from .conftest import REPO

PARAMS = Params()
MODEL = linearize_servo_plant(PARAMS)
EXAMPLES = REPO / "examples" / "controllers"
EXAMPLE_FILES = sorted(EXAMPLES.glob("*.yaml"))


def _response(law, z: complex) -> np.ndarray:
    """u / y of a law at z (or s), one row per input."""
    n = law.states
    G = law.D.astype(complex)
    if n:
        G = G + law.C @ np.linalg.solve(z * np.eye(n) - law.A, law.B)
    return G[0]


def _unit_points(dt: float) -> list[complex]:
    return [np.exp(1j * w * dt) for w in (0.3, 3.0, 30.0, 300.0)]


def test_every_type_has_an_example_that_loads():
    kinds = {load_controller(path).type for path in EXAMPLE_FILES}
    for kind in ("lqr", "state_feedback", "state_space", "transfer_function", "pid", "observer",
                 "hinf", "python"):
        assert kind in kinds and kind in CONTROLLER_TYPES


@pytest.mark.parametrize("path", EXAMPLE_FILES, ids=lambda p: p.stem)
def test_declared_linear_law_equals_the_firmware_block(path):
    """The law's linear model (written per type) against the sample function of the block the
    firmware runs, linearized by central differences: equal frequency responses."""
    designed = design_controller(load_controller(path), PARAMS)
    declared = designed.linear_law()
    system = designed.make_law()
    if not hasattr(system, "sample"):
        pytest.skip("a user LeafSystem: its only model is its linearization")
    block = law_as_lti(system, designed.period)
    declared_y = declared.on_y()
    for z in _unit_points(designed.period):
        assert _response(block, z) == pytest.approx(_response(declared_y, z), rel=1e-6, abs=1e-6)


@pytest.mark.parametrize("path", EXAMPLE_FILES, ids=lambda p: p.stem)
def test_lifted_frame_made_ideal_gives_the_ideal_model(path):
    """The as-run frame with the PI loop, motors and filters made ideal, running the linearized
    firmware chain (inputs -> law -> delay), against the ideal model built from the declared law:
    equal margins at every point, for every controller type."""
    designed = design_controller(load_controller(path), PARAMS)
    limit, ideal = ideal_limit_model(PARAMS, designed), ideal_model(PARAMS, designed)
    for point in ("controller output", "sensor phi", "sensor phi_dot", "sensor theta",
                  "sensor theta_dot"):
        got, want = broken_loop_margins(limit.broken(point)), broken_loop_margins(ideal.broken(point))
        assert got.stable == want.stable, point
        for field in ("gain_margin_lower", "gain_margin_upper", "phase_margin_deg", "disk_margin"):
            assert getattr(got, field) == pytest.approx(getattr(want, field), rel=1e-5, abs=1e-8), \
                (point, field)


def test_state_space_with_only_d_is_state_feedback_exactly():
    """Empty A, B, C and D = -K run in the firmware exactly as state_feedback K (bit for bit)."""
    from edubal_drake.closed_loop import build_closed_loop, simulate
    from edubal_drake.station import StationOptions

    K = [-0.816, -2.38, -102.273, -16.969]
    configs = [load_controller(text=f"controller: {{type: state_feedback, K: {K}, delay_samples: 1}}"),
               load_controller(text=f"controller: {{type: state_space, D: [{[-k for k in K]}], "
                                    "delay_samples: 1}")]
    runs = []
    for config in configs:
        options = StationOptions(plant="rolling", initial_theta=PARAMS.robot.equilibrium_tilt + 0.05)
        params = Params()
        params.supervisor.start_armed = True
        runs.append(simulate(build_closed_loop(params, config, options), 1.0))
    for name in runs[0].signals:
        assert np.array_equal(runs[0].signals[name], runs[1].signals[name]), name


def test_pid_is_the_papers_siso_structure():
    """Pid.from_lqr3 (kp, kd, speed gain from K3, P position loop) and the lqr3_siso design's
    equivalent 4-state row: two derivations of the same static law."""
    from edubal_drake.design import design_lqr3

    K3 = design_lqr3(MODEL).ravel()
    pid = Pid.from_lqr3(K3, 0.58).validate()
    siso = design_controller(Lqr(type="lqr3_siso", K=K3.tolist(), kp_position=0.58), PARAMS)
    law = pid.linear_law(PARAMS.robot.r)
    assert law.states == 0
    assert law.D[0] == pytest.approx(-siso.state_feedback, rel=1e-12)


def test_pid_integral_holds_while_saturated_and_resets_when_disabled():
    from .conftest import step

    pid = design_controller(load_controller(
        text="controller: {type: pid, kp: 10, ki: 50, u_limit: 5}"), PARAMS).make_law()
    context = pid.CreateDefaultContext()
    pid.GetInputPort("command").FixValue(context, np.zeros(4))
    pid.GetInputPort("enable").FixValue(context, [1.0])
    pid.GetInputPort("y").FixValue(context, [0.0, 0.0, 0.1, 0.0])   # u = 10 * 0.1 + 50 z
    step(pid, context, 3)
    z = pid.stored_state(context)[1]
    assert z == pytest.approx(3 * 0.005 * 0.1)                    # integrating, not saturated yet
    pid.GetInputPort("y").FixValue(context, [0.0, 0.0, 1.0, 0.0])  # u = 10 + ... > 5: saturated
    step(pid, context, 200)
    assert pid.get_output_port().Eval(context)[0] == 5.0
    assert pid.stored_state(context)[1] == pytest.approx(z)       # held from saturation on
    pid.GetInputPort("enable").FixValue(context, [0.0])
    step(pid, context)
    assert np.all(pid.stored_state(context) == 0.0)


def test_pid_filtered_derivative_against_a_first_order_filter():
    """derivative: filtered at f: the response of u to a tilt ramp is kd * slope through a
    first-order low-pass of time constant 1 / (2 pi f), sampled exactly: slope (1 - e^(-t / tau))."""
    from .conftest import step

    f, h, slope = 10.0, 0.005, 0.2
    pid = design_controller(load_controller(
        text=f"controller: {{type: pid, kd: 1.0, derivative: filtered, filter_hz: {f}}}"), PARAMS
    ).make_law()
    context = pid.CreateDefaultContext()
    pid.GetInputPort("command").FixValue(context, np.zeros(4))
    pid.GetInputPort("enable").FixValue(context, [1.0])
    out = []
    for k in range(1, 61):
        pid.GetInputPort("y").FixValue(context, [0.0, 0.0, slope * k * h, 0.0])
        step(pid, context)
        out.append(pid.get_output_port().Eval(context)[0])
    t = h * np.arange(1, 61)
    expected = slope * (1 - np.exp(-2 * math.pi * f * t))
    assert np.array(out) == pytest.approx(expected, rel=1e-9, abs=1e-12)


def test_transfer_function_law_against_python_control():
    """The realized law, per input channel, against python-control's own sampling of each term."""
    import control

    config = load_controller(EXAMPLES / "lead_transfer_function.yaml")
    law = design_controller(config, PARAMS).linear_law()
    for i, name in enumerate(("phi", "phi_dot", "theta", "theta_dot")):
        term = config.terms[name]
        G = control.sample_system(control.tf(term.num, term.den), config.period, method="tustin")
        for z in _unit_points(config.period):
            assert _response(law, z)[i] == pytest.approx(complex(G(z)), rel=1e-9, abs=1e-9), name


def test_lqg_obeys_the_separation_principle():
    """Closed-loop poles of the LQG on the ideal model = the LQR poles of the (delay- and
    integrator-) augmented model plus the estimator's error poles eig((I - L Cm) Ad)."""
    from edubal_drake.design import delay_augment, zoh_discretize

    config = load_controller(EXAMPLES / "lqg_observer.yaml")
    designed = design_controller(config, PARAMS)
    h, d = config.period, config.delay_samples
    K = np.array(designed.info["K"] + [designed.info["integral_gain"]])
    L = np.array(designed.info["L"])
    Ad, Bd = zoh_discretize(MODEL.A, MODEL.B, h)
    Cm = np.zeros((2, 4))
    Cm[0, 0] = Cm[1, 2] = 1.0
    Aa, Ba = Ad, Bd
    for _ in range(d):
        Aa, Ba = delay_augment(Aa, Ba)
    Aa = np.block([[Aa, np.zeros((len(Aa), 1))], [h * np.eye(1, len(Aa)), np.ones((1, 1))]])
    Ba = np.vstack([Ba, [[0.0]]])
    expected = np.concatenate([np.linalg.eigvals(Aa - Ba @ K.reshape(1, -1)),
                               np.linalg.eigvals((np.eye(4) - L @ Cm) @ Ad)])
    got = np.linalg.eigvals(ideal_model(PARAMS, designed).closed_loop())
    got = got[np.abs(got) > 1e-9]             # poles at 0: the command memory r, a delay line
    expected = expected[np.abs(expected) > 1e-9]
    assert len(got) == len(expected)
    for lam in expected:
        assert np.min(np.abs(got - lam)) < 1e-7


def test_kalman_gain_against_python_control_dlqe():
    """The current-estimator gain L_c: python-control's dlqe gives the predictor gain Ad L_c."""
    import control

    from edubal_drake.controllers.observer import kalman_current_gain
    from edubal_drake.design import zoh_discretize

    Ad, _ = zoh_discretize(MODEL.A, MODEL.B, 0.005)
    Cm = np.zeros((2, 4))
    Cm[0, 0] = Cm[1, 2] = 1.0
    Qn, Rn = np.diag([1e-6, 1.0, 1e-6, 10.0]), np.diag([1e-6, 1e-5])
    Lp, _P, _E = control.dlqe(Ad, np.eye(4), Cm, Qn, Rn)
    assert Ad @ kalman_current_gain(Ad, Cm, Qn, Rn) == pytest.approx(np.asarray(Lp), rel=1e-6)


def test_python_leafsystem_linearization_two_ways():
    """A user LeafSystem (no AutoDiff) by finite differences, its TemplateSystem twin by Drake's
    Linearize, and the filter's closed form: the same law."""
    from pydrake.systems.framework import BasicVector_, LeafSystem_
    from pydrake.systems.scalar_conversion import TemplateSystem

    from edubal_drake.controllers.linearization import linearize_law

    config = load_controller(EXAMPLES / "python_filtered_rate.yaml")
    designed = design_controller(config, PARAMS)
    fd = designed.linear_law()
    assert designed.info["linearization"] == "finite differences"
    K = np.array(config.options["K"])
    a = math.exp(-2 * math.pi * config.options["rate_filter_hz"] * config.period)

    @TemplateSystem.define("Twin_")
    def Twin_(T):
        class Impl(LeafSystem_[T]):
            def _construct(self, converter=None):
                LeafSystem_[T].__init__(self, converter)
                self.DeclareVectorInputPort("y", 4)
                self.DeclareDiscreteState(1)
                self.DeclarePeriodicDiscreteUpdateEvent(config.period, 0.0, self._update)
                self.DeclareVectorOutputPort("wheel_speed_ref", BasicVector_[T](1), self._out)

            def _construct_copy(self, other, converter=None):
                Impl._construct(self, converter=converter)

            def _w(self, context):
                y = self.get_input_port(0).Eval(context)
                return a * context.get_discrete_state(0).GetAtIndex(0) + (1 - a) * y[3]

            def _out(self, context, output):
                y = self.get_input_port(0).Eval(context)
                output.SetAtIndex(0, -(K[0] * y[0] + K[1] * y[1] + K[2] * y[2] + K[3] * self._w(context)))

            def _update(self, context, state):
                state.get_mutable_vector(0).SetAtIndex(0, self._w(context))
        return Impl

    drake, method = linearize_law(Twin_[float](), config.period)
    assert method == "drake"
    closed = (np.array([[a]]), np.array([[0, 0, 0, 1 - a]]), np.array([[-K[3] * a]]),
              np.array([[-K[0], -K[1], -K[2], -K[3] * (1 - a)]]))
    for law in (fd, drake):
        for M, want in zip((law.A, law.B, law.C, law.D), closed):
            assert M == pytest.approx(want, rel=1e-6, abs=1e-9)


def test_python_leafsystem_runs_as_its_linear_law():
    """The user system in the firmware and its linearization as a state_space law: the same
    closed loop (the wiring of a user system is the wiring of any law)."""
    from edubal_drake.closed_loop import build_closed_loop, simulate
    from edubal_drake.controllers import StateSpace
    from edubal_drake.station import StationOptions

    config = load_controller(EXAMPLES / "python_filtered_rate.yaml")
    law = design_controller(config, PARAMS).linear_law()
    twin = StateSpace(A=law.A.tolist(), B=law.B.tolist(), C=law.C.tolist(), D=law.D.tolist(),
                      rate_hz=config.rate_hz, delay_samples=config.delay_samples)
    runs = []
    for c in (config, twin):
        params = Params()
        params.supervisor.start_armed = True
        options = StationOptions(plant="rolling", initial_theta=params.robot.equilibrium_tilt + 0.05)
        runs.append(simulate(build_closed_loop(params, c, options), 1.0))
    # The linearization is by central differences (step 1e-6) of a linear law with gains ~100:
    # its coefficients carry rounding of about 1e-16 * 100 / 1e-6 = 1e-8 relative.
    for name in ("true_state", "wheel_speed_ref", "motor_voltage"):
        assert runs[0].signals[name] == pytest.approx(runs[1].signals[name], rel=1e-6, abs=1e-8)


@pytest.mark.parametrize("delay", [0, 7, MAX_DELAY_SAMPLES])
def test_any_delay_is_applied_exactly(delay):
    """The firmware's compute delay of d samples: an input impulse leaves d samples later."""
    from edubal_drake.systems.controllers import ControlDelay

    from .conftest import step

    block = ControlDelay(delay, 0.005)
    context = block.CreateDefaultContext()
    block.GetInputPort("enable").FixValue(context, [1.0])
    out = []
    for k in range(delay + 3):
        block.GetInputPort("u").FixValue(context, [1.0 if k == 0 else 0.0])
        step(block, context)
        out.append(block.get_output_port().Eval(context)[0])
    assert out == [1.0 if k == delay else 0.0 for k in range(delay + 3)]


def test_long_delay_in_both_models():
    """delay_samples = 20 builds in both models, and each extra sample of delay costs phase."""
    from edubal_drake.analysis.models.as_run import as_run_model

    pm, as_run = [], []
    for d in (0, 1, 20):
        designed = design_controller(Lqr(type="lqr4", design="continuous", delay_samples=d), PARAMS)
        pm.append(broken_loop_margins(ideal_model(PARAMS, designed).broken("plant input")))
        model = as_run_model(PARAMS, designed)
        as_run.append(np.abs(np.linalg.eigvals(model.closed_loop())).max())
        assert model.state_size == as_run_model(PARAMS, design_controller(
            Lqr(type="lqr4", design="continuous"), PARAMS)).state_size + d
    assert pm[0].stable and pm[1].stable and not pm[2].stable
    assert pm[1].phase_margin_deg < pm[0].phase_margin_deg
    assert as_run[0] < 1 and as_run[1] < 1 < as_run[2]


def test_python_control_systems_are_controllers():
    """A python-control StateSpace (continuous, sampled by Tustin) and its discrete twin:
    the same law; every loop comes back as python-control and Drake objects."""
    import control

    K = np.array([-0.816, -2.38, -102.273, -16.969])
    lead = control.ss(control.tf([0.01, 1.0], [0.002, 1.0]))   # a lead on every channel's sum
    sys_c = lead * control.ss([], [], [], -K.reshape(1, 4))
    a = from_control(sys_c, rate_hz=200.0, delay_samples=1)
    b = from_control(control.sample_system(sys_c, 0.005, method="tustin"), delay_samples=1)
    for z in _unit_points(0.005):
        assert _response(a.linear_law(), z) == pytest.approx(_response(b.linear_law(), z), rel=1e-9)
    ideal = ideal_model(PARAMS, a)
    loop = ideal.broken("plant input")
    L_pc, L_drake = loop.to_control(), loop.to_drake()
    # python-control's own negative-feedback interconnection of L has the closed-loop poles of
    # the ideal model's frame map (built by probing the loop sample by sample).
    poles = np.sort_complex(control.poles(control.feedback(L_pc, 1)))
    frame = np.linalg.eigvals(ideal.closed_loop())
    assert len(poles) == len(frame)
    for lam in frame:
        assert np.min(np.abs(poles - lam)) < 1e-7
    assert L_drake.time_period() == pytest.approx(0.005)
    assert np.asarray(L_drake.A()) == pytest.approx(loop.A)
    assert a.linear_law().to_control().ninputs == 4


def test_multiloop_disk_margin_against_python_control_and_slycot():
    """The multi-loop disk margin at the four controller inputs (D-scaled mu bound) against
    python-control's disk_margins, which uses slycot's structured singular value."""
    import control

    from edubal_drake.analysis.margins import frequency_grid, multiloop_disk_margin
    from edubal_drake.analysis.models.as_run import MULTILOOP_CUT

    designed = design_controller(load_controller(EXAMPLES / "pid.yaml"), PARAMS)
    loop = ideal_model(PARAMS, designed).broken(MULTILOOP_CUT)
    ours = multiloop_disk_margin(loop)
    omega = frequency_grid(loop.A, loop.dt, points=300)
    theirs, _gm, _pm = control.disk_margins(loop.to_control(), omega)
    assert ours == pytest.approx(float(theirs), rel=0.02)


def test_dump_controller_round_trips():
    import yaml

    from edubal_drake.controllers import controller_from_data

    for path in EXAMPLE_FILES:
        config = load_controller(path)
        data = yaml.safe_load(dump_controller(config))["controller"]
        assert controller_from_data(data, base_dir=EXAMPLES) == config, path.name


BAD_CONTROLLERS = [
    ("{type: lqr, Q: [1, 2, 3]}", "controller.Q"),
    ("{type: lqr, R: [[-1]]}", "controller.R"),
    ("{type: lqr, states: 5}", "controller.states"),
    ("{type: lqr, N: [[1], [2]]}", "controller.N"),
    ("{type: lqr4, K: [1, 2], delay_samples: 1}", "controller.K"),
    ("{type: state_feedback, K: [1, 2, .nan, 4]}", "controller.K"),
    ("{type: state_feedback, K: [1, 2, 3, 4], delay_samples: 25}", "controller.delay_samples"),
    ("{type: state_feedback, K: [1, 2, 3, 4], delay_samples: -1}", "controller.delay_samples"),
    ("{type: state_feedback, K: [1, 2, 3, 4], rate_hz: 1.0e+308}", "controller.rate_hz"),
    ("{type: state_space, A: [[1, 2]], B: [[1, 2, 3, 4]], C: [[1]], D: [[1, 2, 3, 4]]}",
     "controller.A"),
    ("{type: state_space, A: [[0.5]], B: [[1, 2, 3]], C: [[1]], D: [[1, 2, 3, 4]]}", "controller.B"),
    ("{type: state_space, D: [[1, 2, 3]]}", "controller.D"),
    ("{type: state_space, D: [[1, 2, 3, 4]], domain: laplace}", "controller.domain"),
    ("{type: transfer_function, terms: {psi: {num: [1], den: [1]}}}", "controller.terms.psi"),
    ("{type: transfer_function, terms: {theta: {num: [1, 2, 3], den: [1, 2]}}}",
     "controller.terms.theta"),
    ("{type: transfer_function, terms: {theta: {num: [1], den: [0]}}}", "controller.terms.theta"),
    ("{type: pid, kp: 1.0e+9}", "controller.kp"),
    ("{type: pid, derivative: magic}", "controller.derivative"),
    ("{type: pid, derivative: filtered, filter_hz: 500}", "controller.filter_hz"),
    ("{type: pid, kp: fast}", "controller.kp"),
    ("{type: observer, L: [[1, 2]]}", "controller.L"),
    ("{type: observer, measurement_noise: [0, 0]}", "controller.measurement_noise"),
    ("{type: observer, integral_weight: -1}", "controller.integral_weight"),
    ("{type: python}", "controller.class"),
    ("{type: python, class: nowhere.py:Foo}", "controller.class"),
    ("{type: python, class: /etc/passwd}", "controller.class"),
    ("{type: python, class: filtered_rate_controller.py:Missing}", "controller.class"),
    ("{type: python, class: filtered_rate_controller.py:FilteredRateController, "
     "options: {K: [1, 2]}}", "controller.class"),
    ("{type: lqr, Q: [['a', 1, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]}", "controller.Q"),
    ("{type: state_space, D: [[1, 2, [3], 4]]}", "controller.D"),
    ("{type: state_space, D: [[1, true, 3, 4]]}", "controller.D"),
    ("{type: state_feedback, K: [1.0e+308, 1, 1, 1]}", "controller.K"),
    ("{type: state_space, A: [[1.0e+200]], B: [[1, 1, 1, 1]], C: [[1]], D: [[1, 2, 3, 4]]}",
     "controller.A"),
    ("{type: observer, L: [[1, 0], [0, 0], [0, 1], [0, 0]], R: [[-5]]}", "controller.R"),
    ("{type: nonsense}", "controller.type"),
    ("{type: pid, gain: 3}", "controller.gain"),
]


@pytest.mark.parametrize("text,key", BAD_CONTROLLERS)
def test_bad_controllers_name_the_key(tmp_path: Path, text, key):
    import shutil

    shutil.copy(EXAMPLES / "filtered_rate_controller.py", tmp_path)
    path = tmp_path / "controller.yaml"
    path.write_text(f"controller: {text}\n")
    with pytest.raises(ParamsError, match=key.replace(".", r"\.")):
        load_controller(path)


def test_bad_controller_exits_2_in_one_line(tmp_path: Path):
    from .conftest import run_cli

    spec = tmp_path / "spec.yaml"
    spec.write_text("name: x\ncontroller: {type: pid, derivative: magic}\n")
    out = run_cli("verify", str(spec), "--out", str(tmp_path / "out"))
    assert out.returncode == 2
    assert "controller.derivative" in out.stderr and "Traceback" not in out.stderr
    assert len(out.stderr.strip().splitlines()) == 1
