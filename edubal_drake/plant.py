"""EduBal as a Drake ``MultibodyPlant``, built from the URDF in ``urdf/``.

The URDF is the one description of the robot. :func:`render_urdf` replaces
its inertial values and wheel geometry by those of a :class:`~edubal_drake.params.Params`,
so the YAML parameters reach every plant through the model itself (the
default context holds them, and scalar-converted copies keep them).

Two variants are rendered from it:

``"full"``
    The real robot: floating body, two wheels on actuated revolute joints.
``"planar"``
    The paper's analysis model (Section 2): world -> prismatic x (the axle
    position p) -> massless axle -> revolute theta (pitch about +y) -> body.
    Wheels are weightless and welded (rolling without slip is expressed by
    the torque map of :func:`planar_torque_map`); no friction.
``"rolling"``
    The planar simulation model with real wheel and rotor inertia: world ->
    prismatic x -> massless axle -> revolute psi (both wheels as one, absolute
    angle) -> revolute phi about -y (the body; phi is the wheel angle relative
    to the body, the motor joint). One actuator carries both motors; the
    joint damping is both motors' back-EMF. Rolling without slip x = r psi is
    eliminated exactly by :func:`make_rolling_dynamics`, which derives the
    station's continuous rolling dynamics from this variant.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Literal

import numpy as np

from .params import Params

__all__ = [
    "urdf_path",
    "render_urdf",
    "PlanarPlant",
    "add_planar_plant",
    "find_equilibrium_tilt",
    "planar_torque_map",
]

Variant = Literal["full", "planar", "rolling"]
# Keep Drake's URDF extensions spelled "drake:..." when the tree is written back.
_DRAKE_NS = "http://drake.mit.edu"
ET.register_namespace("drake", _DRAKE_NS)
_WHEELS = ("left_wheel", "right_wheel")


def urdf_path() -> Path:
    """Path of the installed ``edubal.urdf`` (shipped as package data)."""
    return Path(str(resources.files("edubal_drake.urdf").joinpath("edubal.urdf")))


def _fmt(x: float) -> str:
    return repr(float(x))


def _set_inertial(link: ET.Element, mass: float, com: tuple[float, float, float],
                  inertia: tuple[float, float, float]) -> None:
    inertial = link.find("inertial")
    origin = inertial.find("origin")
    if origin is None:
        origin = ET.SubElement(inertial, "origin")
    origin.set("xyz", " ".join(_fmt(c) for c in com))
    origin.set("rpy", "0 0 0")
    inertial.find("mass").set("value", _fmt(mass))
    el = inertial.find("inertia")
    for key, value in zip(("ixx", "iyy", "izz"), inertia):
        el.set(key, _fmt(value))
    for key in ("ixy", "ixz", "iyz"):
        el.set(key, "0")


def render_urdf(params: Params, variant: Variant = "full") -> str:
    """URDF text of EduBal with the values of ``params``.

    Parameters
    ----------
    params : Params
        Validated parameters.
    variant : {"full", "planar", "rolling"}
        ``"full"`` is the real robot, ``"planar"`` the paper's analysis model,
        ``"rolling"`` the planar simulation model (see the module docstring).

    Returns
    -------
    str
        URDF XML, to be parsed with ``Parser.AddModelsFromString(text, "urdf")``.
    """
    if variant not in ("full", "planar", "rolling"):
        raise ValueError(f"variant: unknown URDF variant {variant!r}; "
                         "use 'full', 'planar' or 'rolling'")
    rp, mp = params.robot, params.motor
    tree = ET.parse(urdf_path())
    robot = tree.getroot()
    links = {link.get("name"): link for link in robot.findall("link")}
    joints = {joint.get("name"): joint for joint in robot.findall("joint")}

    _set_inertial(links["body"], rp.m, rp.com_in_body,
                  (rp.roll_inertia, rp.pitch_inertia, rp.yaw_inertia))
    for actuator in robot.iter("actuator"):
        _set_drake(actuator, "gear_ratio", mp.gear_ratio)
        _set_drake(actuator, "rotor_inertia", mp.rotor_inertia)

    w_mass = 0.0 if variant == "planar" else rp.wheel_mass
    for side, name in zip((+1, -1), _WHEELS):
        link = links[name]
        _set_inertial(link, w_mass, (0.0, 0.0, 0.0), _wheel_inertia(w_mass, rp.r, rp.wheel_width))
        for el in [*link.findall("visual"), *link.findall("collision")]:
            cyl = el.find("geometry/cylinder")
            if cyl is not None and el.get("name") in ("tyre", "tyre_collision"):
                cyl.set("radius", _fmt(rp.r))
                cyl.set("length", _fmt(rp.wheel_width))
        joints[f"{name}_joint"].find("origin").set("xyz", f"0 {_fmt(side * rp.track_width / 2)} 0")
        if variant == "full":
            # The motor's back-EMF, continuous physics: damping of the wheel joint.
            _set_damping(joints[f"{name}_joint"], params.back_emf_damping)

    if variant == "planar":
        for transmission in robot.findall("transmission"):
            robot.remove(transmission)
        for name in _WHEELS:
            joint = joints[f"{name}_joint"]
            joint.set("type", "fixed")
            joint.remove(joint.find("axis"))
        _add_slide(robot, rp.r)
        _add_joint(robot, "theta", "continuous", "axle", "body", axis="0 1 0")
    elif variant == "rolling":
        _make_rolling(robot, links, joints, params)
    return ET.tostring(robot, encoding="unicode")


def _set_drake(element: ET.Element, tag: str, value: float) -> None:
    """Set (or add) ``<drake:TAG value=.../>`` under ``element``."""
    child = element.find(f"{{{_DRAKE_NS}}}{tag}")
    if child is None:
        child = ET.SubElement(element, f"{{{_DRAKE_NS}}}{tag}")
    child.set("value", _fmt(value))


def _set_damping(joint: ET.Element, damping: float) -> None:
    """Set the joint's viscous damping ``<dynamics damping=.../>`` [N m s/rad]."""
    dynamics = joint.find("dynamics")
    if dynamics is None:
        dynamics = ET.SubElement(joint, "dynamics")
    dynamics.set("damping", _fmt(damping))


def _wheel_inertia(mass: float, radius: float, width: float) -> tuple[float, float, float]:
    """Principal inertia (radial, axial, radial) of a solid cylinder [kg m^2]."""
    radial = mass * (3 * radius**2 + width**2) / 12.0
    return (radial, mass * radius**2 / 2.0, radial)


def _add_joint(robot: ET.Element, name: str, kind: str, parent: str, child: str,
               axis: str, origin: str | None = None) -> ET.Element:
    joint = ET.SubElement(robot, "joint", name=name, type=kind)
    ET.SubElement(joint, "parent", link=parent)
    ET.SubElement(joint, "child", link=child)
    if origin is not None:
        ET.SubElement(joint, "origin", xyz=origin)
    ET.SubElement(joint, "axis", xyz=axis)
    return joint


def _add_slide(robot: ET.Element, wheel_radius: float) -> None:
    """A massless ``axle`` link on a prismatic joint ``x`` along the world x axis, at height r."""
    ET.SubElement(robot, "link", name="axle")
    slide = _add_joint(robot, "x", "prismatic", "world", "axle", axis="1 0 0",
                       origin=f"0 0 {_fmt(wheel_radius)}")
    ET.SubElement(slide, "limit", lower="-1e6", upper="1e6", effort="0", velocity="1e6")


def _make_rolling(robot: ET.Element, links: dict, joints: dict, params: Params) -> None:
    """Turn the full robot into the planar rolling tree (see the module docstring)."""
    rp = params.robot
    # Both wheels become one wheel link on the axle, with twice the inertia; each
    # wheel's visuals and collision shapes keep their place at +-track/2.
    wheel = ET.SubElement(robot, "link", name="wheels")
    inertial = ET.SubElement(wheel, "inertial")
    ET.SubElement(inertial, "mass")
    ET.SubElement(inertial, "inertia")
    for side, name in zip((+1, -1), _WHEELS):
        for el in [*links[name].findall("visual"), *links[name].findall("collision")]:
            origin = el.find("origin")
            if origin is None:
                origin = ET.SubElement(el, "origin")
            x, y, z = (float(v) for v in (origin.get("xyz") or "0 0 0").split())
            origin.set("xyz", f"{_fmt(x)} {_fmt(y + side * rp.track_width / 2)} {_fmt(z)}")
            el.set("name", f"{name}_{el.get('name')}")
            wheel.append(el)
        robot.remove(links[name])
        robot.remove(joints[f"{name}_joint"])
    m2 = 2 * rp.wheel_mass
    _set_inertial(wheel, m2, (0.0, 0.0, 0.0), _wheel_inertia(m2, rp.r, rp.wheel_width))
    for transmission in robot.findall("transmission"):
        robot.remove(transmission)
    _add_slide(robot, rp.r)
    _add_joint(robot, "psi", "continuous", "axle", "wheels", axis="0 1 0")
    # Axis -y: the joint coordinate is phi = psi - theta, the wheel angle relative to the body.
    phi = _add_joint(robot, "phi", "continuous", "wheels", "body", axis="0 -1 0")
    # Both motors' back-EMF on the one motor joint.
    _set_damping(phi, 2 * params.back_emf_damping)
    transmission = ET.SubElement(robot, "transmission", name="motors")
    ET.SubElement(transmission, "type").text = "transmission_interface/SimpleTransmission"
    tj = ET.SubElement(transmission, "joint", name="phi")
    ET.SubElement(tj, "hardwareInterface").text = "hardware_interface/EffortJointInterface"
    actuator = ET.SubElement(transmission, "actuator", name="motors")
    # Two rotors act on the one joint: twice the rotor inertia.
    _set_drake(actuator, "gear_ratio", params.motor.gear_ratio)
    _set_drake(actuator, "rotor_inertia", 2 * params.motor.rotor_inertia)


def planar_torque_map(params: Params) -> list[list[float]]:
    """Generalized force per unit combined motor torque T on the planar plant.

    The motors act on the wheel angle relative to the body,
    phi = p / r - theta, so by virtual work Q = T * dphi/dq = T * (1/r, -1)
    in the coordinates (p, theta) (paper Eqs. 3-4).

    Returns
    -------
    list of list of float
        The 2x1 matrix ``[[1/r], [-1]]``.
    """
    return [[1.0 / params.robot.r], [-1.0]]


@dataclass
class PlanarPlant:
    """The planar analysis plant and the indices of its coordinates.

    Attributes
    ----------
    plant : MultibodyPlant
        Continuous-time plant with state (p, theta, p_dot, theta_dot).
    p_index, theta_index : int
        Position indices of the axle position p [m] and pitch theta [rad].
    """

    plant: object
    p_index: int
    theta_index: int


def add_planar_plant(params: Params, builder=None, with_scene_graph: bool = False) -> PlanarPlant:
    """Add the finalized planar analysis plant to ``builder`` (or make a standalone one).

    Parameters
    ----------
    params : Params
        Robot parameters; they reach the plant through the rendered URDF
        (inertia, geometry) and the gravity field (``robot.g``).
    builder : DiagramBuilder, optional
        If given, the plant is added to it (with a SceneGraph when
        ``with_scene_graph``); otherwise a standalone plant is returned.
    with_scene_graph : bool
        Register geometry with a SceneGraph (for visualization).
    """
    from pydrake.multibody.parsing import Parser
    from pydrake.multibody.plant import AddMultibodyPlantSceneGraph, MultibodyPlant

    if builder is not None and with_scene_graph:
        plant, _ = AddMultibodyPlantSceneGraph(builder, time_step=0.0)
    else:
        plant = MultibodyPlant(time_step=0.0)
        if builder is not None:
            builder.AddSystem(plant)
    Parser(plant).AddModelsFromString(render_urdf(params, "planar"), "urdf")
    plant.mutable_gravity_field().set_gravity_vector([0.0, 0.0, -params.robot.g])
    plant.Finalize()
    plant.set_name("edubal_planar")
    p_joint = plant.GetJointByName("x")
    theta_joint = plant.GetJointByName("theta")
    return PlanarPlant(plant, p_joint.position_start(), theta_joint.position_start())


def find_equilibrium_tilt(planar: PlanarPlant, bracket_rad: float = math.radians(60)) -> float:
    """Pitch angle at which gravity exerts no torque on the body [rad].

    Found from the plant's own gravity generalized forces (so from the URDF's
    centre of mass), by Brent's method on the bracket +-``bracket_rad``.
    """
    from scipy.optimize import brentq

    plant = planar.plant
    context = plant.CreateDefaultContext()

    def gravity_torque(theta: float) -> float:
        q = plant.GetPositions(context)
        q[planar.theta_index] = theta
        plant.SetPositions(context, q)
        return float(plant.CalcGravityGeneralizedForces(context)[planar.theta_index])

    return brentq(gravity_torque, -bracket_rad, bracket_rad, xtol=1e-15, rtol=1e-15)


#: Inputs of the rolling dynamics system.
ROLLING_INPUTS = ("motor_torque", "force_x", "force_z", "torque_y", "point_x", "point_z")
#: Outputs of the rolling dynamics system.
ROLLING_OUTPUTS = ("phi", "theta", "phi_dot", "theta_dot", "gyro_x", "gyro_y", "gyro_z", "x", "x_dot",
                   "q_x", "q_psi", "q_phi")


@dataclass
class RollingDynamics:
    """The rolling robot as a continuous Drake system derived from its ``MultibodyPlant``.

    Attributes
    ----------
    system : Diagram
        A ``SymbolicVectorSystem`` of the parametric equations (the robot's numbers as a
        constant input, :mod:`edubal_drake.rolling_kernel`) with one input port (the inputs
        below) and one output port. Continuous state (phi, theta, phi_dot, theta_dot): the wheel angle
        relative to the body and the body-axis pitch (absolute). Inputs
        :data:`ROLLING_INPUTS`: the voltage-driven motor torque on the wheel
        joint [N m] (both motors; the back-EMF is the joint damping, in the
        dynamics), and a disturbance on the body: a world-frame force
        (x, z) [N] and pitch torque [N m] at a point (x, z) of the body frame
        [m]. Outputs :data:`ROLLING_OUTPUTS` (no direct feedthrough): the
        state, the IMU's angular velocity in its frame [rad/s], the axle
        position and speed, and the plant's positions (x, psi, phi) for its
        geometry.
    acceleration : Diagram
        Input (state (4), the inputs above (6)), output (phi_ddot,
        theta_ddot); a feedthrough, hence a system of its own (its one state
        never moves).
    accelerometer : Diagram
        Input (state (4), acceleration (2)), output the specific force at the
        IMU in its frame [m/s^2].
    plant : MultibodyPlant
        The continuous plant it is derived from (``rolling`` URDF variant, no
        coupler: rolling without slip x = r psi is eliminated exactly).
    T : array (3, 2)
        Positions q = T (phi, theta) of the plant.
    """

    system: object
    acceleration: object
    accelerometer: object
    plant: object
    T: np.ndarray
    variables: tuple = ()
    expressions: tuple = ()

    def accelerometer_jacobian(self, state, inputs) -> np.ndarray:
        """d(specific force)/d(state, inputs) at an operating point, (3, 10), symbolically.

        The chain rule through the acceleration: df/ds + df/da (da/ds, da/du).
        """
        from pydrake.symbolic import Evaluate, Jacobian

        s_vars, u_vars, a_vars = self.variables
        xidd, accel = self.expressions
        env = dict(zip(np.concatenate([s_vars, u_vars]), np.concatenate([state, inputs])))
        a0 = Evaluate(xidd.reshape(-1, 1), env)[:, 0]
        env_f = {**dict(zip(s_vars, state)), **dict(zip(a_vars, a0))}
        df_ds = Evaluate(Jacobian(accel, s_vars), env_f)
        df_da = Evaluate(Jacobian(accel, a_vars), env_f)
        da = Evaluate(Jacobian(xidd, np.concatenate([s_vars, u_vars])), env)
        J = df_da @ da
        J[:, :len(s_vars)] += df_ds
        return J


def _rolling_plant(params: Params):
    """The continuous ``rolling`` MultibodyPlant of ``params`` (gravity set), finalized."""
    from pydrake.multibody.parsing import Parser
    from pydrake.multibody.plant import MultibodyPlant

    plant = MultibodyPlant(time_step=0.0)
    Parser(plant).AddModelsFromString(render_urdf(params, "rolling"), "urdf")
    plant.mutable_gravity_field().set_gravity_vector([0.0, 0.0, -params.robot.g])
    plant.Finalize()
    return plant


def _rolling_map(plant, r):
    """T with q = T (phi, theta) for the plant's positions (x, psi, phi); ``r`` numeric or symbolic."""
    idx = {j: plant.GetJointByName(j).position_start() for j in ("x", "psi", "phi")}
    T = np.zeros((plant.num_positions(), 2), dtype=object if not isinstance(r, float) else float)
    T[idx["x"]] = [r, r]
    T[idx["psi"]] = [1.0, 1.0]
    T[idx["phi"]] = [1.0, 0.0]
    return T, idx


def _derive_rolling(sp, context, T, idx, damping, g, p_BS):
    """The rolling equations from the symbolic plant ``sp`` in ``context`` (see
    :func:`make_rolling_dynamics`); ``T``, ``damping`` (per velocity), gravity ``g`` and the
    IMU position ``p_BS`` numeric or symbolic. The plant's own gravity field must be
    (0, 0, -1): the gravity forces are scaled by ``g``.

    Returns (state, inputs, acceleration variables, xidd [2], specific force [3], outputs).
    """
    from pydrake.multibody.tree import JacobianWrtVariable
    from pydrake.symbolic import MakeVectorVariable

    xi = MakeVectorVariable(2, "xi")
    xid = MakeVectorVariable(2, "xid")
    u = MakeVectorVariable(len(ROLLING_INPUTS), "u")
    v = T @ xid
    sp.SetPositions(context, T @ xi)
    sp.SetVelocities(context, v)
    body = sp.GetBodyByName("body")
    frame_B, world = body.body_frame(), sp.world_frame()
    M = T.T @ sp.CalcMassMatrix(context) @ T
    point = np.array([[u[4]], [0.0 * u[4]], [u[5]]])
    J_P = sp.CalcJacobianTranslationalVelocity(context, JacobianWrtVariable.kV, frame_B, point,
                                               world, world)
    J_w = sp.CalcJacobianAngularVelocity(context, JacobianWrtVariable.kV, frame_B, world, world)
    force = np.array([u[1], 0.0 * u[1], u[2]])
    torque = np.array([0.0 * u[3], u[3], 0.0 * u[3]])
    Q = T.T @ (-sp.CalcBiasTerm(context) + g * sp.CalcGravityGeneralizedForces(context)
               - damping * v + sp.MakeActuationMatrix()[:, 0] * u[0]
               + J_P.T @ force + J_w.T @ torque)
    det = M[0, 0] * M[1, 1] - M[0, 1] * M[1, 0]
    xidd = np.array([(M[1, 1] * Q[0] - M[0, 1] * Q[1]) / det,
                     (M[0, 0] * Q[1] - M[1, 0] * Q[0]) / det])
    # The IMU frame S (aligned with the body, at imu_position): specific force and rate in S.
    p_BS = np.asarray(p_BS).reshape(3, 1)
    J_S = sp.CalcJacobianTranslationalVelocity(context, JacobianWrtVariable.kV, frame_B, p_BS,
                                               world, world)
    bias_S = sp.CalcBiasTranslationalAcceleration(context, JacobianWrtVariable.kV, frame_B, p_BS,
                                                  world, world)[:, 0]
    R = sp.EvalBodyPoseInWorld(context, body).rotation().matrix()
    # The specific force in terms of the acceleration as variables (small expressions; the
    # acceleration itself comes from its own system).
    a = MakeVectorVariable(2, "xidd")
    accel = R.T @ (J_S @ (T @ a) + bias_S - np.array([0.0, 0.0, -1.0]) * g)
    gyro = R.T @ (J_w @ v)
    q = T @ xi
    outputs = [xi[0], xi[1], xid[0], xid[1], *gyro, q[idx["x"]], (T @ xid)[idx["x"]],
               q[idx["x"]], q[idx["psi"]], q[idx["phi"]]]
    return np.concatenate([xi, xid]), u, a, xidd, accel, outputs


def _unit_gravity(plant):
    """Set the ``plant``'s gravity to (0, 0, -1), as the derivation expects; returns it."""
    plant.mutable_gravity_field().set_gravity_vector([0.0, 0.0, -1.0])
    return plant


def make_rolling_dynamics(params: Params) -> RollingDynamics:
    """Derive the rolling dynamics from the URDF's plant (see :class:`RollingDynamics`).

    With generalized coordinates xi = (phi, theta) and q = T xi (x = r (phi + theta),
    psi = phi + theta, phi = phi), the symbolic plant gives M(q), the bias term
    C(q, v) v, the gravity forces and the Jacobians; then
    T' M T xi_dd = T' (-C v + tau_g - D v + B tau + J_P' F + J_w' M_y).
    The reflected rotor inertia is in M (the actuator's rotor inertia and
    gear ratio), the back-EMF in the joint damping D. Continuous in time: no
    constraint regularization, no time step.
    """
    from pydrake.symbolic import MakeVectorVariable
    from pydrake.systems.primitives import SymbolicVectorSystem

    plant = _rolling_plant(params)
    T, idx = _rolling_map(plant, float(params.robot.r))
    damping = _joint_damping(plant)
    # numpy warns spuriously on products of object arrays of symbolic expressions.
    with np.errstate(all="ignore"):
        sym_plant = _unit_gravity(_rolling_plant(params)).ToSymbolic()
        state, u, a, xidd, accel, outputs = _derive_rolling(
            sym_plant, sym_plant.CreateDefaultContext(), T, idx, damping, params.robot.g,
            np.asarray(params.sensors.imu_position, dtype=float))
    # The simulated systems evaluate the parametric equations (every robot-specific number a
    # symbol, its value a constant input): the same expression tree, hence the same numbers
    # to the last bit, as the compiled kernels of the fused station (rolling_kernel).
    from .rolling_kernel import parametric_expressions, rolling_parameters

    ps, pu, pa, pp, pxidd, paccel, poutputs = parametric_expressions()
    values = rolling_parameters(params, plant)
    system = _with_parameters(SymbolicVectorSystem(
        state=ps, input=np.concatenate([pu, pp]), dynamics=np.concatenate([ps[2:], pxidd]),
        output=poutputs), len(pu), values, "rolling_dynamics")
    # Stateless maps need a state for SymbolicVectorSystem: one that never moves (C++ evaluation).
    still = MakeVectorVariable(1, "unused")
    acceleration = _with_parameters(SymbolicVectorSystem(
        state=still, dynamics=[0.0 * still[0]], input=np.concatenate([ps, pu, pp]),
        output=pxidd), len(ps) + len(pu), values, "rolling_acceleration")
    accelerometer = _with_parameters(SymbolicVectorSystem(
        state=still, dynamics=[0.0 * still[0]], input=np.concatenate([ps, pa, pp]),
        output=paccel), len(ps) + len(pa), values, "accelerometer")
    return RollingDynamics(system, acceleration, accelerometer, plant, T,
                           (state, u, a), (np.asarray(xidd), np.asarray(accel)))


def _with_parameters(system, n_inputs: int, values: np.ndarray, name: str):
    """A diagram of ``system`` whose inputs after the first ``n_inputs`` are the constant
    ``values``: input port = the first ``n_inputs``, output port = the system's."""
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import ConstantVectorSource, Multiplexer

    builder = DiagramBuilder()
    inner = builder.AddNamedSystem("equations", system)
    mux = builder.AddNamedSystem("inputs", Multiplexer([n_inputs, len(values)]))
    constants = builder.AddNamedSystem("parameters", ConstantVectorSource(values))
    builder.Connect(constants.get_output_port(), mux.get_input_port(1))
    builder.Connect(mux.get_output_port(), inner.get_input_port())
    builder.ExportInput(mux.get_input_port(0), "u")
    builder.ExportOutput(inner.get_output_port(), "y")
    diagram = builder.Build()
    diagram.set_name(name)
    return diagram


def _joint_damping(plant) -> np.ndarray:
    """Viscous damping per velocity of the rolling plant [N m s/rad] (the back-EMF on phi)."""
    damping = np.zeros(plant.num_velocities())
    for name in ("x", "psi", "phi"):
        joint = plant.GetJointByName(name)
        damping[joint.velocity_start()] = joint.default_damping()
    return damping
