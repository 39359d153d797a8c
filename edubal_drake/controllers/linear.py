"""The linear model of a controller law: ``xc+ = A xc + B y, u = C xc + D y``.

Every controller type declares its law's model as a :class:`LinearController`, or it is
found by linearizing the law's Drake system (:mod:`edubal_drake.controllers.linearization`).
"""

from __future__ import annotations

import dataclasses as dc

import numpy as np

__all__ = ["LinearController"]


@dc.dataclass
class LinearController:
    """A linear controller from y (4, or 8 with the command) to u [rad/s].

    ``xc+ = A xc + B y, u = C xc + D y`` at the period ``dt`` [s] (``dt = 0``:
    continuous, ``xc_dot = ...``). y is the measured state minus the reference
    (:data:`edubal_drake.systems.controllers.Y_NAMES`); state feedback
    u = -K y is ``D = -K`` with no state.
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    dt: float

    def __post_init__(self):
        self.D = np.atleast_2d(np.asarray(self.D, dtype=float)).reshape(1, -1)
        m = self.D.shape[1]
        n = int(np.asarray(self.A).size ** 0.5) if np.asarray(self.A).size else 0
        self.A = np.asarray(self.A, dtype=float).reshape(n, n)
        self.B = np.asarray(self.B, dtype=float).reshape(n, m)
        self.C = np.asarray(self.C, dtype=float).reshape(1, n)

    @property
    def states(self) -> int:
        """Number of controller states."""
        return self.A.shape[0]

    @property
    def inputs(self) -> int:
        """4 (y) or 8 (y and the command)."""
        return self.D.shape[1]

    def on_y(self) -> "LinearController":
        """The law restricted to the 4 measured inputs (the command columns dropped)."""
        return LinearController(self.A, self.B[:, :4], self.C, self.D[:, :4], self.dt)

    def to_control(self):
        """The law as a python-control ``StateSpace`` (inputs y, output u)."""
        import control

        return control.ss(self.A, self.B, self.C, self.D, self.dt if self.dt else 0,
                          inputs=[f"y[{i}]" for i in range(self.inputs)], outputs=["u"])

    def to_drake(self):
        """The law as a Drake ``LinearSystem`` (discrete at ``dt`` or continuous)."""
        from pydrake.systems.primitives import LinearSystem

        return LinearSystem(self.A, self.B, self.C, self.D, self.dt)

    @staticmethod
    def from_control(system, dt: float | None = None) -> "LinearController":
        """A python-control ``StateSpace`` or ``TransferFunction`` (1 output, 4 or 8 inputs)."""
        import control

        ss = control.ss(system)
        if ss.noutputs != 1 or ss.ninputs not in (4, 8):
            raise ValueError("controller: a python-control controller needs 1 output (u) and 4 "
                             f"inputs (y) or 8 (y and the command), got {ss.noutputs} x {ss.ninputs}")
        if isinstance(ss.dt, bool) or ss.dt is None:   # True: discrete, sample time unspecified
            period = (dt or 0.0) if ss.dt else 0.0
        else:
            period = float(ss.dt)
        return LinearController(np.asarray(ss.A), np.asarray(ss.B), np.asarray(ss.C),
                                np.asarray(ss.D), float(period or 0.0))
