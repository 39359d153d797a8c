"""Sampled controllers: discrete LQR design, delay handling, PI anti-windup."""

from __future__ import annotations

import numpy as np
import pytest

from edubal_drake.controllers import ControllerConfig, design_controller
from edubal_drake.design import delay_augment, design_lqr4, zoh_discretize
from edubal_drake.linearize import linearize_servo_plant
from edubal_drake.params import Params, ParamsError
from edubal_drake.systems.controllers import ControlDelay, ControllerInputs, LtiController
from edubal_drake.systems.pi import WheelSpeedPi

from .conftest import step

PARAMS = Params()
MODEL = linearize_servo_plant(PARAMS)


def test_zoh_matches_matrix_exponential():
    from scipy.linalg import expm

    h = 0.005
    Ad, Bd = zoh_discretize(MODEL.A, MODEL.B, h)
    M = expm(np.block([[MODEL.A, MODEL.B], [np.zeros((1, 5))]]) * h)
    assert Ad == pytest.approx(M[:4, :4], rel=1e-9, abs=1e-12)
    assert Bd == pytest.approx(M[:4, 4:], rel=1e-9, abs=1e-12)


def test_discrete_lqr_tends_to_the_continuous_gain():
    continuous = design_lqr4(MODEL).ravel()
    fast = design_controller(ControllerConfig(type="lqr4", rate_hz=5000.0), PARAMS).state_feedback
    assert fast == pytest.approx(continuous, rel=5e-3)


@pytest.mark.parametrize("delay", [0, 1])
def test_discrete_closed_loop_is_stable(delay):
    cfg = ControllerConfig(type="lqr4", rate_hz=200.0, delay_samples=delay)
    gains = design_controller(cfg, PARAMS)
    Ad, Bd = zoh_discretize(MODEL.A, MODEL.B, gains.period)
    if delay:
        Ad, Bd = delay_augment(Ad, Bd)
    assert len(gains.state_feedback) == 4 + delay
    eig = np.linalg.eigvals(Ad - Bd @ gains.state_feedback.reshape(1, -1))
    assert np.max(np.abs(eig)) < 1.0


def test_explicit_gains_are_used_as_given():
    cfg = ControllerConfig(type="lqr4", K=[-0.1, -2.04, -90.23, -14.97])
    assert design_controller(cfg, PARAMS).state_feedback.tolist() == [-0.1, -2.04, -90.23, -14.97]


def _controller_outputs(delay: int, n: int):
    """The firmware's chain (inputs -> law u = -K y -> delay) stepped in data-flow order."""
    blocks = [ControllerInputs(0.005, 0.0, 0.04),
              LtiController(np.zeros((0, 0)), np.zeros((0, 4)), np.zeros((1, 0)),
                            [[0.0, 0.0, 10.0, 0.0]], 0.005),
              ControlDelay(delay, 0.005)]
    contexts = [b.CreateDefaultContext() for b in blocks]
    inputs, law, lag = blocks
    for block, context in zip(blocks, contexts):
        block.GetInputPort("enable").FixValue(context, [1.0])
    inputs.GetInputPort("wheel").FixValue(contexts[0], np.zeros(6))
    for block, context in zip(blocks[:2], contexts[:2]):
        block.GetInputPort("command").FixValue(context, np.zeros(4))
    out = []
    for k in range(n):
        inputs.GetInputPort("tilt").FixValue(contexts[0], [0.1 * (k + 1), 0.0])
        step(inputs, contexts[0])
        law.GetInputPort("y").FixValue(contexts[1], inputs.GetOutputPort("y").Eval(contexts[0]))
        step(law, contexts[1])
        lag.GetInputPort("u").FixValue(contexts[2], law.get_output_port().Eval(contexts[1]))
        step(lag, contexts[2])
        out.append(lag.get_output_port().Eval(contexts[2])[0])
    return np.array(out)


def test_one_sample_compute_delay():
    now = _controller_outputs(0, 4)
    late = _controller_outputs(1, 4)
    assert now == pytest.approx([1.0, 2.0, 3.0, 4.0])  # u = -K x = 10 theta
    assert late == pytest.approx([0.0, 1.0, 2.0, 3.0])


def _pi_run(kp, ki, ref, speed, n, enable=1.0):
    pi = WheelSpeedPi(kp, ki, 1e-3, 12.0)
    context = pi.CreateDefaultContext()
    pi.GetInputPort("wheel_speed_ref").FixValue(context, [ref, ref])
    pi.GetInputPort("wheel_speed").FixValue(context, [speed, speed])
    pi.GetInputPort("enable").FixValue(context, [enable])
    for _ in range(n):
        step(pi, context)
    return pi.get_output_port().Eval(context), context.get_discrete_state_vector().CopyToVector()


def test_pi_integrates_and_holds_at_saturation():
    v, x = _pi_run(1.0, 10.0, 1.0, 0.0, 100)
    assert v[0] == pytest.approx(1.0 + 10.0 * 1e-3 * 99, rel=1e-9)  # kp e + ki h sum(e)
    v, x = _pi_run(1.0, 10.0, 100.0, 0.0, 5000)
    assert v[0] == 12.0
    assert x[0] == 0.0  # saturated from the first sample: the integrator never wound up


def test_pi_disabled_gives_zero_and_resets():
    v, x = _pi_run(1.0, 10.0, 5.0, 0.0, 100, enable=0.0)
    assert np.all(v == 0.0) and np.all(x == 0.0)


def test_controller_rejects_wrong_gain_count():
    with pytest.raises(ParamsError, match="controller.K"):
        ControllerConfig(type="lqr4", K=[1.0, 2.0, 3.0]).validate()


def test_equivalent_state_feedback_of_the_siso_loop():
    """The closed loop of LQR3 + P position loop (paper Fig. 3) built two ways:
    the SISO transfer function G(s) closed by Kp, and the equivalent 4-state gain."""
    import control

    from edubal_drake.design import design_lqr3, siso_plant

    K3 = design_lqr3(MODEL).ravel()
    config = ControllerConfig(type="lqr3_siso", K=K3.tolist(), kp_position=0.58)
    K = design_controller(config, PARAMS).state_feedback.reshape(1, 4)
    eig_state = np.sort_complex(np.linalg.eigvals(MODEL.A - MODEL.B @ K))
    G = siso_plant(MODEL, K3)
    eig_tf = np.sort_complex(control.poles(control.feedback(0.58 * G, 1)))
    assert eig_state == pytest.approx(eig_tf, rel=1e-6, abs=1e-9)
