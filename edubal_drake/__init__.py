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
    "LinearModel": "edubal_drake.linearize",
    "closed_form_model": "edubal_drake.linearize",
    "linearize_servo_plant": "edubal_drake.linearize",
    "design_lqr4": "edubal_drake.design",
    "design_lqr3": "edubal_drake.design",
    "siso_plant": "edubal_drake.design",
    "critical_gain": "edubal_drake.design",
    "design_motor_pi": "edubal_drake.design",
    "identify_first_order": "edubal_drake.identify",
    "reproduce": "edubal_drake.analysis.reproduce",
    "load_controller": "edubal_drake.controllers",
    "design_controller": "edubal_drake.controllers",
    "from_control": "edubal_drake.controllers",
    "ControllerConfig": "edubal_drake.controllers",
    "analyse_controller_margins": "edubal_drake.analysis.margins",
    "as_run_model": "edubal_drake.analysis.models.as_run",
    "ideal_model": "edubal_drake.analysis.models.as_run",
    "analyse_margins": "edubal_drake.analysis.margins",
    "lti_margins": "edubal_drake.analysis.margins",
    "Uncertain": "edubal_drake.analysis.robust.sampled",
    "monte_carlo": "edubal_drake.analysis.robust.sampled",
    "worst_case": "edubal_drake.analysis.robust.sampled",
    "certify_roa": "edubal_drake.analysis.roa.continuous",
    "check_roa": "edubal_drake.analysis.roa.continuous",
    "certify_roa_polytopic": "edubal_drake.analysis.roa.polytopic",
    "certify_roa_box": "edubal_drake.analysis.roa.polytopic",
    "sampled_loop": "edubal_drake.analysis.roa.sampled",
    "certify_sampled_roa": "edubal_drake.analysis.roa.sampled",
    "stability_map": "edubal_drake.analysis.robust.sampled",
    "make_station": "edubal_drake.station",
    "StationOptions": "edubal_drake.station",
    "make_firmware": "edubal_drake.firmware",
    "build_closed_loop": "edubal_drake.closed_loop",
    "simulate": "edubal_drake.closed_loop",
    "SCENARIOS": "edubal_drake.scenarios",
    "run_scenario": "edubal_drake.scenarios",
    "load_scenario": "edubal_drake.scenarios",
    "get_scenario": "edubal_drake.scenarios",
    "load_spec": "edubal_drake.verify",
    "run_verification": "edubal_drake.verify",
}

__all__ = ["Params", "ParamsError", "load_params", "__version__", *_LAZY]


def __getattr__(name: str):
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'edubal_drake' has no attribute {name!r}")
