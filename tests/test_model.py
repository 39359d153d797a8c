"""The Drake model against closed-form mechanics: URDF, plant, servo, linearization."""

from __future__ import annotations

import math

import numpy as np
import pytest

from edubal_drake.linearize import closed_form_model, eta, linearize_servo_plant
from edubal_drake.params import Params, replace
from edubal_drake.plant import add_planar_plant, find_equilibrium_tilt, render_urdf

# Parameter sets well away from the paper's, to show the Drake model is not
# tuned to one point: (changes, description).
OTHER_PARAMS = [
    {},
    {"robot.l": 0.12, "robot.m": 1.5, "servo.K": 1.3, "servo.t_em": 0.05, "robot.r": 0.033},
    {"robot.equilibrium_tilt_deg": -7.0, "robot.g": 9.80665},
    {"robot.equilibrium_tilt_deg": 0.0, "robot.l": 0.05, "robot.r": 0.06, "servo.t_em": 0.2},
    {"robot.m": 0.3, "robot.l": 0.2, "robot.r": 0.02, "servo.K": 0.7,
     "robot.equilibrium_tilt_deg": 25.0},
]


def _rel(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.max(np.abs(a - b)) / max(np.max(np.abs(b)), 1e-300))


@pytest.mark.parametrize("changes", OTHER_PARAMS, ids=lambda c: ",".join(c) or "paper")
def test_drake_linearization_equals_closed_form(changes):
    params = replace(Params(), **changes)
    drake_model = linearize_servo_plant(params)
    paper_model = closed_form_model(params)
    for name in "ABC":
        assert _rel(getattr(drake_model, name), getattr(paper_model, name)) < 1e-9, name
    assert np.all(drake_model.D == 0)


def test_closed_form_matches_printed_matrix_structure():
    """Spot-check the hand-written formulas against the paper's Eq. 8 by a direct evaluation."""
    p = Params()
    m, r, l, g, t = 0.933, 0.04, 0.0857, 9.81, 0.0994
    e = 2 * m * l + m * r + 2 * m * l**2 / r
    assert eta(p) == pytest.approx(e, rel=1e-15)
    A = closed_form_model(p).A
    assert A[1, 1] == pytest.approx(-1 / t)
    assert A[3, 2] == pytest.approx(g * l * m / (r * e))
    assert A[3, 1] == pytest.approx((l * m + r * m) / (t * e))


@pytest.mark.parametrize("tilt_deg", [10.5, -12.0, 0.0, 30.0])
def test_equilibrium_tilt_found_from_urdf_com(tilt_deg):
    params = replace(Params(), **{"robot.equilibrium_tilt_deg": tilt_deg})
    planar = add_planar_plant(params)
    assert math.degrees(find_equilibrium_tilt(planar)) == pytest.approx(tilt_deg, abs=1e-9)


def test_parameters_reach_the_plant():
    params = replace(Params(), **{"robot.m": 1.234, "robot.l": 0.1, "robot.Iyy": 0.02})
    planar = add_planar_plant(params)
    body = planar.plant.GetBodyByName("body")
    context = planar.plant.CreateDefaultContext()
    M = body.CalcSpatialInertiaInBodyFrame(context)
    assert M.get_mass() == pytest.approx(1.234)
    com = M.get_com()
    assert np.hypot(com[0], com[2]) == pytest.approx(0.1)
    # Pitch inertia about the COM = about the body origin minus m |com|^2 (parallel axis).
    Iyy_origin = M.CalcRotationalInertia().CopyToFullMatrix3()[1, 1]
    assert Iyy_origin - 1.234 * 0.1**2 == pytest.approx(0.02)
    # The wheels are weightless in the analysis plant (paper assumption).
    assert planar.plant.GetBodyByName("left_wheel").default_mass() == 0.0


def test_full_robot_urdf():
    from pydrake.multibody.parsing import Parser
    from pydrake.multibody.plant import MultibodyPlant

    params = replace(Params(), **{"robot.r": 0.05, "robot.track_width": 0.2})
    plant = MultibodyPlant(time_step=1e-3)
    Parser(plant).AddModelsFromString(render_urdf(params, "full"), "urdf")
    plant.Finalize()
    assert plant.num_actuators() == 2
    ratios = [plant.get_joint_actuator(i).default_gear_ratio()
              for i in plant.GetJointActuatorIndices()]
    assert ratios == [30.0, 30.0]  # 30:1 gearboxes (paper Sec. 4.1)
    assert plant.num_positions() == 7 + 2  # floating body + two wheels
    total = sum(plant.GetBodyByName(n).default_mass() for n in ("body", "left_wheel", "right_wheel"))
    # The paper's complete robot weighs 0.99 kg (Sec. 4.1).
    assert total == pytest.approx(0.99, abs=5e-4)
    text = render_urdf(params, "full")
    assert 'radius="0.05"' in text and "0.1 0" in text


def test_paper_eigenvalues_closed_form():
    """Open-loop eigenvalues: 0, -1/t_EM and +-sqrt(g l m / (r eta)) from the block structure."""
    p = Params()
    A = linearize_servo_plant(p).A
    lam = np.sort(np.linalg.eigvals(A).real)
    w = math.sqrt(p.robot.g * p.robot.l * p.robot.m / (p.robot.r * eta(p)))
    assert lam == pytest.approx(np.sort([0.0, -1 / p.servo.t_em, w, -w]), abs=1e-9)


@pytest.mark.parametrize("changes", OTHER_PARAMS[:3], ids=lambda c: ",".join(c) or "paper")
def test_paper_nonlinear_equations_equal_drake_multibody(changes):
    """The paper's Eqs. 3-4 + servo, written out, against the Drake diagram (plant + servo)
    at random states far from upright (seeded)."""
    from edubal_drake.analysis.models.nonlinear import paper_dynamics
    from edubal_drake.servo_plant import make_servo_plant

    params = replace(Params(), **changes)
    sp = make_servo_plant(params)
    diagram, plant = sp.diagram, sp.planar.plant
    context = diagram.CreateDefaultContext()
    pc = plant.GetMyMutableContextFromRoot(context)
    r = params.robot.r
    rng = np.random.default_rng(3)
    for _ in range(10):
        phi, phi_d, theta, theta_d = rng.uniform([-3, -20, -1.2, -8], [3, 20, 1.2, 8])
        u = rng.uniform(-20, 20)
        theta_body = theta + sp.theta_eq
        q = np.zeros(2)
        v = np.zeros(2)
        q[sp.planar.p_index], q[sp.planar.theta_index] = r * (phi + theta_body), theta_body
        v[sp.planar.p_index], v[sp.planar.theta_index] = r * (phi_d + theta_d), theta_d
        plant.SetPositions(pc, q)
        plant.SetVelocities(pc, v)
        diagram.get_input_port(0).FixValue(context, [u])
        vdot = diagram.EvalTimeDerivatives(context).get_vector().CopyToVector()[2:]
        theta_dd = vdot[sp.planar.theta_index]
        phi_dd = vdot[sp.planar.p_index] / r - theta_dd
        f = paper_dynamics(params, [phi, phi_d, theta, theta_d], u)
        assert phi_dd == pytest.approx(f[1], rel=1e-9, abs=1e-9)
        assert theta_dd == pytest.approx(f[3], rel=1e-9, abs=1e-9)
