"""The EduBal *station*: the robot as the firmware sees it (plant + motors + sensors + battery).

Like ``MakeHardwareStation`` in the manipulation course, the station is a
diagram with fixed ports, so the same firmware diagram runs against it, the
network emulator or the real robot (:mod:`edubal_drake.hardware`, later).

Input ports
-----------
motor_voltage : 2
    Armature voltage command (left, right) [V].

Output ports
------------
wheel_angle : 2
    Encoder angles (left, right), quantized counts reported in rad.
imu_accel : 3
    Specific force in the IMU (body) frame [m/s^2], with noise.
imu_gyro : 3
    Angular velocity in the IMU frame [rad/s], with bias and noise.
battery_cell_voltage : 3
    Cell voltages [V].
buttons : 4
    Front buttons, 1 while pressed.
true_state : 14
    Ground truth for analysis, see :data:`TRUE_STATE_NAMES`.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field
from typing import Callable, Literal

import numpy as np

from .params import Params
from .plant import render_urdf

__all__ = ["TRUE_STATE_NAMES", "StationOptions", "Station", "make_station", "BUTTON_COUNT",
           "sensor_port_sizes"]

BUTTON_COUNT = 4


def sensor_port_sizes(params: Params) -> dict[str, int]:
    """The station's measured outputs and their sizes (what a real robot reports too)."""
    return {"wheel_angle": 2, "imu_accel": 3, "imu_gyro": 3,
            "battery_cell_voltage": params.battery.cells, "buttons": BUTTON_COUNT,
            "motor_current": 2}
#: Layout of the ``true_state`` port (SI units, radians).
TRUE_STATE_NAMES = (
    "x", "y", "yaw", "theta", "phi_left", "phi_right",
    "x_dot", "y_dot", "yaw_rate", "theta_dot", "phi_dot_left", "phi_dot_right",
    "axle_height", "roll",
)
PlantKind = Literal["rolling", "contact"]


@dataclass
class StationOptions:
    """How to build a station.

    Attributes
    ----------
    plant : {"rolling", "contact"}
        ``"rolling"``: planar, rolling without slip (coupler constraint), fast.
        ``"contact"``: 3-D floating robot, wheels in friction contact with the
        ground (needed for pick-up and slip).
    time_step : float
        Discrete plant and motor period [s].
    friction : float
        Coulomb friction coefficient wheel/ground (contact plant).
    button_presses : list of (t_start, t_end, button)
        Scheduled button presses [s].
    disturbance : callable, optional
        ``disturbance(t, X_WB, V_WB) -> (torque_W[3], force_W[3], point_B[3])``:
        a wrench on the body at a point fixed in it, from the time and the
        body's pose and spatial velocity (pushes, a hand lifting the robot);
        ``None`` for none.
    initial_theta : float
        Initial body-axis pitch [rad] (default: the equilibrium tilt).
    initial_phi : float
        Initial wheel angle relative to the body [rad].
    bumps : list of (x [m], height [m], length [m])
        Boxes across the floor (contact plant), for uneven ground.
    meshcat : Meshcat, optional
        If given, a ``MeshcatVisualizer`` is attached.
    """

    plant: PlantKind = "rolling"
    time_step: float = 1e-3
    friction: float = 0.9
    button_presses: list = field(default_factory=list)
    disturbance: Callable | None = None
    initial_theta: float | None = None
    initial_phi: float = 0.0
    bumps: list = field(default_factory=list)
    meshcat: object | None = None


@dataclass
class Station:
    """A built station diagram and handles into it."""

    diagram: object
    plant: object
    scene_graph: object
    options: StationOptions
    params: Params

    def set_initial_state(self, root_context) -> None:
        """Place the robot on the ground at the options' initial pitch and wheel angle.

        ``root_context`` is the context of the outermost diagram that contains the station.
        """
        plant = self.plant
        context = plant.GetMyMutableContextFromRoot(root_context)
        theta = (self.params.robot.equilibrium_tilt if self.options.initial_theta is None
                 else self.options.initial_theta)
        phi = self.options.initial_phi
        r = self.params.robot.r
        if self.options.plant == "rolling":
            # x = r psi (coupler), theta = psi - phi.
            psi = theta + phi
            plant.GetJointByName("x").set_translation(context, r * psi)
            plant.GetJointByName("psi").set_angle(context, psi)
            plant.GetJointByName("phi").set_angle(context, phi)
        else:
            from pydrake.math import RigidTransform, RotationMatrix

            body = plant.GetBodyByName("body")
            X = RigidTransform(RotationMatrix.MakeYRotation(theta), [r * (theta + phi), 0.0, r])
            plant.SetFreeBodyPose(context, body, X)
            for side in ("left", "right"):
                plant.GetJointByName(f"{side}_wheel_joint").set_angle(context, phi)
        # The accelerometer filter starts at the resting specific force R^T (0, 0, g).
        g = self.params.robot.g
        dlpf = self.diagram.GetSubsystemByName("imu_accel_dlpf")
        dlpf.GetMyMutableContextFromRoot(root_context).SetDiscreteState(
            [-g * math.sin(theta), 0.0, g * math.cos(theta)])


def _not_deformable_warning(record) -> bool:
    return "deformable" not in record.getMessage().lower()


def _quiet_drake_warnings():
    """Drake warns about deformable contact when a HalfSpace is registered; harmless here.

    Installs the filter once, however many stations are built.
    """
    import logging

    drake_log = logging.getLogger("drake")
    if _not_deformable_warning not in drake_log.filters:
        drake_log.addFilter(_not_deformable_warning)
    warnings.filterwarnings("ignore", message=".*deformable.*")


class _TrueState:
    """Builds the ``true_state`` output for a given plant kind (see TRUE_STATE_NAMES)."""

    def __new__(cls, plant, kind: PlantKind, radius: float):
        from pydrake.systems.framework import LeafSystem

        class TrueState(LeafSystem):
            def __init__(self):
                super().__init__()
                self._plant = plant
                self._kind = kind
                n = plant.num_multibody_states()
                self._x = self.DeclareVectorInputPort("plant_state", n)
                self.DeclareVectorOutputPort("true_state", len(TRUE_STATE_NAMES), self._calc)
                if kind == "rolling":
                    self._iq = [plant.GetJointByName(j).position_start() for j in ("x", "psi", "phi")]
                else:
                    self._body = plant.GetBodyByName("body")
                    self._left = plant.GetJointByName("left_wheel_joint")
                    self._right = plant.GetJointByName("right_wheel_joint")
                    self._ctx = plant.CreateDefaultContext()

            def _calc(self, context, output):
                s = self._x.Eval(context)
                out = np.zeros(len(TRUE_STATE_NAMES))
                if self._kind == "rolling":
                    nq = 3
                    ix, ipsi, iphi = self._iq
                    x, psi, phi = s[ix], s[ipsi], s[iphi]
                    xd, psid, phid = s[nq + ix], s[nq + ipsi], s[nq + iphi]
                    out[[0, 3, 4, 5]] = [x, psi - phi, phi, phi]
                    out[[6, 9, 10, 11]] = [xd, psid - phid, phid, phid]
                    out[12] = radius
                else:
                    p = self._plant
                    p.SetPositionsAndVelocities(self._ctx, s)
                    X = p.EvalBodyPoseInWorld(self._ctx, self._body)
                    V = p.EvalBodySpatialVelocityInWorld(self._ctx, self._body)
                    R = X.rotation().matrix()
                    # Heading from the wheel axle (body y), so the pitch stays continuous
                    # through +-90 deg when the robot falls over.
                    y_b, z_b = R[:, 1], R[:, 2]
                    lateral = np.array([y_b[0], y_b[1], 0.0])
                    lateral /= max(np.linalg.norm(lateral), 1e-12)
                    heading = np.array([lateral[1], -lateral[0], 0.0])
                    yaw = math.atan2(heading[1], heading[0])
                    theta = math.atan2(z_b @ heading, z_b[2])
                    roll = math.asin(float(np.clip(y_b[2], -1.0, 1.0)))
                    w = V.rotational()
                    v = V.translational()
                    out[0:3] = [X.translation()[0], X.translation()[1], yaw]
                    out[3] = theta
                    out[4] = self._left.get_angle(self._ctx)
                    out[5] = self._right.get_angle(self._ctx)
                    out[6:9] = [v[0], v[1], w[2]]
                    out[9] = w @ lateral
                    out[10] = self._left.get_angular_rate(self._ctx)
                    out[11] = self._right.get_angular_rate(self._ctx)
                    out[12] = X.translation()[2]
                    out[13] = roll
                output.SetFromVector(out)

        return TrueState()


class _Disturbance:
    """An ``ExternallyAppliedSpatialForce`` on the body from ``disturbance(t, X_WB, V_WB)``."""

    def __new__(cls, plant, disturbance: Callable):
        from pydrake.common.value import AbstractValue
        from pydrake.math import RigidTransform
        from pydrake.multibody.math import SpatialForce, SpatialVelocity
        from pydrake.multibody.plant import ExternallyAppliedSpatialForce
        from pydrake.systems.framework import LeafSystem

        body = plant.GetBodyByName("body")

        class Disturbance(LeafSystem):
            def __init__(self):
                super().__init__()
                self._poses = self.DeclareAbstractInputPort(
                    "body_poses", AbstractValue.Make([RigidTransform()]))
                self._velocities = self.DeclareAbstractInputPort(
                    "body_spatial_velocities", AbstractValue.Make([SpatialVelocity()]))
                self.DeclareAbstractOutputPort(
                    "spatial_forces",
                    lambda: AbstractValue.Make([ExternallyAppliedSpatialForce()]), self._calc)

            def _calc(self, context, output):
                X_WB = self._poses.Eval(context)[body.index()]
                V_WB = self._velocities.Eval(context)[body.index()]
                torque, force, point = disturbance(context.get_time(), X_WB, V_WB)
                f = ExternallyAppliedSpatialForce()
                f.body_index = body.index()
                f.p_BoBq_B = np.asarray(point, dtype=float)
                f.F_Bq_W = SpatialForce(np.asarray(torque, dtype=float), np.asarray(force, dtype=float))
                output.set_value([f])

        return Disturbance()


def _add_plant(builder, params: Params, options: StationOptions):
    from pydrake.geometry import Box, HalfSpace
    from pydrake.math import RigidTransform
    from pydrake.multibody.parsing import Parser
    from pydrake.multibody.plant import AddMultibodyPlant, CoulombFriction, MultibodyPlantConfig

    _quiet_drake_warnings()
    config = MultibodyPlantConfig(time_step=options.time_step,
                                  discrete_contact_approximation="sap")
    plant, scene_graph = AddMultibodyPlant(config, builder)
    variant = "rolling" if options.plant == "rolling" else "full"
    Parser(plant).AddModelsFromString(render_urdf(params, variant), "urdf")
    plant.mutable_gravity_field().set_gravity_vector([0.0, 0.0, -params.robot.g])
    if options.plant == "rolling":
        plant.AddCouplerConstraint(plant.GetJointByName("x"), plant.GetJointByName("psi"),
                                   gear_ratio=params.robot.r, offset=0.0)
    else:
        mu = options.friction
        plant.RegisterCollisionGeometry(plant.world_body(), RigidTransform(), HalfSpace(),
                                        "ground", CoulombFriction(mu, mu))
        for k, (x, height, length) in enumerate(options.bumps):
            X = RigidTransform([x, 0.0, height / 2])
            box = Box(length, 1.0, height)
            plant.RegisterCollisionGeometry(plant.world_body(), X, box, f"bump_{k}",
                                            CoulombFriction(mu, mu))
            plant.RegisterVisualGeometry(plant.world_body(), X, box, f"bump_{k}_visual",
                                         np.array([0.55, 0.45, 0.35, 1]))
    plant.RegisterVisualGeometry(plant.world_body(), RigidTransform([0, 0, -0.005]),
                                 _ground_box(), "ground_visual", np.array([0.8, 0.8, 0.75, 1]))
    plant.Finalize()
    plant.set_name("edubal")
    return plant, scene_graph


def _ground_box():
    from pydrake.geometry import Box

    return Box(6.0, 3.0, 0.01)


def make_station(params: Params, options: StationOptions | None = None) -> Station:
    """Build the station diagram for ``params`` (see the module docstring for its ports)."""
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import MatrixGain, PassThrough, TrajectorySource
    from pydrake.trajectories import PiecewisePolynomial

    from .systems.battery import BatteryPack
    from .systems.motor import Gearmotors
    from .systems.sensors import EncoderQuantizer, add_imu

    options = options or StationOptions()
    if options.plant not in ("rolling", "contact"):
        raise ValueError(f"plant: unknown station plant {options.plant!r}; use 'rolling' or 'contact'")
    if options.bumps and options.plant != "contact":
        raise ValueError("bumps: uneven ground needs the contact plant")
    builder = DiagramBuilder()
    plant, scene_graph = _add_plant(builder, params, options)
    nx = plant.num_multibody_states()
    nq = plant.num_positions()

    # Wheel angles and speeds (relative to the body) from the plant state.
    if options.plant == "rolling":
        joints = [plant.GetJointByName("phi")] * 2
    else:
        joints = [plant.GetJointByName(f"{s}_wheel_joint") for s in ("left", "right")]
    select_q = np.zeros((2, nx))
    select_v = np.zeros((2, nx))
    for k, joint in enumerate(joints):
        select_q[k, joint.position_start()] = 1.0
        select_v[k, nq + joint.velocity_start()] = 1.0
    wheel_q = builder.AddNamedSystem("wheel_angle_true", MatrixGain(select_q))
    wheel_v = builder.AddNamedSystem("wheel_speed_true", MatrixGain(select_v))
    builder.Connect(plant.get_state_output_port(), wheel_q.get_input_port())
    builder.Connect(plant.get_state_output_port(), wheel_v.get_input_port())

    wheel_inertia = params.robot.wheel_inertia
    motors = builder.AddNamedSystem(
        "motors", Gearmotors(params.motor, wheel_inertia, period=options.time_step))
    builder.Connect(wheel_v.get_output_port(), motors.GetInputPort("wheel_speed"))
    if options.plant == "rolling":
        to_actuation = builder.AddNamedSystem("motor_sum", MatrixGain(np.ones((1, 2))))
    else:
        order = [plant.GetJointActuatorByName(n).input_start() for n in ("left_motor", "right_motor")]
        to_actuation = builder.AddNamedSystem("motor_map", MatrixGain(np.eye(2)[order].T))
    builder.Connect(motors.GetOutputPort("wheel_torque"), to_actuation.get_input_port())
    builder.Connect(to_actuation.get_output_port(), plant.get_actuation_input_port())

    encoders = builder.AddNamedSystem(
        "encoders", EncoderQuantizer(params.sensors.encoder_counts_per_rev))
    builder.Connect(wheel_q.get_output_port(), encoders.GetInputPort("wheel_angle"))
    builder.Connect(motors.GetOutputPort("gearbox_output_angle_offset"),
                    encoders.GetInputPort("gearbox_offset"))

    imu = add_imu(builder, plant, plant.GetBodyByName("body"), params.sensors, params.robot.g)

    battery = builder.AddNamedSystem(
        "battery", BatteryPack(params.battery, period=0.01, voltage_limit=params.motor.voltage_limit))
    builder.Connect(motors.GetOutputPort("motor_current"), battery.GetInputPort("motor_current"))

    presses = sorted(options.button_presses)
    times, values = [0.0], [np.zeros(BUTTON_COUNT)]
    for t0, t1, button in presses:
        if not 0 <= int(button) < BUTTON_COUNT:
            raise ValueError(f"button_presses: button {button} does not exist (0..{BUTTON_COUNT - 1})")
        on = values[-1].copy()
        on[int(button)] = 1.0
        off = on.copy()
        off[int(button)] = 0.0
        times += [t0, t1]
        values += [on, off]
    times.append(max(times[-1], 0.0) + 1e6)
    values.append(values[-1])
    button_traj = PiecewisePolynomial.ZeroOrderHold(np.array(times), np.column_stack(values))
    buttons = builder.AddNamedSystem("buttons", TrajectorySource(button_traj))

    true_state = builder.AddNamedSystem("true_state", _TrueState(plant, options.plant, params.robot.r))
    builder.Connect(plant.get_state_output_port(), true_state.get_input_port())

    if options.disturbance is not None:
        disturbance = builder.AddNamedSystem("disturbance", _Disturbance(plant, options.disturbance))
        builder.Connect(plant.get_body_poses_output_port(), disturbance.GetInputPort("body_poses"))
        builder.Connect(plant.get_body_spatial_velocities_output_port(),
                        disturbance.GetInputPort("body_spatial_velocities"))
        builder.Connect(disturbance.get_output_port(), plant.get_applied_spatial_force_input_port())

    if options.meshcat is not None:
        from pydrake.geometry import MeshcatVisualizer, MeshcatVisualizerParams

        MeshcatVisualizer.AddToBuilder(builder, scene_graph, options.meshcat,
                                       MeshcatVisualizerParams(publish_period=1 / 60))

    # The voltage command feeds the motors and the battery's power draw.
    voltage_in = builder.AddNamedSystem("motor_voltage", PassThrough(2))
    builder.Connect(voltage_in.get_output_port(), motors.GetInputPort("motor_voltage"))
    builder.Connect(voltage_in.get_output_port(), battery.GetInputPort("motor_voltage"))
    builder.ExportInput(voltage_in.get_input_port(), "motor_voltage")
    builder.ExportOutput(encoders.get_output_port(), "wheel_angle")
    builder.ExportOutput(imu.accel, "imu_accel")
    builder.ExportOutput(imu.gyro, "imu_gyro")
    builder.ExportOutput(battery.GetOutputPort("battery_cell_voltage"), "battery_cell_voltage")
    builder.ExportOutput(buttons.get_output_port(), "buttons")
    builder.ExportOutput(true_state.get_output_port(), "true_state")
    builder.ExportOutput(battery.GetOutputPort("state_of_charge"), "state_of_charge")
    builder.ExportOutput(motors.GetOutputPort("motor_current"), "motor_current")
    diagram = builder.Build()
    diagram.set_name("edubal_station")
    return Station(diagram, plant, scene_graph, options, params)
