"""Identification of first-order models from input/output records (paper Section 2.2).

The paper identifies the motor as G_EM = K / (tau s + 1) from a voltage step
sequence and the measured wheel speed. :func:`identify_first_order` does the
same: an ARX least-squares estimate as the start, then output-error least
squares on the exact zero-order-hold simulation of the model.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["FirstOrderFit", "identify_first_order", "simulate_first_order"]


@dataclass
class FirstOrderFit:
    """Result of a first-order fit y' = (gain * u - y) / tau.

    Attributes
    ----------
    gain : float
        Static gain [units of y per unit of u].
    tau : float
        Time constant [s].
    rms_residual : float
        RMS of the output error of the fitted model [units of y].
    """

    gain: float
    tau: float
    rms_residual: float


def simulate_first_order(t: np.ndarray, u: np.ndarray, gain: float, tau: float,
                         y0: float = 0.0) -> np.ndarray:
    """Exact zero-order-hold response of gain / (tau s + 1) to samples ``u`` at times ``t``."""
    y = np.empty_like(np.asarray(t, dtype=float))
    y[0] = y0
    dt = np.diff(t)
    a = np.exp(-dt / tau)
    for k in range(len(dt)):
        y[k + 1] = a[k] * y[k] + (1 - a[k]) * gain * u[k]
    return y


def identify_first_order(t: np.ndarray, u: np.ndarray, y: np.ndarray) -> FirstOrderFit:
    """Fit gain and time constant of a first-order lag to a record.

    Parameters
    ----------
    t : array, shape (N,)
        Sample times [s], increasing (uniform spacing not required).
    u : array, shape (N,)
        Input held constant between samples (e.g. motor voltage [V]).
    y : array, shape (N,)
        Measured output (e.g. wheel speed [rad/s]); may be noisy.

    Returns
    -------
    FirstOrderFit
    """
    from scipy.optimize import least_squares

    t, u, y = (np.asarray(a, dtype=float) for a in (t, u, y))
    if not (t.shape == u.shape == y.shape) or t.ndim != 1 or len(t) < 3:
        raise ValueError("t, u, y: expected three 1-D arrays of equal length >= 3")
    if np.any(np.diff(t) <= 0):
        raise ValueError("t: sample times must increase strictly")
    # Start: ARX y[k+1] = a y[k] + b u[k] by linear least squares (mean step).
    Phi = np.column_stack([y[:-1], u[:-1]])
    (a, b), *_ = np.linalg.lstsq(Phi, y[1:], rcond=None)
    dt = float(np.mean(np.diff(t)))
    a = float(np.clip(a, 1e-6, 1 - 1e-9))
    tau0 = -dt / np.log(a)
    gain0 = b / (1 - a) if abs(1 - a) > 1e-12 else 1.0

    def residual(theta):
        gain, log_tau = theta
        return simulate_first_order(t, u, gain, np.exp(log_tau), y0=y[0]) - y

    sol = least_squares(residual, x0=[gain0, np.log(tau0)], method="lm")
    gain, tau = sol.x[0], float(np.exp(sol.x[1]))
    return FirstOrderFit(float(gain), tau, float(np.sqrt(np.mean(sol.fun**2))))
