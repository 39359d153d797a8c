"""The rolling robot's equations of motion, derived from its ``MultibodyPlant``.

The ``rolling`` URDF variant (:mod:`edubal_drake.plant`) with rolling without slip
x = r psi eliminated exactly: :func:`make_rolling_dynamics` gives the station's continuous
rolling dynamics as Drake systems, :func:`parametric_expressions` the same equations with
every number that differs between robots kept as a symbol (each body's mass, centre of mass
and unit inertia, the actuator's rotor inertia and gear ratio, the joint damping, the wheel
radius, gravity and the IMU position), and :func:`rolling_parameters` those numbers of one
robot, read from its own numeric plant (the URDF stays the one description of the robot).
:mod:`edubal_drake.rolling_kernel` prints the parametric equations as compiled functions.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from .params import Params
from .plant import render_urdf

__all__ = ["ROLLING_INPUTS", "ROLLING_OUTPUTS", "RollingDynamics", "make_rolling_dynamics",
           "PARAMETER_NAMES", "rolling_parameters", "parametric_expressions", "rolling_plant"]

_BODIES = ("body", "wheels", "axle")
_PER_BODY = ("mass", "com_x", "com_y", "com_z", "Gxx", "Gyy", "Gzz", "Gxy", "Gxz", "Gyz")
_JOINTS = ("x", "psi", "phi")
#: Names of the entries of the parameter vector (see :func:`rolling_parameters`).
PARAMETER_NAMES = (
    *[f"{b}_{k}" for b in _BODIES for k in _PER_BODY],
    "rotor_inertia", "gear_ratio", *[f"damping_{j}" for j in _JOINTS], "r", "g",
    "imu_x", "imu_y", "imu_z",
)


def rolling_parameters(params: Params, plant=None) -> np.ndarray:
    """The parameter vector (:data:`PARAMETER_NAMES`) of ``params``' rolling plant (``plant``:
    that plant when the caller has built it already)."""
    plant = plant or rolling_plant(params)
    values = []
    for name in _BODIES:
        M = plant.GetBodyByName(name).default_spatial_inertia()
        G = M.get_unit_inertia()
        values += [M.get_mass(), *M.get_com(), *G.get_moments(), *G.get_products()]
    actuator = plant.GetJointActuatorByName("motors")
    values += [actuator.default_rotor_inertia(), actuator.default_gear_ratio()]
    values += [plant.GetJointByName(j).default_damping() for j in _JOINTS]
    values += [params.robot.r, params.robot.g, *params.sensors.imu_position]
    return np.array(values, dtype=float)


@functools.cache
def parametric_expressions():
    """(state, inputs, acceleration vars, parameter vars, xidd, specific force, outputs): the
    rolling equations with the parameters of :data:`PARAMETER_NAMES` as symbols (one
    derivation per process; the same for every robot)."""
    from pydrake.multibody.tree import SpatialInertia_, UnitInertia_
    from pydrake.symbolic import Expression, MakeVectorVariable

    p = MakeVectorVariable(len(PARAMETER_NAMES), "p")
    sym = dict(zip(PARAMETER_NAMES, p))
    plant = _unit_gravity(rolling_plant(Params())).ToSymbolic()
    context = plant.CreateDefaultContext()
    for name in _BODIES:
        v = [Expression(sym[f"{name}_{k}"]) for k in _PER_BODY]
        inertia = SpatialInertia_[Expression](v[0], np.array(v[1:4]), UnitInertia_[Expression](*v[4:]))
        plant.GetBodyByName(name).SetSpatialInertiaInBodyFrame(context, inertia)
    actuator = plant.GetJointActuatorByName("motors")
    actuator.SetRotorInertia(context, Expression(sym["rotor_inertia"]))
    actuator.SetGearRatio(context, Expression(sym["gear_ratio"]))
    T, idx = _rolling_map(plant, Expression(sym["r"]))
    damping = np.zeros(plant.num_velocities(), dtype=object)
    for j in _JOINTS:
        damping[plant.GetJointByName(j).velocity_start()] = Expression(sym[f"damping_{j}"])
    imu = np.array([Expression(sym[k]) for k in ("imu_x", "imu_y", "imu_z")])
    with np.errstate(all="ignore"):
        state, u, a, xidd, accel, outputs = _derive_rolling(plant, context, T, idx, damping,
                                                            Expression(sym["g"]), imu)
    return state, u, a, p, xidd, accel, outputs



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


def rolling_plant(params: Params):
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

    plant = rolling_plant(params)
    T, idx = _rolling_map(plant, float(params.robot.r))
    damping = _joint_damping(plant)
    # numpy warns spuriously on products of object arrays of symbolic expressions.
    with np.errstate(all="ignore"):
        sym_plant = _unit_gravity(rolling_plant(params)).ToSymbolic()
        state, u, a, xidd, accel, outputs = _derive_rolling(
            sym_plant, sym_plant.CreateDefaultContext(), T, idx, damping, params.robot.g,
            np.asarray(params.sensors.imu_position, dtype=float))
    # The simulated systems evaluate the parametric equations (every robot-specific number a
    # symbol, its value a constant input): the same expression tree, hence the same numbers
    # to the last bit, as the compiled kernels of the fused station (rolling_kernel).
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
