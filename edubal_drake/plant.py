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
    eliminated exactly by :func:`edubal_drake.rolling.make_rolling_dynamics`, which
    derives the station's continuous rolling dynamics from this variant.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Literal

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
