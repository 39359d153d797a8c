"""Describing functions of a dead zone and of backlash (the building blocks of a limit-cycle study).

* Dead zone of half-width ``delta`` (slope 1 outside): real
  N(A) = 1 - (2/pi) [asin(delta/A) + (delta/A) sqrt(1 - (delta/A)^2)], A > delta.
* Backlash (play operator: the output y stays within +-b of the input, slope 1):
  N(A) = (1/pi) [pi/2 + asin(1 - 2b/A) + 2 (1 - 2b/A) sqrt((b/A)(1 - b/A))]
  - j (4 b / (pi A)) (1 - b/A), A > b (Gelb & Vander Velde).

Both are tested against the first harmonic of the simulated nonlinearity.
The loop-level limit-cycle prediction (harmonic balance with the EduBal
loop, checked against simulation) is not here yet: see docs/modeling.md.
"""

from __future__ import annotations

import math

__all__ = ["deadzone_df", "backlash_df"]


def deadzone_df(A: float, delta: float) -> complex:
    """Describing function of a unit-slope dead zone of half-width ``delta``."""
    if A <= delta:
        return 0.0 + 0.0j
    x = delta / A
    return complex(1 - (2 / math.pi) * (math.asin(x) + x * math.sqrt(1 - x * x)))


def backlash_df(A: float, b: float) -> complex:
    """Describing function of unit-slope backlash of total width ``2 b``."""
    if A <= b:
        return 0.0 + 0.0j
    x = b / A
    re = (math.pi / 2 + math.asin(1 - 2 * x) + 2 * (1 - 2 * x) * math.sqrt(x * (1 - x))) / math.pi
    im = -(4 * x / math.pi) * (1 - x)
    return complex(re, im)
