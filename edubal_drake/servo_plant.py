"""The paper's reduced model as a Drake diagram: planar plant + first-order velocity servo.

This is the model the paper analyses (Sections 2-3): input the wheel speed
reference u = phi_d_ref [rad/s], outputs y = (p, theta) [m, rad], where theta
is the pitch of the body axis (it is ``theta_eq`` at the upright equilibrium).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .params import Params
from .plant import PlanarPlant, add_planar_plant, find_equilibrium_tilt, planar_torque_map

__all__ = ["ServoPlant", "make_servo_plant"]


@dataclass
class ServoPlant:
    """The reduced-model diagram and what is needed to use it.

    Attributes
    ----------
    diagram : Diagram
        Input port ``wheel_speed_ref`` [1]; output ports ``y`` = (p, theta)
        and ``plant_state`` = (p, theta, p_dot, theta_dot).
    planar : PlanarPlant
        The plant inside the diagram and its coordinate indices.
    theta_eq : float
        Equilibrium pitch of the body axis found by Drake [rad].
    params : Params
        The parameters it was built from.
    """

    diagram: object
    planar: PlanarPlant
    theta_eq: float
    params: Params

    def equilibrium_context(self):
        """A diagram context at the upright equilibrium with zero input."""
        context = self.diagram.CreateDefaultContext()
        plant = self.planar.plant
        plant_context = plant.GetMyContextFromRoot(context)
        q = np.zeros(plant.num_positions())
        q[self.planar.theta_index] = self.theta_eq
        plant.SetPositions(plant_context, q)
        self.diagram.get_input_port(0).FixValue(context, [0.0])
        return context


def make_servo_plant(params: Params, with_scene_graph: bool = False) -> ServoPlant:
    """Build the reduced model (planar plant driven by the first-order velocity servo).

    Parameters
    ----------
    params : Params
        Robot and servo parameters.
    with_scene_graph : bool
        Register geometry (for Meshcat).
    """
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import MatrixGain

    from .systems.servo import FirstOrderVelocityServo

    builder = DiagramBuilder()
    planar = add_planar_plant(params, builder, with_scene_graph=with_scene_graph)
    plant = planar.plant
    servo = builder.AddNamedSystem(
        "velocity_servo", FirstOrderVelocityServo(planar, params.servo, params.robot.r))
    torque_map = builder.AddNamedSystem(
        "torque_map", MatrixGain(np.array(planar_torque_map(params))))
    nq = plant.num_positions()
    select = np.zeros((2, 2 * nq))
    select[0, planar.p_index] = 1.0
    select[1, planar.theta_index] = 1.0
    outputs = builder.AddNamedSystem("output_map", MatrixGain(select))

    builder.Connect(plant.get_state_output_port(), servo.get_input_port(0))
    builder.Connect(servo.get_output_port(0), torque_map.get_input_port())
    builder.Connect(torque_map.get_output_port(), plant.get_applied_generalized_force_input_port())
    builder.Connect(plant.get_state_output_port(), outputs.get_input_port())
    builder.ExportInput(servo.get_input_port(1), "wheel_speed_ref")
    builder.ExportOutput(outputs.get_output_port(), "y")
    builder.ExportOutput(plant.get_state_output_port(), "plant_state")
    diagram = builder.Build()
    diagram.set_name("edubal_servo_plant")
    return ServoPlant(diagram, planar, find_equilibrium_tilt(planar), params)
