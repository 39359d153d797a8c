"""What a proof over a scaled parameter box returns, and the floating-point stability measure
its searches stop early by (shared by :mod:`.certificate` and :mod:`.zero_exclusion`)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["BoxCertificate", "measure"]


def measure(mats: np.ndarray, discrete: bool) -> np.ndarray:
    """Spectral radius - 1 or spectral abscissa per matrix; NaN where a matrix is not finite."""
    out = np.full(len(mats), np.nan)
    finite = np.all(np.isfinite(mats), axis=(-1, -2))
    if finite.any():
        eig = np.linalg.eigvals(mats[finite])
        out[finite] = np.abs(eig).max(axis=-1) - 1.0 if discrete else eig.real.max(axis=-1)
    return out



@dataclass
class BoxCertificate:
    """Outcome of :func:`certify_box` (or :func:`.zero_exclusion.certify_box_zero_exclusion`)
    for the box scaled by ``scale``."""

    scale: float
    certified: bool
    boxes: int                  # sub-boxes certified
    examined: int               # sub-boxes examined
    unstable_centre: np.ndarray | None = None  # a sub-box centre found unstable
    splits: np.ndarray | None = None           # splits per parameter
    method: str = "lyapunov"    # "lyapunov" or "zero exclusion"
