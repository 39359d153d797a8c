"""edubal-drake: model, analysis and verification of the EduBal balancing robot in Drake.

The public API is small; heavy modules (pydrake) load on first use, so
``import edubal_drake`` stays fast.

>>> from edubal_drake import load_params, reproduce
>>> result = reproduce(load_params())       # doctest: +SKIP
>>> print(result.to_text())                 # doctest: +SKIP
"""

from __future__ import annotations

import importlib

from .params import Params, ParamsError, load_params

__version__ = "0.1.0"

_LAZY = {
    "render_urdf": "edubal_drake.plant",
    "urdf_path": "edubal_drake.plant",
    "add_planar_plant": "edubal_drake.plant",
    "find_equilibrium_tilt": "edubal_drake.plant",
    "make_servo_plant": "edubal_drake.servo_plant",
    "FirstOrderVelocityServo": "edubal_drake.systems.servo",
    "LinearModel": "edubal_drake.analysis.linearize",
    "closed_form_model": "edubal_drake.analysis.linearize",
    "linearize_servo_plant": "edubal_drake.analysis.linearize",
    "design_lqr4": "edubal_drake.analysis.design",
    "design_lqr3": "edubal_drake.analysis.design",
    "siso_plant": "edubal_drake.analysis.design",
    "critical_gain": "edubal_drake.analysis.design",
    "design_motor_pi": "edubal_drake.analysis.design",
    "identify_first_order": "edubal_drake.analysis.identify",
    "reproduce": "edubal_drake.analysis.reproduce",
}

__all__ = ["Params", "ParamsError", "load_params", "__version__", *_LAZY]


def __getattr__(name: str):
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'edubal_drake' has no attribute {name!r}")
