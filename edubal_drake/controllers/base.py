"""What every controller type shares: its YAML fields, the typed loader, the designed result.

A controller type is a dataclass registered under one or more ``type``
names (:func:`register`). Its ``synthesize(params)`` returns a
:class:`DesignedController`: the law's Drake system for the firmware (built
on demand), its linear model for the analyses (:class:`LinearController`),
and its rate and compute delay. The firmware's chain around the law (input
forming, delay, enable) is in :mod:`edubal_drake.systems.controllers`.

No ``from __future__ import annotations`` here: the loader reads the
dataclass field types at run time.
"""


import dataclasses as dc
import math
import re
import typing
from pathlib import Path

import numpy as np

from ..params import Params, ParamsError
from .linear import LinearController

__all__ = ["Matrix", "ControllerBase", "LinearController", "DesignedController", "register",
           "CONTROLLER_TYPES", "controller_from_data", "as_matrix", "check_choice", "check_gains",
           "MAX_DELAY_SAMPLES"]

#: A YAML matrix: a list of rows, a list meaning a diagonal, or a number meaning a 1x1 matrix.
Matrix = typing.NewType("Matrix", list)
#: Largest compute delay of any controller [controller samples].
MAX_DELAY_SAMPLES = 20
#: Largest controller state (a bound on the work of every analysis).
MAX_CONTROLLER_STATES = 40
#: Largest magnitude of any gain or matrix entry of a controller.
MAX_ENTRY = 1e6
#: Type name -> controller class (filled by :func:`register`).
CONTROLLER_TYPES: dict = {}


def register(*names: str):
    """Class decorator: make a controller dataclass loadable under ``type: NAME``."""
    def add(cls):
        for name in names:
            CONTROLLER_TYPES[name] = cls
        return cls
    return add


@dc.dataclass
class DesignedController:
    """A controller designed and ready to wire: what the firmware runs and the analyses use.

    Attributes
    ----------
    kind : str
        The controller's ``type``.
    period : float
        Sample time of the law [s].
    delay_samples : int
        Controller samples between computing u and applying it.
    make_law : callable() -> System
        Builds the law's Drake system (input ports ``y`` [4], ``command`` [4],
        optionally ``enable`` [1]; output ``wheel_speed_ref`` [1]).
    linear : LinearController or None
        The law's linear model (None: found by linearizing ``make_law()``).
    state_feedback : array or None
        ``K`` (u = -K (x, mu)) when the law is static state feedback on the
        4 states and its own last ``delay_samples`` outputs ``mu`` (oldest first).
    config : object
        The controller's configuration.
    """

    kind: str
    period: float
    delay_samples: int
    make_law: typing.Callable
    linear: typing.Optional[LinearController]
    state_feedback: typing.Optional[np.ndarray]
    config: object
    info: dict = dc.field(default_factory=dict)

    def linear_law(self) -> LinearController:
        """The law's linear model: declared, or by linearizing its Drake system."""
        if self.linear is None:
            from .linearization import linearize_law

            self.linear, self.info["linearization"] = linearize_law(self.make_law(), self.period)
        return self.linear


_SCIENTIFIC = re.compile(r"^[+-]?(\d+\.?\d*|\.\d+)[eE][+-]?\d+$")


def yaml_number(value):
    """``value`` as a float when it is a number, or a string YAML 1.1 leaves unparsed (``1e-8``)."""
    if isinstance(value, str) and _SCIENTIFIC.match(value.strip()):
        return float(value)
    return value


def as_matrix(value, rows: int | None, cols: int | None, where: str, flat: str = "diagonal"
              ) -> np.ndarray:
    """A YAML matrix (rows, a flat list, or a number) as an array of the expected shape.

    A flat list is the diagonal (``flat="diagonal"``) or one row (``flat="row"``).
    """
    def number(v):
        return isinstance(v, (int, float)) and not isinstance(v, bool)

    value = yaml_number(value)
    if isinstance(value, list):
        value = [[yaml_number(v) for v in row] if isinstance(row, list) else yaml_number(row)
                 for row in value]
    if number(value):
        M = np.array([[float(value)]])
    elif isinstance(value, list) and value and all(isinstance(v, list) for v in value):
        if len({len(v) for v in value}) != 1:
            raise ParamsError(f"{where}: the rows have different lengths")
        if not all(number(v) for row in value for v in row):
            raise ParamsError(f"{where}: every entry must be a number, got {value!r}")
        M = np.array(value, dtype=float)
    elif isinstance(value, list) and all(number(v) for v in value):
        M = np.array(value, dtype=float)
        M = (np.diag(M) if flat == "diagonal" else M.reshape(1, -1)) if value else np.zeros((0, 0))
    else:
        raise ParamsError(f"{where}: expected a matrix (list of rows of numbers), a list (its "
                          f"diagonal) or a number, got {value!r}")
    if not np.all(np.isfinite(M)):
        raise ParamsError(f"{where}: every entry must be a finite number")
    if M.size and np.max(np.abs(M)) > MAX_ENTRY:
        raise ParamsError(f"{where}: entries must lie within +-{MAX_ENTRY:g}")
    if (rows is not None and M.shape[0] != rows) or (cols is not None and M.shape[1] != cols):
        want = f"{rows if rows is not None else 'n'} x {cols if cols is not None else 'n'}"
        raise ParamsError(f"{where}: expected {want}, got {M.shape[0]} x {M.shape[1]}")
    return M


@dc.dataclass
class ControllerBase:
    """Fields every controller type has.

    Attributes
    ----------
    type : str
        The controller type (the YAML ``type`` key).
    rate_hz : float
        Sample rate of the law [Hz]; for the as-run model a whole fraction of
        the PI rate (``firmware.pi_rate_hz``).
    delay_samples : int
        Compute delay, 0 .. 20 controller samples.
    """

    type: str = ""
    rate_hz: float = 200.0
    delay_samples: int = 0

    @property
    def period(self) -> float:
        """Sample time [s]."""
        return 1.0 / self.rate_hz

    def validate(self) -> "ControllerBase":
        """Check the common fields, then the type's own (:meth:`_validate`)."""
        if not (math.isfinite(self.rate_hz) and 1.0 <= self.rate_hz <= 10000.0):
            raise ParamsError(f"controller.rate_hz: got {self.rate_hz}, use 1 .. 10000 Hz")
        if not 0 <= self.delay_samples <= MAX_DELAY_SAMPLES:
            raise ParamsError(f"controller.delay_samples: got {self.delay_samples}, use a whole "
                              f"number 0 .. {MAX_DELAY_SAMPLES}")
        self._validate()
        return self

    def _validate(self) -> None:
        """Type-specific checks (raise ParamsError naming the key)."""

    def synthesize(self, params: Params) -> DesignedController:  # pragma: no cover - abstract
        raise NotImplementedError


# ----------------------------------------------------------------------------- the typed loader
def check_choice(config, key: str, choices: tuple) -> None:
    """``config.key`` is one of ``choices`` (ParamsError naming ``controller.key`` otherwise)."""
    value = getattr(config, key)
    if value not in choices:
        raise ParamsError(f"controller.{key}: got {value!r}, use {' or '.join(choices)}")


def check_gains(values, where: str) -> None:
    """Every entry of a gain list finite and within +-MAX_ENTRY (ParamsError naming ``where``)."""
    for v in values:
        if not (math.isfinite(v) and abs(v) <= MAX_ENTRY):
            raise ParamsError(f"{where}: every gain must be finite and within +-{MAX_ENTRY:g}, "
                              f"got {v!r}")


def _check_number(value, where: str, integer: bool = False):
    value = value if integer else yaml_number(value)
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ParamsError(f"{where}: expected a {'whole number' if integer else 'number'}, "
                          f"got {value!r}")
    if integer and not isinstance(value, int):
        raise ParamsError(f"{where}: expected a whole number, got {value!r}")
    if not math.isfinite(value):
        raise ParamsError(f"{where}: expected a finite number, got {value!r}")
    return int(value) if integer else float(value)


def _convert(value, hint, where: str):
    """``value`` (plain YAML) converted to the field type ``hint``; ParamsError names ``where``."""
    origin = typing.get_origin(hint)
    if origin is typing.Union:
        args = [a for a in typing.get_args(hint) if a is not type(None)]
        if value is None:
            return None
        return _convert(value, args[0], where)
    if hint is Matrix:
        as_matrix(value, None, None, where)
        return value
    if hint is float:
        return _check_number(value, where)
    if hint is int:
        return _check_number(value, where, integer=True)
    if hint is bool:
        if not isinstance(value, bool):
            raise ParamsError(f"{where}: expected true or false, got {value!r}")
        return value
    if hint is str:
        if not isinstance(value, str):
            raise ParamsError(f"{where}: expected a string, got {value!r}")
        return value
    if origin in (list, typing.List):
        (item,) = typing.get_args(hint)
        if not isinstance(value, list):
            raise ParamsError(f"{where}: expected a list, got {value!r}")
        return [_convert(v, item, f"{where}[{i}]") for i, v in enumerate(value)]
    if origin in (dict, typing.Dict):
        key_type, item = typing.get_args(hint)
        if not isinstance(value, dict):
            raise ParamsError(f"{where}: expected a mapping, got {value!r}")
        if item is typing.Any:
            return dict(value)
        return {str(k): _convert(v, item, f"{where}.{k}") for k, v in value.items()}
    if dc.is_dataclass(hint):
        return _build(hint, value, where)
    if hint is typing.Any:
        return value
    raise TypeError(f"{where}: unsupported field type {hint!r}")  # pragma: no cover


def _build(cls, data, where: str):
    """An instance of dataclass ``cls`` from a YAML mapping; unknown or bad keys named."""
    if not isinstance(data, dict):
        raise ParamsError(f"{where}: expected a mapping of keys, got {data!r}")
    aliases = getattr(cls, "YAML_ALIASES", {})
    fields = {f.name: f for f in dc.fields(cls) if f.init}
    yaml_key = {f: k for k, f in aliases.items()}
    names = {yaml_key.get(f, f): f for f in fields}  # YAML key -> field
    hints = typing.get_type_hints(cls)
    values = {}
    for key, value in data.items():
        if key not in names:
            raise ParamsError(f"{where}.{key}: unknown key for this controller type; valid keys "
                              f"are {', '.join(sorted(names))}")
        values[names[key]] = _convert(value, hints[names[key]], f"{where}.{key}")
    return cls(**values)


def controller_from_data(data, source: str = "controller", base_dir: Path | None = None):
    """A validated controller configuration from its YAML mapping ``{type: ..., ...}``.

    ``base_dir`` is the folder of the YAML file (``python`` controllers name
    their file relative to it). Raises ParamsError naming the key.
    """
    if not isinstance(data, dict):
        raise ParamsError(f"{source}: expected a mapping with a type, got {data!r}")
    kind = data.get("type", "lqr4")
    if not isinstance(kind, str) or kind not in CONTROLLER_TYPES:
        raise ParamsError(f"{source}.type: got {kind!r}; use one of "
                          f"{', '.join(sorted(CONTROLLER_TYPES))}")
    config = _build(CONTROLLER_TYPES[kind], {**data, "type": kind}, source)
    if hasattr(config, "base_dir"):
        config.base_dir = str(base_dir) if base_dir is not None else ""
    try:
        return config.validate()
    except ParamsError as err:
        message = str(err)
        if source != "controller" and message.startswith("controller"):
            message = source + message[len("controller"):]
        raise ParamsError(message) from None
