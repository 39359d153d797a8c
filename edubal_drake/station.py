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

import functools
import math
import warnings
from dataclasses import dataclass, field
from typing import Callable, Literal

import numpy as np

from .params import Params
from .plant import render_urdf
from .ports import BUTTON_COUNT, TRUE_STATE_NAMES, sensor_port_sizes

__all__ = ["TRUE_STATE_NAMES", "StationOptions", "Station", "make_station", "fusable",
           "rolling_body_motion", "BUTTON_COUNT", "sensor_port_sizes"]

# The port layouts are named in edubal_drake.ports (re-exported here).
PlantKind = Literal["rolling", "contact"]


@dataclass
class StationOptions:
    """How to build a station.

    Attributes
    ----------
    plant : {"rolling", "contact"}
        ``"rolling"``: planar, rolling without slip, continuous in time: the
        dynamics derived from the URDF's plant with the rolling constraint
        eliminated exactly (:func:`edubal_drake.rolling.make_rolling_dynamics`),
        integrated by third-order Runge-Kutta in fixed steps of ``time_step``.
        ``"contact"``: 3-D floating robot, wheels in friction contact with the
        ground (needed for pick-up and slip), Drake's discrete SAP plant.
    time_step : float
        Integration step of the rolling plant, or the discrete contact plant's
        period; also the period of the backlash gap update [s].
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
    fused : bool
        Rolling plant only: compute plant, gearmotors, encoders, IMU and battery in one
        compiled system per tick (:class:`~edubal_drake.systems.fused_station.FusedRollingStation`,
        the same ports and numbers, several times faster; no Meshcat; see
        :func:`fusable`) instead of one Drake system per part.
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
    fused: bool = False


def fusable(params: Params, options: StationOptions, firmware_params: Params | None = None,
            controller_period: float | None = None,
            log_period: float | None = None) -> str | None:
    """Why the station cannot be built fused, or None when it can (see ``StationOptions.fused``).

    ``firmware_params`` and ``controller_period``: the firmware that will run against it
    (default: ``params``'), whose events must fall on the station's ticks too;
    ``log_period``: the loggers or the link that read its ports (the fused station holds the
    next tick's readings between ticks, so reads off its tick grid would differ).
    """
    from .systems.sampled import whole_multiple

    if options.plant != "rolling":
        return "plant: only the rolling plant runs fused"
    if options.meshcat is not None:
        return "meshcat: the fused station has no geometry to draw"
    h = options.time_step
    fw = firmware_params or params
    # Every event of the modular station and firmware on the fused station's tick grid, so
    # the modular integrator takes the same whole steps.
    for name, period in (("sensors.imu_rate_hz", 1.0 / params.sensors.imu_rate_hz),
                         ("firmware.pi_rate_hz", 1.0 / fw.firmware.pi_rate_hz),
                         ("firmware sensors.imu_rate_hz", 1.0 / fw.sensors.imu_rate_hz),
                         ("battery period", _BATTERY_PERIOD),
                         *([("controller.rate_hz", controller_period)]
                           if controller_period else []),
                         *([("log period", log_period)] if log_period else []),
                         *([("disturbance period", _DISTURBANCE_PERIOD)]
                           if options.disturbance is not None else [])):
        if not whole_multiple(period, h):
            return f"{name}: its period is not a whole number of station time steps"
    return None


#: Update period of the battery model [s].
_BATTERY_PERIOD = 0.01
#: Sample period of a disturbance callable on the rolling plant [s].
_DISTURBANCE_PERIOD = 1e-3


@dataclass
class Station:
    """A built station diagram and handles into it."""

    diagram: object
    plant: object
    scene_graph: object
    options: StationOptions
    params: Params
    dynamics: object | None = None
    fused: object | None = None

    def configure_simulator(self, simulator) -> None:
        """Set the integrator the station is meant for (rolling: fixed-step RK3 at ``time_step``).

        Call it on every ``Simulator`` of a diagram that contains the station.
        """
        if self.dynamics is None or self.fused is not None:
            return
        from pydrake.systems.analysis import ResetIntegratorFromFlags

        integrator = ResetIntegratorFromFlags(simulator, "runge_kutta3", self.options.time_step)
        integrator.set_fixed_step_mode(True)

    def set_initial_state(self, root_context) -> None:
        """Place the robot on the ground at the options' initial pitch and wheel angle.

        ``root_context`` is the context of the outermost diagram that contains the station.
        """
        theta = (self.params.robot.equilibrium_tilt if self.options.initial_theta is None
                 else self.options.initial_theta)
        phi = self.options.initial_phi
        r = self.params.robot.r
        g = self.params.robot.g
        # The accelerometer filter starts at the resting specific force R^T (0, 0, g).
        accel0 = [-g * math.sin(theta), 0.0, g * math.cos(theta)]
        if self.fused is not None:
            self.fused.set_state(self.fused.GetMyMutableContextFromRoot(root_context), phi, theta,
                                 accel0)
            return
        if self.dynamics is not None:
            dyn = self.diagram.GetSubsystemByName("rolling_dynamics")
            dyn.GetMyMutableContextFromRoot(root_context).SetContinuousState([phi, theta, 0.0, 0.0])
        else:
            plant = self.plant
            context = plant.GetMyMutableContextFromRoot(root_context)
            from pydrake.math import RigidTransform, RotationMatrix

            body = plant.GetBodyByName("body")
            X = RigidTransform(RotationMatrix.MakeYRotation(theta), [r * (theta + phi), 0.0, r])
            plant.SetFreeBodyPose(context, body, X)
            for side in ("left", "right"):
                plant.GetJointByName(f"{side}_wheel_joint").set_angle(context, phi)
        dlpf = self.diagram.GetSubsystemByName("imu_accel_dlpf")
        dlpf.GetMyMutableContextFromRoot(root_context).SetDiscreteState(accel0)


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
    """Builds the ``true_state`` output of the contact plant (see TRUE_STATE_NAMES)."""

    def __new__(cls, plant):
        from pydrake.systems.framework import LeafSystem

        class TrueState(LeafSystem):
            def __init__(self):
                super().__init__()
                self._plant = plant
                n = plant.num_multibody_states()
                self._x = self.DeclareVectorInputPort("plant_state", n)
                self.DeclareVectorOutputPort("true_state", len(TRUE_STATE_NAMES), self._calc)
                self._body = plant.GetBodyByName("body")
                self._left = plant.GetJointByName("left_wheel_joint")
                self._right = plant.GetJointByName("right_wheel_joint")
                self._ctx = plant.CreateDefaultContext()

            def _calc(self, context, output):
                s = self._x.Eval(context)
                out = np.zeros(len(TRUE_STATE_NAMES))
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
    """The discrete SAP contact plant (full robot, ground, bumps) and its SceneGraph."""
    from pydrake.geometry import Box, HalfSpace
    from pydrake.math import RigidTransform
    from pydrake.multibody.parsing import Parser
    from pydrake.multibody.plant import AddMultibodyPlant, CoulombFriction, MultibodyPlantConfig

    _quiet_drake_warnings()
    config = MultibodyPlantConfig(time_step=options.time_step,
                                  discrete_contact_approximation="sap")
    plant, scene_graph = AddMultibodyPlant(config, builder)
    Parser(plant).AddModelsFromString(render_urdf(params, "full"), "urdf")
    plant.mutable_gravity_field().set_gravity_vector([0.0, 0.0, -params.robot.g])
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


def rolling_body_motion(state, r: float):
    """The body's pose X_WB and spatial velocity V_WB on the rolling plant at ``state``
    (phi, theta, phi_dot, theta_dot): origin on the axle at (x, 0, r), x = r (phi + theta),
    pitched by theta about +y (the rolling URDF variant; tested against the plant)."""
    RigidTransform, RotationMatrix, SpatialVelocity = _motion_types()
    phi, theta, phi_dot, theta_dot = state
    X_WB = RigidTransform(RotationMatrix.MakeYRotation(theta), [r * (phi + theta), 0.0, r])
    V_WB = SpatialVelocity([0.0, theta_dot, 0.0], [r * (phi_dot + theta_dot), 0.0, 0.0])
    return X_WB, V_WB


@functools.cache
def _motion_types():
    """(RigidTransform, RotationMatrix, SpatialVelocity), imported once (the hot path)."""
    from pydrake.math import RigidTransform, RotationMatrix
    from pydrake.multibody.math import SpatialVelocity

    return RigidTransform, RotationMatrix, SpatialVelocity


class _SampledRollingDisturbance:
    """The disturbance callable on the rolling plant, sampled at ``period`` and held.

    Output (force_x, force_z, torque_y, point_x, point_z): the inputs 1..5 of
    :class:`~edubal_drake.rolling.RollingDynamics`, from ``disturbance(t, X_WB, V_WB)``
    with the body's pose and velocity of :func:`rolling_body_motion`. ``unrestricted``:
    sample in an unrestricted update (before the discrete updates of the same instant).
    """

    def __new__(cls, r: float, disturbance: Callable, period: float, unrestricted: bool = False):
        from pydrake.systems.framework import BasicVector, LeafSystem

        class SampledDisturbance(LeafSystem):
            def __init__(self):
                super().__init__()
                self._x = self.DeclareVectorInputPort("state", 4)
                self._w = self.DeclareDiscreteState(BasicVector(np.zeros(5)))
                if unrestricted:
                    self.DeclarePeriodicUnrestrictedUpdateEvent(period, 0.0, self._unrestricted)
                else:
                    self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)
                self.DeclareStateOutputPort("wrench", self._w)

            def _unrestricted(self, context, state):
                self._update(context, state.get_mutable_discrete_state())

            def _update(self, context, state):
                X_WB, V_WB = rolling_body_motion(self._x.Eval(context), r)
                torque, force, point = disturbance(context.get_time(), X_WB, V_WB)
                state.get_mutable_vector(self._w).SetFromVector(
                    [force[0], force[2], torque[1], point[0], point[2]])

        return SampledDisturbance()


def _add_rolling(builder, params: Params, options: StationOptions) -> dict:
    """The continuous rolling plant and its sensor signals (see :func:`make_station`)."""
    from pydrake.systems.primitives import Adder, ConstantVectorSource, MatrixGain, Multiplexer

    from .rolling import ROLLING_OUTPUTS, make_rolling_dynamics

    dyn = make_rolling_dynamics(params)
    plant_sys = builder.AddNamedSystem("rolling_dynamics", dyn.system)
    acceleration = builder.AddNamedSystem("rolling_acceleration", dyn.acceleration)
    accel = builder.AddNamedSystem("accelerometer", dyn.accelerometer)
    out = plant_sys.get_output_port()
    n = len(ROLLING_OUTPUTS)
    i = {name: k for k, name in enumerate(ROLLING_OUTPUTS)}

    def pick(name, rows):
        sel = np.zeros((len(rows), n))
        for k, row in enumerate(rows):
            sel[k, i[row]] = 1.0
        system = builder.AddNamedSystem(name, MatrixGain(sel))
        builder.Connect(out, system.get_input_port())
        return system.get_output_port()

    inputs = builder.AddNamedSystem("rolling_inputs", Multiplexer([1, 5]))
    builder.Connect(inputs.get_output_port(), plant_sys.get_input_port())
    state = pick("rolling_state_out", ("phi", "theta", "phi_dot", "theta_dot"))
    acceleration_in = builder.AddNamedSystem("acceleration_inputs", Multiplexer([4, 6]))
    builder.Connect(state, acceleration_in.get_input_port(0))
    builder.Connect(inputs.get_output_port(), acceleration_in.get_input_port(1))
    builder.Connect(acceleration_in.get_output_port(), acceleration.get_input_port())
    accel_in = builder.AddNamedSystem("accelerometer_inputs", Multiplexer([4, 2]))
    builder.Connect(state, accel_in.get_input_port(0))
    builder.Connect(acceleration.get_output_port(), accel_in.get_input_port(1))
    builder.Connect(accel_in.get_output_port(), accel.get_input_port())
    if options.disturbance is not None:
        dist = builder.AddNamedSystem("disturbance", _SampledRollingDisturbance(
            params.robot.r, options.disturbance, _DISTURBANCE_PERIOD))
        builder.Connect(pick("rolling_state", ("phi", "theta", "phi_dot", "theta_dot")),
                        dist.get_input_port())
        builder.Connect(dist.get_output_port(), inputs.get_input_port(1))
    else:
        none = builder.AddNamedSystem("no_disturbance", ConstantVectorSource(np.zeros(5)))
        builder.Connect(none.get_output_port(), inputs.get_input_port(1))
    torque_sum = builder.AddNamedSystem("motor_sum", MatrixGain(np.ones((1, 2))))
    builder.Connect(torque_sum.get_output_port(), inputs.get_input_port(0))

    # true_state (TRUE_STATE_NAMES) from the outputs, the axle height r added.
    rows = {"x": "x", "theta": "theta", "phi_left": "phi", "phi_right": "phi", "x_dot": "x_dot",
            "theta_dot": "theta_dot", "phi_dot_left": "phi_dot", "phi_dot_right": "phi_dot"}
    sel = np.zeros((len(TRUE_STATE_NAMES), n))
    for name, row in rows.items():
        sel[TRUE_STATE_NAMES.index(name), i[row]] = 1.0
    truth = builder.AddNamedSystem("true_state_map", MatrixGain(sel))
    builder.Connect(out, truth.get_input_port())
    height = np.zeros(len(TRUE_STATE_NAMES))
    height[TRUE_STATE_NAMES.index("axle_height")] = params.robot.r
    axle = builder.AddNamedSystem("axle_height", ConstantVectorSource(height))
    true_state = builder.AddNamedSystem("true_state", Adder(2, len(TRUE_STATE_NAMES)))
    builder.Connect(truth.get_output_port(), true_state.get_input_port(0))
    builder.Connect(axle.get_output_port(), true_state.get_input_port(1))

    scene_graph = None
    geometry = dyn.plant
    if options.meshcat is not None:
        scene_graph, geometry = _add_rolling_geometry(builder, params, pick(
            "geometry_positions", ("q_x", "q_psi", "q_phi")))
    return {"dynamics": dyn, "plant": geometry, "scene_graph": scene_graph,
            "wheel_angle": pick("wheel_angle_true", ("phi", "phi")),
            "wheel_speed": pick("wheel_speed_true", ("phi_dot", "phi_dot")),
            "torque_input": torque_sum.get_input_port(),
            "accel": accel.get_output_port(),
            "gyro": pick("imu_rate", ("gyro_x", "gyro_y", "gyro_z")),
            "true_state": true_state.get_output_port()}


def _add_rolling_geometry(builder, params: Params, positions):
    """A plant used for its geometry only, posed from the rolling plant's positions (x, psi, phi)."""
    from pydrake.geometry import SceneGraph
    from pydrake.math import RigidTransform
    from pydrake.multibody.parsing import Parser
    from pydrake.multibody.plant import MultibodyPlant
    from pydrake.systems.rendering import MultibodyPositionToGeometryPose

    scene_graph = builder.AddNamedSystem("scene_graph", SceneGraph())
    plant = MultibodyPlant(time_step=0.0)
    plant.RegisterAsSourceForSceneGraph(scene_graph)
    Parser(plant).AddModelsFromString(render_urdf(params, "rolling"), "urdf")
    plant.RegisterVisualGeometry(plant.world_body(), RigidTransform([0, 0, -0.005]),
                                 _ground_box(), "ground_visual", np.array([0.8, 0.8, 0.75, 1]))
    plant.Finalize()
    order = [plant.GetJointByName(j).position_start() for j in ("x", "psi", "phi")]
    to_pose = builder.AddNamedSystem("geometry_pose", MultibodyPositionToGeometryPose(plant))
    from pydrake.systems.primitives import MatrixGain

    reorder = builder.AddNamedSystem("geometry_order", MatrixGain(_placement(order)))
    builder.Connect(positions, reorder.get_input_port())
    builder.Connect(reorder.get_output_port(), to_pose.get_input_port())
    builder.Connect(to_pose.get_output_port(), scene_graph.get_source_pose_port(plant.get_source_id()))
    return scene_graph, plant


def _placement(order: list) -> np.ndarray:
    """Matrix P with (P y)[order[k]] = y[k]."""
    P = np.zeros((len(order), len(order)))
    for k, index in enumerate(order):
        P[index, k] = 1.0
    return P


def _add_contact(builder, params: Params, options: StationOptions) -> dict:
    """The discrete 3-D contact plant and its sensor signals (see :func:`make_station`)."""
    from pydrake.math import RigidTransform
    from pydrake.systems.primitives import MatrixGain
    from pydrake.systems.sensors import Accelerometer, Gyroscope

    plant, scene_graph = _add_plant(builder, params, options)
    nx = plant.num_multibody_states()
    nq = plant.num_positions()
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
    order = [plant.GetJointActuatorByName(n).input_start() for n in ("left_motor", "right_motor")]
    to_actuation = builder.AddNamedSystem("motor_map", MatrixGain(np.eye(2)[order].T))
    builder.Connect(to_actuation.get_output_port(), plant.get_actuation_input_port())

    body = plant.GetBodyByName("body")
    X_BS = RigidTransform(np.asarray(params.sensors.imu_position, dtype=float))
    accel = builder.AddNamedSystem("accelerometer",
                                   Accelerometer(body, X_BS, np.array([0.0, 0.0, -params.robot.g])))
    gyro = builder.AddNamedSystem("gyroscope", Gyroscope(body, X_BS))
    for sensor in (accel, gyro):
        builder.Connect(plant.get_body_poses_output_port(), sensor.get_body_poses_input_port())
        builder.Connect(plant.get_body_spatial_velocities_output_port(),
                        sensor.get_body_velocities_input_port())
    builder.Connect(plant.get_body_spatial_accelerations_output_port(),
                    accel.get_body_accelerations_input_port())

    true_state = builder.AddNamedSystem("true_state", _TrueState(plant))
    builder.Connect(plant.get_state_output_port(), true_state.get_input_port())
    if options.disturbance is not None:
        disturbance = builder.AddNamedSystem("disturbance", _Disturbance(plant, options.disturbance))
        builder.Connect(plant.get_body_poses_output_port(), disturbance.GetInputPort("body_poses"))
        builder.Connect(plant.get_body_spatial_velocities_output_port(),
                        disturbance.GetInputPort("body_spatial_velocities"))
        builder.Connect(disturbance.get_output_port(), plant.get_applied_spatial_force_input_port())
    return {"dynamics": None, "plant": plant, "scene_graph": scene_graph,
            "wheel_angle": wheel_q.get_output_port(), "wheel_speed": wheel_v.get_output_port(),
            "torque_input": to_actuation.get_input_port(),
            "accel": accel.get_measurement_output_port(), "gyro": gyro.get_measurement_output_port(),
            "true_state": true_state.get_output_port()}


def _add_buttons(builder, options: StationOptions):
    """The scheduled button presses as a trajectory source."""
    from pydrake.systems.primitives import TrajectorySource
    from pydrake.trajectories import PiecewisePolynomial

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
    return builder.AddNamedSystem("buttons", TrajectorySource(button_traj))


def _make_fused_station(params: Params, options: StationOptions) -> Station:
    """The rolling station as one fused system (see ``StationOptions.fused``): the same ports."""
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import ConstantVectorSource, Demultiplexer

    from .rolling import rolling_parameters, rolling_plant
    from .systems.battery import battery_constants
    from .systems.fused_station import FusedRollingStation
    from .systems.motor import gearmotor_constants

    reason = fusable(params, options)
    if reason is not None:
        raise ValueError(f"fused station: {reason}")
    s = params.sensors
    h = options.time_step
    imu_period = 1.0 / s.imu_rate_hz
    builder = DiagramBuilder()
    plant = rolling_plant(params)
    fused = builder.AddNamedSystem("fused_station", FusedRollingStation(
        rolling_parameters(params, plant),
        gearmotor_constants(params.motor, params.robot.wheel_inertia, h),
        battery_constants(params.battery, _BATTERY_PERIOD), params.battery.cells, h,
        2 * np.pi / s.encoder_counts_per_rev,
        math.exp(-2 * math.pi * s.accel_filter_hz * imu_period),
        (s.accel_noise_std, s.gyro_noise_std), s.gyro_bias, s.noise_seed,
        round(imu_period / h), round(_BATTERY_PERIOD / h), params.motor.voltage_limit,
        params.battery.initial_soc, 0.5 * params.motor.backlash))
    # The state output, cut into the plant state, the internal rest and every port's value.
    layout = fused.layout
    start = fused.outputs_start
    demux = builder.AddNamedSystem("fused_outputs", Demultiplexer(
        [4, start - 4, *[sl.stop - sl.start for sl in layout.values()]]))
    builder.Connect(fused.GetOutputPort("state"), demux.get_input_port())
    ports = dict(zip(layout, (demux.get_output_port(2 + k) for k in range(len(layout)))))
    if options.disturbance is not None:
        wrench = builder.AddNamedSystem("disturbance", _SampledRollingDisturbance(
            params.robot.r, options.disturbance, _DISTURBANCE_PERIOD, unrestricted=True))
        builder.Connect(demux.get_output_port(0), wrench.get_input_port())
    else:
        wrench = builder.AddNamedSystem("no_disturbance", ConstantVectorSource(np.zeros(5)))
    builder.Connect(wrench.get_output_port(), fused.GetInputPort("wrench"))
    builder.ExportInput(fused.GetInputPort("motor_voltage"), "motor_voltage")
    buttons = _add_buttons(builder, options)
    for name in ("wheel_angle", "imu_accel", "imu_gyro", "battery_cell_voltage"):
        builder.ExportOutput(ports[name], name)
    builder.ExportOutput(buttons.get_output_port(), "buttons")
    for name in ("true_state", "state_of_charge", "motor_current"):
        builder.ExportOutput(ports[name], name)
    diagram = builder.Build()
    diagram.set_name("edubal_station")
    return Station(diagram, plant, None, options, params, dynamics=None, fused=fused)


def make_station(params: Params, options: StationOptions | None = None) -> Station:
    """Build the station diagram for ``params`` (see the module docstring for its ports)."""
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import PassThrough

    from .systems.battery import BatteryPack
    from .systems.motor import Gearmotors
    from .systems.sensors import EncoderQuantizer, add_imu

    options = options or StationOptions()
    if options.plant not in ("rolling", "contact"):
        raise ValueError(f"plant: unknown station plant {options.plant!r}; use 'rolling' or 'contact'")
    if options.bumps and options.plant != "contact":
        raise ValueError("bumps: uneven ground needs the contact plant")
    if options.fused:
        return _make_fused_station(params, options)
    builder = DiagramBuilder()
    parts = (_add_rolling if options.plant == "rolling" else _add_contact)(builder, params, options)

    motors = builder.AddNamedSystem(
        "motors", Gearmotors(params.motor, params.robot.wheel_inertia, period=options.time_step))
    builder.Connect(parts["wheel_speed"], motors.GetInputPort("wheel_speed"))
    builder.Connect(motors.GetOutputPort("wheel_torque"), parts["torque_input"])

    encoders = builder.AddNamedSystem(
        "encoders", EncoderQuantizer(params.sensors.encoder_counts_per_rev))
    builder.Connect(parts["wheel_angle"], encoders.GetInputPort("wheel_angle"))
    builder.Connect(motors.GetOutputPort("gearbox_output_angle_offset"),
                    encoders.GetInputPort("gearbox_offset"))

    imu = add_imu(builder, parts["accel"], parts["gyro"], params.sensors)

    battery = builder.AddNamedSystem(
        "battery", BatteryPack(params.battery, period=_BATTERY_PERIOD,
                               voltage_limit=params.motor.voltage_limit))
    builder.Connect(motors.GetOutputPort("motor_current"), battery.GetInputPort("motor_current"))

    buttons = _add_buttons(builder, options)

    if options.meshcat is not None and parts["scene_graph"] is not None:
        from pydrake.geometry import MeshcatVisualizer, MeshcatVisualizerParams

        MeshcatVisualizer.AddToBuilder(builder, parts["scene_graph"], options.meshcat,
                                       MeshcatVisualizerParams(publish_period=1 / 60))

    # The voltage command feeds the motors and the battery's power draw.
    voltage_in = builder.AddNamedSystem("motor_voltage", PassThrough(2))
    if parts["dynamics"] is not None:
        # The H-bridges hold the voltage of a sample until the next one. The integrator's last
        # stage of a step is evaluated at the next sample instant, where the firmware's output
        # already shows the next sample (zero-latency blocks): the hold, updated after the
        # firmware at each step, keeps the interval's own voltage.
        from pydrake.systems.primitives import ZeroOrderHold

        hold = builder.AddNamedSystem("voltage_hold", ZeroOrderHold(options.time_step, 2))
        builder.Connect(voltage_in.get_output_port(), hold.get_input_port())
        builder.Connect(hold.get_output_port(), motors.GetInputPort("motor_voltage"))
    else:
        builder.Connect(voltage_in.get_output_port(), motors.GetInputPort("motor_voltage"))
    builder.Connect(voltage_in.get_output_port(), battery.GetInputPort("motor_voltage"))
    builder.ExportInput(voltage_in.get_input_port(), "motor_voltage")
    builder.ExportOutput(encoders.get_output_port(), "wheel_angle")
    builder.ExportOutput(imu.accel, "imu_accel")
    builder.ExportOutput(imu.gyro, "imu_gyro")
    builder.ExportOutput(battery.GetOutputPort("battery_cell_voltage"), "battery_cell_voltage")
    builder.ExportOutput(buttons.get_output_port(), "buttons")
    builder.ExportOutput(parts["true_state"], "true_state")
    builder.ExportOutput(battery.GetOutputPort("state_of_charge"), "state_of_charge")
    builder.ExportOutput(motors.GetOutputPort("motor_current"), "motor_current")
    diagram = builder.Build()
    diagram.set_name("edubal_station")
    return Station(diagram, parts["plant"], parts["scene_graph"], options, params, parts["dynamics"])
