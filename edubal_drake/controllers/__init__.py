"""Controllers the firmware can run, as a typed union loaded from YAML ``controller: {type: ...}``.

One module per type; each registers its YAML ``type`` names and knows how to
design itself on the paper's linear model (``synthesize(params)`` ->
:class:`DesignedController`: the law's Drake system for the firmware and
its linear model for the analyses). Types: ``lqr`` (``lqr4``, ``lqr3_siso``),
``state_feedback``, ``state_space``, ``transfer_function``, ``pid``,
``observer``, ``hinf``, ``python``. Adding a type is one new module imported below.

>>> from edubal_drake.controllers import load_controller
>>> config = load_controller(text="controller: {type: pid, kp: 90, kd: 15}")
>>> config.type
'pid'
"""

from pathlib import Path
from typing import Optional, Union

import numpy as np

from ..params import ParamsError
from . import hinf, lqr, observer, pid, python_law, state_feedback, state_space, transfer_function  # noqa: F401
from .base import (
    CONTROLLER_TYPES,
    MAX_DELAY_SAMPLES,
    ControllerBase,
    DesignedController,
    LinearController,
    controller_from_data,
)
from .hinf import Hinf
from .lqr import Lqr
from .observer import Observer
from .pid import Pid
from .python_law import PythonController
from .state_feedback import StateFeedback
from .state_space import StateSpace
from .transfer_function import TransferFunction

__all__ = ["CONTROLLER_TYPES", "ControllerBase", "DesignedController", "LinearController", "Lqr",
           "StateFeedback", "StateSpace", "TransferFunction", "Pid", "Observer", "Hinf", "PythonController",
           "load_controller", "controller_from_data", "design_controller", "from_control",
           "dump_controller",
           "MAX_DELAY_SAMPLES", "ControllerConfig"]

#: The paper's controllers' class (``ControllerConfig(type="lqr4", ...)`` keeps working).
ControllerConfig = Lqr


def load_controller(path: Union[str, Path, None] = None, text: Optional[str] = None):
    """A controller configuration from a YAML file (or ``text``) ``controller: {type: ...}``.

    ``None`` gives the paper's ``lqr4``. Raises ParamsError naming the bad key.
    """
    from ..params import _safe_yaml, read_yaml_file

    if path is None and text is None:
        return Lqr().validate()
    source = "<string>" if path is None else str(path)
    if text is None:
        text = read_yaml_file(path, "controller file", "check the --controller path")
    data = _safe_yaml(text, source)
    if not isinstance(data, dict) or set(data) - {"controller"}:
        extra = sorted(set(data) - {"controller"}) if isinstance(data, dict) else None
        raise ParamsError(f"{source}: {extra[0] + ': unknown key; ' if extra else ''}"
                          "expected a mapping 'controller: {type: ...}'")
    base_dir = Path(path).resolve().parent if path is not None else Path.cwd()
    try:
        return controller_from_data(data.get("controller") or {}, "controller", base_dir)
    except ParamsError as err:
        raise ParamsError(f"{source}: {err}") from None


def dump_controller(config) -> str:
    """A controller configuration as the YAML text ``controller: {...}`` that loads it back.

    Numbers are written exactly (``repr`` of each float), fields at their default are left out.
    """
    import dataclasses as dc

    import yaml

    def plain(value):
        if dc.is_dataclass(value):
            return plain(dc.asdict(value))
        if isinstance(value, np.ndarray):
            return plain(value.tolist())
        if isinstance(value, (list, tuple)):
            return [plain(v) for v in value]
        if isinstance(value, dict):
            return {str(k): plain(v) for k, v in value.items()}
        if isinstance(value, (np.floating, np.integer)):
            return value.item()
        return value

    aliases = {f: k for k, f in getattr(type(config), "YAML_ALIASES", {}).items()}
    defaults = type(config)()
    data = {"type": config.type}
    for field in dc.fields(config):
        if not field.init or field.name == "type":
            continue
        value = getattr(config, field.name)
        if field.name in ("rate_hz", "delay_samples") or value != getattr(defaults, field.name):
            data[aliases.get(field.name, field.name)] = plain(value)
    return yaml.safe_dump({"controller": data}, default_flow_style=None, sort_keys=False, width=100)


def design_controller(config, params) -> DesignedController:
    """Design ``config`` (any controller type, or a python-control system) on ``params``."""
    if isinstance(config, DesignedController):
        return config
    if not isinstance(config, ControllerBase):
        return from_control(config)
    config.validate()
    try:
        return config.synthesize(params)
    except ParamsError:
        raise
    except (RuntimeError, ValueError, ArithmeticError, np.linalg.LinAlgError) as err:
        raise ParamsError(f"controller: the {config.type} design failed on these parameters "
                          f"({err.__class__.__name__}: {str(err).splitlines()[0] if str(err) else ''}); "
                          "check the weights or gains") from None


def from_control(system, rate_hz: float = 200.0, delay_samples: int = 0,
                 discretization: str = "tustin") -> DesignedController:
    """A python-control ``StateSpace`` or ``TransferFunction`` (u from y) as a controller.

    A continuous system is sampled at ``rate_hz`` (``discretization``); a
    discrete one runs at its own ``dt``.
    """
    from .state_space import StateSpace as _SS
    from .state_space import discretize, lti_design

    law = LinearController.from_control(system, 1.0 / rate_hz)
    if law.dt:
        rate_hz = 1.0 / law.dt
    config = _SS(type="state_space", rate_hz=rate_hz, delay_samples=delay_samples,
                 A=law.A.tolist(), B=law.B.tolist(), C=law.C.tolist(), D=law.D.tolist(),
                 domain="discrete" if law.dt else "continuous", discretization=discretization)
    config.validate()
    if not law.dt:
        law = discretize(law, config.period, discretization)
    return lti_design(config, law, {"from": "python-control"})
