"""``state_feedback``: a given gain row, u = -K (y, mu) (the paper's convention).

``K`` has 4 entries (y = phi, phi_dot, theta, theta_dot, each minus its
reference) or 4 + delay_samples, the extra ones feeding back the law's own
last outputs mu (oldest first) as a delay-augmented discrete design does.
"""

import dataclasses as dc
import typing

import numpy as np

from ..params import Params, ParamsError
from .base import ControllerBase, DesignedController, LinearController, check_gains, register

__all__ = ["StateFeedback", "state_feedback_law", "static_design"]


def state_feedback_law(K, delay_samples: int, dt: float) -> LinearController:
    """u = -Kx y - Kmu mu with the memory mu of the last outputs (oldest first), as an LTI law.

    mu_j+ = mu_(j+1), mu_d+ = u: A = shift with last row -Kmu, B = (0 .. -Kx), C = -Kmu, D = -Kx.
    """
    K = np.asarray(K, dtype=float).ravel()
    Kx, Kmu = K[:4], K[4:]
    d = len(Kmu)
    if d and d != delay_samples:
        raise ValueError(f"controller.K: {4 + d} gains feed back {d} delayed inputs, but "
                         f"delay_samples is {delay_samples}")
    A = np.zeros((d, d))
    for j in range(d - 1):
        A[j, j + 1] = 1.0
    B = np.zeros((d, 4))
    if d:
        A[d - 1] = -Kmu
        B[d - 1] = -Kx
    return LinearController(A, B, -Kmu.reshape(1, d), -Kx.reshape(1, 4), dt)


def static_design(config, params: Params, K, kind: str, info: dict | None = None
                  ) -> DesignedController:
    """The designed controller of a state-feedback gain (LTI law with its delay memory)."""
    from ..systems.controllers import LtiController

    law = state_feedback_law(K, config.delay_samples, config.period)
    return DesignedController(kind, config.period, config.delay_samples,
                              lambda: LtiController(law.A, law.B, law.C, law.D, config.period),
                              law, np.asarray(K, dtype=float).ravel(), config, info or {})


@register("state_feedback")
@dc.dataclass
class StateFeedback(ControllerBase):
    """A given state-feedback row (see the module docstring).

    Attributes
    ----------
    K : list of float
        4 gains, or 4 + delay_samples with the delayed inputs.
    """

    type: str = "state_feedback"
    K: typing.List[float] = dc.field(default_factory=list)

    def _validate(self):
        check_gains(self.K, "controller.K")
        if len(self.K) not in (4, 4 + self.delay_samples) or (len(self.K) != 4 and not self.delay_samples):
            raise ParamsError(f"controller.K: give 4 gains (or 4 + delay_samples = "
                              f"{4 + self.delay_samples} with the delayed inputs), got {len(self.K)}")

    def synthesize(self, params: Params) -> DesignedController:
        return static_design(self, params, self.K, self.type)
