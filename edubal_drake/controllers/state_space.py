"""``state_space``: a dynamic LTI law xc[k+1] = A xc[k] + B y[k], u[k] = C xc[k] + D y[k].

y = (phi, phi_dot, theta, theta_dot) minus the reference state
(:data:`edubal_drake.systems.controllers.Y_NAMES`), optionally followed by the
4 command values (theta_ref [rad], position_ref [m], velocity_ref [m/s],
yaw_rate [rad/s]) when B and D have 8 columns; u is the wheel-speed
reference [rad/s]. ``domain: continuous`` gives A, B, C, D of
xc_dot = A xc + B y, sampled at ``rate_hz`` by ``discretization: zoh`` or
``tustin`` (python-control ``sample_system``). Empty A, B, C and D = -K is
state feedback.
"""

import dataclasses as dc

import numpy as np

from ..params import Params, ParamsError
from .base import (
    MAX_CONTROLLER_STATES,
    ControllerBase,
    DesignedController,
    LinearController,
    Matrix,
    as_matrix,
    check_choice,
    register,
)

__all__ = ["StateSpace", "discretize", "lti_design"]


def discretize(law: LinearController, period: float, method: str) -> LinearController:
    """A continuous law sampled at ``period`` by ``zoh`` or ``tustin`` (python-control)."""
    import control

    if not law.states:
        return LinearController(law.A, law.B, law.C, law.D, period)
    sampled = control.sample_system(control.ss(law.A, law.B, law.C, law.D), period, method=method)
    return LinearController(np.asarray(sampled.A), np.asarray(sampled.B), np.asarray(sampled.C),
                            np.asarray(sampled.D), period)


def lti_design(config, law: LinearController, info: dict | None = None) -> DesignedController:
    """The designed controller of a discrete LTI law at the config's rate and delay."""
    from ..systems.controllers import LtiController

    feedback = -law.D[0, :4] if not law.states and law.inputs == 4 else None
    return DesignedController(config.type, config.period, config.delay_samples,
                              lambda: LtiController(law.A, law.B, law.C, law.D, config.period),
                              law, feedback, config, info or {})


def check_law(law: LinearController, where: str = "controller") -> None:
    """Bounded size, finite entries, and a stable or marginally stable law."""
    if law.states > MAX_CONTROLLER_STATES:
        raise ParamsError(f"{where}.A: at most {MAX_CONTROLLER_STATES} controller states, "
                          f"got {law.states}")
    for name in "ABCD":
        if not np.all(np.isfinite(getattr(law, name))):
            raise ParamsError(f"{where}.{name}: every entry must be finite")


@register("state_space")
@dc.dataclass
class StateSpace(ControllerBase):
    """A dynamic LTI controller (see the module docstring).

    Attributes
    ----------
    A, B, C, D : matrix
        n x n, n x m, 1 x n, 1 x m with m = 4 (y) or 8 (y and the command).
    domain : str
        ``discrete`` (at rate_hz) or ``continuous``.
    discretization : str
        ``zoh`` or ``tustin`` (continuous domain).
    """

    type: str = "state_space"
    A: Matrix = dc.field(default_factory=list)
    B: Matrix = dc.field(default_factory=list)
    C: Matrix = dc.field(default_factory=list)
    D: Matrix = dc.field(default_factory=list)
    domain: str = "discrete"
    discretization: str = "zoh"

    def law(self) -> LinearController:
        """The law as given (continuous or at rate_hz)."""
        if self.D == []:
            raise ParamsError("controller.D: missing; give the 1 x 4 (or 1 x 8) feedthrough row")
        D = as_matrix(self.D, None, None, "controller.D", flat="row")
        if D.shape[0] != 1 or D.shape[1] not in (4, 8):
            raise ParamsError(f"controller.D: expected 1 x 4 (or 1 x 8 with the command), got "
                              f"{D.shape[0]} x {D.shape[1]}")
        m = D.shape[1]
        A = as_matrix(self.A, None, None, "controller.A", flat="row") if self.A != [] else np.zeros((0, 0))
        n = A.shape[0]
        if A.shape != (n, n):
            raise ParamsError(f"controller.A: expected a square matrix, got {A.shape[0]} x {A.shape[1]}")
        B = as_matrix(self.B, n, m, "controller.B", flat="row") if self.B != [] else np.zeros((0, m))
        C = as_matrix(self.C, 1, n, "controller.C", flat="row") if self.C != [] else np.zeros((1, 0))
        if B.shape != (n, m):
            raise ParamsError(f"controller.B: expected {n} x {m}, got {B.shape[0]} x {B.shape[1]}")
        if C.shape != (1, n):
            raise ParamsError(f"controller.C: expected 1 x {n}, got {C.shape[0]} x {C.shape[1]}")
        law = LinearController(A, B, C, D, 0.0 if self.domain == "continuous" else self.period)
        check_law(law)
        return law

    def _validate(self):
        check_choice(self, "domain", ("discrete", "continuous"))
        check_choice(self, "discretization", ("zoh", "tustin"))
        self.law()

    def synthesize(self, params: Params) -> DesignedController:
        law = self.law()
        if self.domain == "continuous":
            law = discretize(law, self.period, self.discretization)
        return lti_design(self, law)
