"""Typed parameters of EduBal: the single source every model reads.

Note: no ``from __future__ import annotations`` here; Drake's YAML loader
reads the dataclass field types at run time.

All values are SI (kg, m, s, rad, V) unless the field name says otherwise.
Defaults are the paper's values (Framing et al., IFAC 2020, Table 1 and
Section 2.2) or, where the paper is silent, documented assumptions
(``docs/modeling.md``).

YAML files are read with :func:`load_params`; missing keys take the
defaults, unknown keys, wrong types, NaN and non-physical values raise
:class:`ParamsError` naming the key, for example::

    robot: {m: 0.933, r: 0.04, l: 0.0857, g: 9.81}
    servo: {K: 1.0, t_em: 0.0994}
"""


import dataclasses as dc
import math
import typing
from pathlib import Path

import yaml

__all__ = [
    "RobotParams",
    "ServoParams",
    "MotorParams",
    "PiDesignSpec",
    "Params",
    "ParamsError",
    "load_params",
    "params_from_yaml_text",
    "dump_params",
    "replace",
]


class ParamsError(ValueError):
    """A parameter file or value is invalid; the message names the key and the fix."""


# Roll and yaw inertia relative to pitch inertia, from a uniform box of the
# body's size (depth 101 mm, width 150 mm, height 195 mm) whose pitch inertia
# is raised to m l^2 by the mass at its ends (battery on top, motors below).
ROLL_TO_PITCH_INERTIA = 1.14
YAW_TO_PITCH_INERTIA = 0.365


@dc.dataclass
class RobotParams:
    """Mechanical parameters of the robot.

    Attributes
    ----------
    m : float
        Upper body mass [kg] (paper Table 1: 0.933).
    r : float
        Wheel radius [m] (paper Table 1: 0.04).
    l : float
        Distance from the wheel axle to the body centre of mass [m]
        (paper Table 1: 0.0857).
    g : float
        Gravitational acceleration [m/s^2].
    Iyy : float or None
        Body pitch inertia about its centre of mass [kg m^2]. ``None`` means
        ``m * l**2``, which the paper's Lagrangian implies (the ``2 l^2 m``
        term of its Eq. 3); the commented-out table entry 6.86e-3 agrees.
    Ixx, Izz : float or None
        Body roll and yaw inertia about the centre of mass [kg m^2]; only the
        3-D contact model uses them. ``None`` scales the pitch inertia by the
        ratios of a 101 x 150 x 195 mm box (assumption, docs/modeling.md).
    equilibrium_tilt_deg : float
        Body-axis tilt at which the centre of mass is above the axle [deg]
        (paper Section 4.1: about 10.5). Sets the centre-of-mass offset in
        the body frame; Drake recovers the tilt from the URDF.
    track_width : float
        Distance between the wheel contact planes [m] (assumption from the
        206 mm outer width).
    wheel_mass : float
        Mass of one wheel [kg] (0.99 kg total minus the 0.933 kg body, split
        in two). The paper's analysis model treats wheels as weightless.
    wheel_width : float
        Tyre width [m] (assumption).
    """

    m: float = 0.933
    r: float = 0.04
    l: float = 0.0857
    g: float = 9.81
    Iyy: typing.Optional[float] = None
    Ixx: typing.Optional[float] = None
    Izz: typing.Optional[float] = None
    equilibrium_tilt_deg: float = 10.5
    track_width: float = 0.18
    wheel_mass: float = 0.0285
    wheel_width: float = 0.025

    @property
    def pitch_inertia(self) -> float:
        """Body pitch inertia about its centre of mass [kg m^2]."""
        return self.m * self.l**2 if self.Iyy is None else self.Iyy

    @property
    def roll_inertia(self) -> float:
        """Body roll inertia about its centre of mass [kg m^2]."""
        return ROLL_TO_PITCH_INERTIA * self.pitch_inertia if self.Ixx is None else self.Ixx

    @property
    def yaw_inertia(self) -> float:
        """Body yaw inertia about its centre of mass [kg m^2]."""
        return YAW_TO_PITCH_INERTIA * self.pitch_inertia if self.Izz is None else self.Izz

    @property
    def equilibrium_tilt(self) -> float:
        """Equilibrium tilt of the body axis [rad]."""
        return math.radians(self.equilibrium_tilt_deg)

    @property
    def com_in_body(self) -> tuple[float, float, float]:
        """Centre of mass in the body frame (origin on the axle, z along the body axis) [m].

        The offset is backwards (-x), so that the body axis leans forward by
        :attr:`equilibrium_tilt` when the centre of mass is above the axle.
        """
        a = self.equilibrium_tilt
        return (-self.l * math.sin(a), 0.0, self.l * math.cos(a))


@dc.dataclass
class ServoParams:
    """Closed-loop wheel-velocity servo, approximated as first order (paper Eq. 6).

    Attributes
    ----------
    K : float
        Static gain from wheel speed reference to wheel speed [-] (paper: 1).
    t_em : float
        Time constant [s] (paper: 0.0994).
    """

    K: float = 1.0
    t_em: float = 0.0994


@dc.dataclass
class MotorParams:
    """Identified open-loop DC motor model G_EM = gain / (tau s + 1) (paper Eq. 5).

    Attributes
    ----------
    gain : float
        Wheel speed per armature voltage at steady state [rad/s/V] (paper: 2.6).
    tau : float
        Mechanical time constant [s] (paper: 0.038).
    voltage_limit : float
        Supply voltage limit [V] (12 V motors).
    """

    gain: float = 2.6
    tau: float = 0.038
    voltage_limit: float = 12.0


@dc.dataclass
class PiDesignSpec:
    """Pole-placement specification of the motor PI speed loop (paper Section 2.2).

    Attributes
    ----------
    settling_time : float
        Settling time of the dominant closed-loop pole [s] (paper: 0.5).
    settling_band : float
        Band that defines the settling time (0.02 = 2 %), so the dominant
        pole is ``-ln(settling_band) / settling_time``.
    natural_frequency_max : float
        Upper bound on the closed-loop natural frequency [rad/s]
        (paper: "at most 30 1/s"); the design uses the bound.
    """

    settling_time: float = 0.5
    settling_band: float = 0.02
    natural_frequency_max: float = 30.0


@dc.dataclass
class Params:
    """All parameters of one EduBal configuration."""

    robot: RobotParams = dc.field(default_factory=RobotParams)
    servo: ServoParams = dc.field(default_factory=ServoParams)
    motor: MotorParams = dc.field(default_factory=MotorParams)
    pi_design: PiDesignSpec = dc.field(default_factory=PiDesignSpec)

    def validate(self) -> "Params":
        """Check physical plausibility; raise :class:`ParamsError` naming the key."""
        _validate(self)
        return self


# --------------------------------------------------------------------------
# Validation rules: (path, predicate, what the value must be).
_POSITIVE = ("must be > 0", lambda v: v > 0)
_RULES: dict[str, tuple[str, typing.Callable[[float], bool]]] = {
    "robot.m": _POSITIVE,
    "robot.r": _POSITIVE,
    "robot.l": _POSITIVE,
    "robot.g": _POSITIVE,
    "robot.Iyy": _POSITIVE,
    "robot.Ixx": _POSITIVE,
    "robot.Izz": _POSITIVE,
    "robot.track_width": _POSITIVE,
    "robot.wheel_mass": _POSITIVE,
    "robot.wheel_width": _POSITIVE,
    "robot.equilibrium_tilt_deg": ("must be within (-45, 45) degrees", lambda v: -45 < v < 45),
    "servo.K": _POSITIVE,
    "servo.t_em": _POSITIVE,
    "motor.gain": _POSITIVE,
    "motor.tau": _POSITIVE,
    "motor.voltage_limit": _POSITIVE,
    "pi_design.settling_time": _POSITIVE,
    "pi_design.settling_band": ("must be within (0, 1)", lambda v: 0 < v < 1),
    "pi_design.natural_frequency_max": _POSITIVE,
}


def _validate(params: Params) -> None:
    for path, (what, ok) in _RULES.items():
        section, key = path.split(".")
        value = getattr(getattr(params, section), key)
        if value is None:
            continue
        if not math.isfinite(value):
            raise ParamsError(f"{path}: got {value}, expected a finite number")
        if not ok(value):
            raise ParamsError(f"{path}: got {value}, {what}")
    rp = params.robot
    # Rigid-body inertia must satisfy the triangle inequality.
    I = (rp.roll_inertia, rp.pitch_inertia, rp.yaw_inertia)
    for i in range(3):
        if I[i] > I[(i + 1) % 3] + I[(i + 2) % 3] + 1e-15:
            raise ParamsError(
                "robot.Ixx/Iyy/Izz: principal inertias "
                f"{I} violate the triangle inequality; choose physically possible values"
            )
    if rp.wheel_width >= rp.track_width:
        raise ParamsError("robot.wheel_width: must be smaller than robot.track_width")


# --------------------------------------------------------------------------
# YAML in and out.
def _check_against_schema(data: object, schema: type, path: str) -> None:
    """Walk ``data`` against dataclass ``schema``; raise ParamsError naming the key."""
    where = path or "top level"
    if not isinstance(data, dict):
        raise ParamsError(f"{where}: expected a mapping of keys, got {type(data).__name__}")
    fields = {f.name: f for f in dc.fields(schema)}
    hints = typing.get_type_hints(schema)
    for key, value in data.items():
        key_path = f"{path}.{key}" if path else str(key)
        if key not in fields:
            raise ParamsError(
                f"{key_path}: unknown key; valid keys here are {', '.join(sorted(fields))}"
            )
        hint = hints[key]
        args = typing.get_args(hint)
        optional = type(None) in args
        base = next((a for a in args if a is not type(None)), hint) if args else hint
        if dc.is_dataclass(base):
            _check_against_schema(value, base, key_path)
        elif value is None:
            if not optional:
                raise ParamsError(f"{key_path}: missing value, expected a number")
        elif base is float:
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ParamsError(f"{key_path}: expected a number, got {value!r}")


def params_from_yaml_text(text: str, source: str = "<string>") -> Params:
    """Parse YAML text into validated :class:`Params`.

    Parameters
    ----------
    text : str
        YAML document; an empty document gives the defaults.
    source : str
        Name used in error messages (usually the file name).
    """
    from pydrake.common.yaml import yaml_load_typed

    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        at = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = getattr(err, "problem", None) or "invalid syntax"
        raise ParamsError(f"{source}: malformed YAML{at}: {problem}") from None
    if data is None:
        data = {}
    try:
        _check_against_schema(data, Params, "")
    except ParamsError as err:
        raise ParamsError(f"{source}: {err}") from None
    params = yaml_load_typed(schema=Params, data=yaml.safe_dump(data), defaults=Params())
    try:
        return params.validate()
    except ParamsError as err:
        raise ParamsError(f"{source}: {err}") from None


def load_params(path: str | Path | None = None) -> Params:
    """Load parameters from a YAML file; ``None`` gives the paper's defaults.

    Raises
    ------
    ParamsError
        If the file is missing, unreadable, malformed or holds invalid values.
    """
    if path is None:
        return Params().validate()
    path = Path(path)
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise ParamsError(f"{path}: no such parameter file; check the --params path") from None
    except (OSError, UnicodeDecodeError) as err:
        raise ParamsError(f"{path}: cannot read parameter file ({err.__class__.__name__})") from None
    return params_from_yaml_text(text, source=str(path))


def dump_params(params: Params) -> str:
    """Serialize :class:`Params` to YAML text (all keys, round-trips through :func:`load_params`)."""
    from pydrake.common.yaml import yaml_dump_typed

    return yaml_dump_typed(params)


def replace(params: Params, **changes: float) -> Params:
    """Return a copy with dotted-key changes, e.g. ``replace(p, **{"robot.l": 0.09})``."""
    sections = {f.name: getattr(params, f.name) for f in dc.fields(params)}
    for dotted, value in changes.items():
        section, key = dotted.split(".")
        sections[section] = dc.replace(sections[section], **{key: value})
    return Params(**sections).validate()

