"""The paper's closed-loop wheel-velocity servo as a Drake system.

The paper (Section 2.2, Eq. 6) approximates the motor with its PI speed loop
by a first-order lag of the wheel speed relative to the body,

    phi_dd = (K * phi_d_ref - phi_d) / t_EM,

independent of the load. :class:`FirstOrderVelocityServo` realizes exactly
that on the planar plant: it computes the combined motor torque T for which
the multibody dynamics M(q) v_dot + C(q, v) v = tau_g(q) + S^T T produce the
commanded wheel acceleration, with S = dphi/dq = (1/r, -1). It reads M, C v and
tau_g from the plant itself, so the model's inertia and geometry come from the
URDF and nothing is retyped here.
"""

from __future__ import annotations

import numpy as np
from pydrake.autodiffutils import AutoDiffXd
from pydrake.systems.framework import BasicVector_, LeafSystem_
from pydrake.systems.scalar_conversion import TemplateSystem

from ..params import ServoParams

__all__ = ["FirstOrderVelocityServo", "FirstOrderVelocityServo_"]


def _solve_2x2(M, b):
    """Solve the 2x2 system ``M x = b`` by Cramer's rule (works for any scalar type)."""
    det = M[0, 0] * M[1, 1] - M[0, 1] * M[1, 0]
    return np.array([
        (b[0] * M[1, 1] - M[0, 1] * b[1]) / det,
        (M[0, 0] * b[1] - b[0] * M[1, 0]) / det,
    ])


@TemplateSystem.define("FirstOrderVelocityServo_", T_list=[float, AutoDiffXd])
def FirstOrderVelocityServo_(T):
    class Impl(LeafSystem_[T]):
        """Computed-torque realization of the first-order wheel-speed servo.

        Input ports
        -----------
        plant_state : 4
            State of the planar plant (p, theta, p_dot, theta_dot) in the
            plant's own ordering [m, rad, m/s, rad/s].
        wheel_speed_ref : 1
            Commanded wheel speed relative to the body, phi_d_ref [rad/s].

        Output ports
        ------------
        motor_torque : 1
            Combined torque T of both motors on the wheels [N m] (reaction on
            the body); map it to generalized forces with
            :func:`edubal_drake.plant.planar_torque_map`.

        Notes
        -----
        The system keeps a private context of its own copy of the plant, so one
        instance must not be evaluated from several threads at once.
        """

        def _construct(self, planar_plant, servo: ServoParams, wheel_radius: float,
                       converter=None):
            LeafSystem_[T].__init__(self, converter)
            self._planar = planar_plant
            self._servo = servo
            self._r = float(wheel_radius)
            plant = planar_plant.plant
            self._plant = plant if T is float else plant.ToAutoDiffXd()
            self._plant_context = self._plant.CreateDefaultContext()
            nv = plant.num_velocities()
            self._S = np.zeros(nv)
            self._S[planar_plant.p_index] = 1.0 / self._r
            self._S[planar_plant.theta_index] = -1.0
            self.DeclareVectorInputPort("plant_state", BasicVector_[T](2 * nv))
            self.DeclareVectorInputPort("wheel_speed_ref", BasicVector_[T](1))
            self.DeclareVectorOutputPort("motor_torque", BasicVector_[T](1), self._calc_torque)

        def _construct_copy(self, other, converter=None):
            Impl._construct(self, other._planar, other._servo, other._r, converter=converter)

        def _calc_torque(self, context, output):
            x = self.get_input_port(0).Eval(context)
            phi_d_ref = self.get_input_port(1).Eval(context)[0]
            plant, pc = self._plant, self._plant_context
            plant.SetPositionsAndVelocities(pc, x)
            nq = plant.num_positions()
            v = x[nq:]
            S = self._S
            phi_d = S.dot(v)
            phi_dd_cmd = (self._servo.K * phi_d_ref - phi_d) / self._servo.t_em
            M = plant.CalcMassMatrix(pc)
            h = plant.CalcGravityGeneralizedForces(pc) - plant.CalcBiasTerm(pc)
            # v_dot = M^-1 (h + S^T T); choose T so that S v_dot = phi_dd_cmd.
            Minv_h = _solve_2x2(M, h)
            Minv_S = _solve_2x2(M, S)
            torque = (phi_dd_cmd - S.dot(Minv_h)) / S.dot(Minv_S)
            output.SetAtIndex(0, torque)

    return Impl


FirstOrderVelocityServo = FirstOrderVelocityServo_[None]
