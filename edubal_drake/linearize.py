"""Linear models of EduBal: the paper's closed form and Drake's linearization.

Both are expressed in the paper's coordinates (Eq. 7): state
x = (phi, phi_d, theta, theta_d) [rad, rad/s, rad, rad/s] with theta measured
from the upright equilibrium, input u = phi_d_ref [rad/s], output
y = (p, theta) [m, rad].
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .params import Params

__all__ = ["LinearModel", "STATE_NAMES", "closed_form_model", "linearize_servo_plant"]

STATE_NAMES = ("phi", "phi_dot", "theta", "theta_dot")
OUTPUT_NAMES = ("p", "theta")


@dataclass
class LinearModel:
    """A continuous-time linear state-space model x_dot = A x + B u, y = C x + D u."""

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    state: tuple[str, ...] = STATE_NAMES
    outputs: tuple[str, ...] = OUTPUT_NAMES
    inputs: tuple[str, ...] = ("phi_dot_ref",)
    info: dict = field(default_factory=dict)

    def to_control(self):
        """The model as a python-control ``StateSpace``."""
        import control

        return control.ss(self.A, self.B, self.C, self.D, states=list(self.state),
                          outputs=list(self.outputs), inputs=list(self.inputs))


def eta(params: Params) -> float:
    """The paper's lumped inertia term eta = 2 m l + m r + 2 m l^2 / r [kg m] (Eq. 8)."""
    m, r, l = params.robot.m, params.robot.r, params.robot.l
    return 2 * m * l + m * r + 2 * m * l**2 / r


def closed_form_model(params: Params) -> LinearModel:
    """The paper's A, B, C (Section 2.3), written out by hand.

    Notes
    -----
    The paper prints B[3] = -(l m + r m) / (t_EM eta), which holds for its
    K = 1; for a general servo gain the entry is -(l m + r m) K / (t_EM eta)
    (docs/modeling.md). It also assumes the pitch inertia m l^2
    (``robot.Iyy`` unset); other values are not covered by these formulas.
    """
    rp, sp = params.robot, params.servo
    if rp.Iyy is not None and not np.isclose(rp.Iyy, rp.m * rp.l**2, rtol=1e-12):
        raise ValueError("robot.Iyy: the paper's closed form assumes Iyy = m l^2; unset it")
    m, r, l, g = rp.m, rp.r, rp.l, rp.g
    K, t = sp.K, sp.t_em
    e = eta(params)
    coupling = (l * m + r * m) / (t * e)
    A = np.array([
        [0, 1, 0, 0],
        [0, -1 / t, 0, 0],
        [0, 0, 0, 1],
        [0, coupling, g * l * m / (r * e), 0],
    ], dtype=float)
    B = np.array([[0], [K / t], [0], [-coupling * K]], dtype=float)
    C = np.array([[r, 0, r, 0], [0, 0, 1, 0]], dtype=float)
    return LinearModel(A, B, C, np.zeros((2, 1)))


def paper_coordinates(params: Params, p_index: int, theta_index: int) -> np.ndarray:
    """Matrix T with x_paper = T (x_plant - x_eq), x_plant = (q, v) of the planar plant.

    phi = p / r - theta is the wheel angle relative to the body.
    """
    r = params.robot.r
    T = np.zeros((4, 4))
    nq = 2
    T[0, p_index], T[0, theta_index] = 1 / r, -1
    T[1, nq + p_index], T[1, nq + theta_index] = 1 / r, -1
    T[2, theta_index] = 1
    T[3, nq + theta_index] = 1
    return T


def linearize_servo_plant(params: Params) -> LinearModel:
    """Linearize the Drake diagram (servo + planar plant) at upright, in paper coordinates.

    Uses ``pydrake.systems.primitives.Linearize`` (AutoDiff through the
    multibody plant and the servo) at the equilibrium that Drake finds from
    the URDF's centre of mass, then changes coordinates with
    :func:`paper_coordinates`.
    """
    from pydrake.systems.primitives import Linearize

    from .servo_plant import make_servo_plant

    sp = make_servo_plant(params)
    context = sp.equilibrium_context()
    lin = Linearize(sp.diagram, context,
                    input_port_index=sp.diagram.GetInputPort("wheel_speed_ref").get_index(),
                    output_port_index=sp.diagram.GetOutputPort("y").get_index())
    T = paper_coordinates(params, sp.planar.p_index, sp.planar.theta_index)
    Tinv = np.linalg.inv(T)
    model = LinearModel(T @ lin.A() @ Tinv, T @ lin.B(), lin.C() @ Tinv, lin.D())
    model.info["theta_eq"] = sp.theta_eq
    return model
