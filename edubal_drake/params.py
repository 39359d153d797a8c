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
import numbers
import typing
from pathlib import Path

import yaml

__all__ = [
    "FIRMWARE_CODES",
    "RobotParams",
    "ServoParams",
    "MotorParams",
    "PiDesignSpec",
    "Params",
    "ParamsError",
    "check_field_ranges",
    "ranged_field",
    "exactly_one",
    "check_name",
    "load_typed",
    "load_params",
    "params_from_yaml_text",
    "dump_params",
    "replace",
    "copy_params",
    "FirmwareParams",
    "SupervisorParams",
    "SensorParams",
    "BatteryParams",
]


class ParamsError(ValueError):
    """A parameter file or value is invalid; the message names the key and the fix."""


def ranged_field(default, low, high, unit: str, lo_open: bool = False, hi_open: bool = False):
    """A dataclass field with its plausible range and unit, kept beside it and checked by
    :func:`check_field_ranges` (``lo_open``/``hi_open``: the bound itself is excluded)."""
    return dc.field(default=default, metadata={"range": (low, high, lo_open, hi_open),
                                                "unit": unit})


_field = ranged_field

#: The firmware codes a loop can run (``firmware.code``): the Python blocks, the C firmware in
#: float32 (what the robot runs), the same C source in double precision.
FIRMWARE_CODES = ("python", "c", "c-double")


def _interval(f: dc.Field) -> str:
    low, high, lo_open, hi_open = f.metadata["range"]
    show = (lambda v: str(v)) if isinstance(low, int) else (lambda v: f"{v:g}")
    return f"{'(' if lo_open else '['}{show(low)}, {show(high)}{')' if hi_open else ']'}"


def parameter_ranges() -> dict[str, tuple[str, str]]:
    """Every ranged parameter: dotted key -> (interval, unit), e.g.
    ``"robot.m": ("[0.01, 100]", "kg")``; :meth:`Params.validate` enforces them."""
    out = {}
    for section in dc.fields(Params):
        for f in dc.fields(section.default_factory()):
            if "range" in f.metadata:
                out[f"{section.name}.{f.name}"] = (_interval(f), f.metadata["unit"])
    return out


def parameter_range(key: str) -> tuple[float, float] | None:
    """(low, high) of a dotted parameter key, None if it has no range."""
    section, _, name = key.partition(".")
    for s in dc.fields(Params):
        if s.name == section:
            for f in dc.fields(s.default_factory()):
                if f.name == name and "range" in f.metadata:
                    return f.metadata["range"][0], f.metadata["range"][1]
    return None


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

    m: float = _field(0.933, 0.01, 100.0, 'kg')
    r: float = _field(0.04, 0.005, 1.0, 'm')
    l: float = _field(0.0857, 0.001, 2.0, 'm')
    g: float = _field(9.81, 0.1, 100.0, 'm/s^2')
    Iyy: typing.Optional[float] = _field(None, 1e-08, 100.0, 'kg m^2')
    Ixx: typing.Optional[float] = _field(None, 1e-08, 100.0, 'kg m^2')
    Izz: typing.Optional[float] = _field(None, 1e-08, 100.0, 'kg m^2')
    equilibrium_tilt_deg: float = _field(10.5, -45.0, 45.0, 'deg', lo_open=True, hi_open=True)
    track_width: float = _field(0.18, 0.01, 2.0, 'm')
    wheel_mass: float = _field(0.0285, 0.0001, 10.0, 'kg')
    wheel_width: float = _field(0.025, 0.001, 0.5, 'm')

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
    def wheel_inertia(self) -> float:
        """Spin inertia of one wheel (a uniform disc, m_w r^2 / 2) [kg m^2]."""
        return self.wheel_mass * self.r**2 / 2.0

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

    K: float = _field(1.0, 0.001, 1000.0, '1')
    t_em: float = _field(0.0994, 0.0001, 10.0, 's')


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
        Supply voltage limit [V] (12 V motors on the 12 V line of the power board).
    gear_ratio : float
        Gearbox reduction (paper Sec. 4.1: 30:1).
    rotor_inertia : float
        Rotor inertia on the motor shaft [kg m^2] (assumption). With the
        identified gain and time constant it fixes the electrical constants:
        back-EMF constant k = 1/gain, resistance R = k^2 tau / J, J the wheel
        plus reflected rotor inertia (docs/modeling.md).
    backlash_deg : float
        Total gearbox backlash at the wheel [deg] (assumption; the paper
        reports "significant backlash" without a number).
    """

    gain: float = _field(2.6, 0.001, 10000.0, 'rad/(s V)')
    tau: float = _field(0.038, 0.0001, 10.0, 's')
    voltage_limit: float = _field(12.0, 0.1, 1e4, "V")
    gear_ratio: float = _field(30.0, 1.0, 1000.0, '1')
    rotor_inertia: float = _field(1.0e-6, 1e-12, 0.01, 'kg m^2')
    backlash_deg: float = _field(0.5, 0.0, 20.0, 'deg')

    @property
    def reflected_inertia(self) -> float:
        """Rotor inertia seen at the wheel, N^2 J_rotor [kg m^2]."""
        return self.gear_ratio**2 * self.rotor_inertia

    @property
    def backlash(self) -> float:
        """Total backlash at the wheel [rad]."""
        return math.radians(self.backlash_deg)


@dc.dataclass
class PiDesignSpec:
    """Pole-placement specification of the motor PI speed loop (paper Section 2.2).

    Attributes
    ----------
    settling_time : float
        Settling time of the dominant closed-loop pole [s] (paper: 0.5).
    settling_band : float
        Band that defines the settling time, so the dominant pole is
        ``-ln(settling_band) / settling_time``. Default ``e^-5`` (0.674 %):
        settled after five time constants, the reading under which the
        paper's dominant pole is its printed t_EM (0.1 s vs 0.0994 s;
        docs/modeling.md). A 2 % band would give 0.128 s.
    natural_frequency_max : float
        Upper bound on the closed-loop natural frequency [rad/s]
        (paper: "at most 30 1/s"); the design uses the bound.
    """

    settling_time: float = _field(0.5, 0.001, 100.0, 's')
    settling_band: float = _field(math.exp(-5.0), 0.0, 1.0, '1', lo_open=True, hi_open=True)
    natural_frequency_max: float = _field(30.0, 0.1, 10000.0, 'rad/s')


@dc.dataclass
class SensorParams:
    """Encoders and IMU (assumptions where the paper is silent; docs/modeling.md).

    Attributes
    ----------
    encoder_counts_per_rev : float
        Encoder counts per wheel revolution (assumption: a 12-bit magnetic
        angle sensor on the motor shaft, 4096 x 30:1 = 122880; a 1 kHz PI
        speed loop cannot work with the 1440 counts of a Hall encoder).
    imu_position : list of float
        IMU position in the body frame [m] (on the logic board).
    accel_noise_std : float
        Accelerometer white-noise standard deviation per sample [m/s^2].
    gyro_noise_std : float
        Gyro white-noise standard deviation per sample [rad/s].
    gyro_bias : list of float
        Constant gyro bias (x, y, z) [rad/s] left after the IMU calibration
        (assumption: 0.1 deg/s on the pitch axis).
    imu_rate_hz : float
        IMU sample rate [Hz].
    noise_seed : int
        Seed of the sensor noise (:class:`~edubal_drake.systems.sensors.ImuNoise`, a
        counter-based generator: a run depends on the seed alone).
    accel_filter_hz : float
        Cut-off of the accelerometer's digital low-pass filter [Hz]
        (assumption; MEMS IMUs offer 5-200 Hz; 5 Hz keeps the backlash
        vibration out of the tilt, docs/modeling.md).
    """

    encoder_counts_per_rev: float = _field(122880.0, 1.0, 1e13, "counts")
    imu_position: typing.List[float] = dc.field(default_factory=lambda: [0.034, 0.0, 0.09])
    accel_noise_std: float = _field(0.05, 0.0, 100.0, 'm/s^2')
    gyro_noise_std: float = _field(0.005, 0.0, 10.0, 'rad/s')
    gyro_bias: typing.List[float] = dc.field(default_factory=lambda: [0.0, 0.002, 0.0])
    imu_rate_hz: float = _field(1000.0, 1.0, 100000.0, 'Hz')
    accel_filter_hz: float = _field(5.0, 0.01, 100000.0, 'Hz')
    noise_seed: int = _field(0, 0, 9223372036854775807, '1')


@dc.dataclass
class BatteryParams:
    """The 3-cell 9.9 V 2100 mAh LiFePO4 battery (paper Sec. 4.1) and its monitor thresholds.

    Attributes
    ----------
    cells : int
        Number of cells in series.
    capacity_ah : float
        Capacity [A h].
    initial_soc : float
        Initial state of charge [0..1].
    internal_resistance : float
        Internal resistance per cell [ohm].
    quiescent_current : float
        Current drawn by the electronics at the battery [A].
    converter_efficiency : float
        Efficiency of the 12 V motor supply and H-bridges [-].
    warning_cell_voltage : float
        Per-cell voltage below which the monitor warns [V].
    cutoff_cell_voltage : float
        Per-cell voltage below which the motors are switched off [V].
    """

    cells: int = _field(3, 1, 4, 'cells')
    capacity_ah: float = _field(2.1, 0.01, 1000.0, 'A h')
    initial_soc: float = _field(0.9, 0.0, 1.0, '1')
    internal_resistance: float = _field(0.03, 0.0, 100.0, 'ohm')
    quiescent_current: float = _field(0.15, 0.0, 100.0, 'A')
    converter_efficiency: float = _field(0.85, 0.0, 1.0, '1', lo_open=True)
    warning_cell_voltage: float = _field(3.0, 0.5, 5.0, 'V')
    cutoff_cell_voltage: float = _field(2.8, 0.5, 5.0, 'V')


@dc.dataclass
class FirmwareParams:
    """Rates and filters of the firmware (the Simulink model on the robot).

    Attributes
    ----------
    pi_rate_hz : float
        Rate of the wheel-speed PI loops and the odometry [Hz].
    speed_filter_hz : float
        Cut-off of the first-order filter on the encoder speed [Hz].
    estimator : str
        Tilt estimator: ``"complementary"`` or ``"kalman"``.
    complementary_time_constant : float
        Cross-over time constant of the complementary filter [s].
    kalman_gyro_noise : float
        Gyro noise density assumed by the Kalman filter [rad/s per sample].
    kalman_bias_walk : float
        Gyro bias random walk assumed by the Kalman filter [rad/s per sqrt(s)].
    kalman_accel_angle_noise : float
        Noise of the accelerometer tilt, body accelerations included [rad]
        (0.3: horizontal accelerations of 1-3 m/s^2 while driving).
    code : str
        Which firmware code runs: ``"python"`` (the Python blocks), ``"c"`` (the C firmware of
        ``firmware/``, float32 as on the robot, software in the loop) or ``"c-double"`` (the
        same C source with ``EDUBAL_REAL=double``, to measure what float32 costs).
    """

    pi_rate_hz: float = _field(1000.0, 10.0, 100000.0, 'Hz')
    speed_filter_hz: float = _field(40.0, 0.01, 100000.0, 'Hz')
    estimator: str = "kalman"
    complementary_time_constant: float = _field(0.5, 0.001, 100.0, 's')
    kalman_gyro_noise: float = _field(0.005, 1e-09, 1000.0, 'rad/s')
    kalman_bias_walk: float = _field(0.002, 1e-09, 1000.0, 'rad/s^(3/2)')
    kalman_accel_angle_noise: float = _field(0.3, 1e-09, 1000.0, 'rad')
    code: str = "python"


@dc.dataclass
class SupervisorParams:
    """Safety supervisor (paper Sec. 4.4) thresholds.

    Attributes
    ----------
    theta_min_deg, theta_max_deg : float
        Angle limiter: motors off outside this body-axis pitch range [deg]
        (paper: -30 and 40).
    slip_threshold : float
        Wheel-slip / pick-up monitor: |p_dd_IMU - r phi_dd| above this
        [m/s^2], after a low-pass filter, ...
    slip_filter_hz : float
        ... filtered at this cut-off [Hz] ...
    slip_persistence : float
        ... for at least this long [s], trips the monitor.
    slip_speed_threshold : float
        ... or when the slip speed, a leaky integral of the same difference,
        exceeds this [m/s] (slow slip on a slippery floor) ...
    slip_speed_window : float
        ... with this leak time constant [s].
    slip_model : str
        ``"full"``: the expected IMU acceleration includes the body rotation
        (r theta_dd and the IMU lever arm); ``"paper"``: r phi_dd only, as in
        the paper (false trips in hard manoeuvres, docs/modeling.md).
    rearm_angle_deg : float
        Re-arm needs |theta - theta_eq| below this [deg] ...
    rearm_rate : float
        ... and |theta_dot| and |phi_dot| below this [rad/s] ...
    rearm_time : float
        ... for this long [s] (not after a slip or battery fault), or a press
        of ``rearm_button`` inside the angle limits.
    rearm_button : int
        Index of the re-arm button.
    soft_start_time : float
        Motor voltage ramps from 0 to full over this time after arming [s].
    battery_persistence : float
        A cell must stay below the cut-off this long to trip [s].
    start_armed : bool
        Start enabled (the robot is switched on while held upright).
    """

    theta_min_deg: float = _field(-30.0, -90.0, 90.0, 'deg')
    theta_max_deg: float = _field(40.0, -90.0, 90.0, 'deg')
    slip_threshold: float = _field(4.0, 0.001, 1000.0, 'm/s^2')
    slip_filter_hz: float = _field(10.0, 0.01, 10000.0, 'Hz')
    slip_persistence: float = _field(0.1, 0.0, 100.0, 's')
    slip_speed_threshold: float = _field(0.4, 0.001, 100.0, 'm/s')
    slip_speed_window: float = _field(0.5, 0.001, 100.0, 's')
    slip_model: str = "full"
    rearm_angle_deg: float = _field(3.0, 0.01, 90.0, 'deg')
    rearm_rate: float = _field(0.3, 0.001, 100.0, 'rad/s')
    rearm_time: float = _field(1.0, 0.0, 100.0, 's')
    rearm_button: int = _field(0, 0, 3, 'index')
    soft_start_time: float = _field(0.3, 0.0, 100.0, 's')
    battery_persistence: float = _field(0.5, 0.0, 100.0, 's')
    start_armed: bool = False


@dc.dataclass
class Params:
    """All parameters of one EduBal configuration."""

    robot: RobotParams = dc.field(default_factory=RobotParams)
    servo: ServoParams = dc.field(default_factory=ServoParams)
    motor: MotorParams = dc.field(default_factory=MotorParams)
    pi_design: PiDesignSpec = dc.field(default_factory=PiDesignSpec)
    sensors: SensorParams = dc.field(default_factory=SensorParams)
    battery: BatteryParams = dc.field(default_factory=BatteryParams)
    firmware: FirmwareParams = dc.field(default_factory=FirmwareParams)
    supervisor: SupervisorParams = dc.field(default_factory=SupervisorParams)

    def validate(self) -> "Params":
        """Check physical plausibility; raise :class:`ParamsError` naming the key."""
        _validate(self)
        return self

    @property
    def back_emf_damping(self) -> float:
        """Back-EMF damping of one motor at its wheel, b = k^2 / R = J / tau [N m s/rad].

        J is the wheel plus reflected rotor inertia the motor was identified
        with (``G_EM = gain / (tau s + 1)`` of a free wheel, paper Eq. 5).
        """
        return (self.robot.wheel_inertia + self.motor.reflected_inertia) / self.motor.tau


def check_field_ranges(obj: object, path: str = "") -> None:
    """Check every ranged field (see ``_field``) of dataclass ``obj`` and of the dataclasses it
    holds (fields, lists); raise :class:`ParamsError` naming the dotted key, its range and unit.

    The one implementation of range checks: parameters, scenario files and their criteria.
    """
    for f in dc.fields(obj):
        key = f"{path}.{f.name}" if path else f.name
        value = getattr(obj, f.name)
        if dc.is_dataclass(value):
            check_field_ranges(value, key)
            continue
        if isinstance(value, list):
            for i, item in enumerate(value):
                if dc.is_dataclass(item):
                    check_field_ranges(item, f"{key}[{i}]")
            continue
        if "range" not in f.metadata or value is None:
            continue
        low, high, lo_open, hi_open = f.metadata["range"]
        unit = f.metadata["unit"]
        if isinstance(value, bool) or not isinstance(value, numbers.Real):
            raise ParamsError(f"{key}: got {value!r}, expected a number")
        if isinstance(value, numbers.Integral) and abs(int(value)) > 10**300:
            raise ParamsError(f"{key}: got a {len(str(abs(int(value))))}-digit number, "
                              f"must be in {_interval(f)}")
        if not math.isfinite(value):
            raise ParamsError(f"{key}: got {value}, expected a finite number")
        if isinstance(low, int) and isinstance(high, int) and value != int(value):
            raise ParamsError(f"{key}: got {value}, expected a whole number in "
                              f"{low} .. {high}")
        below = value <= low if lo_open else value < low
        above = value >= high if hi_open else value > high
        if below or above:
            unit = "" if unit == "1" else f" {unit}"
            raise ParamsError(f"{key}: got {value}, must be in {_interval(f)}{unit}")


def _validate(params: Params) -> None:
    check_field_ranges(params)
    rp = params.robot
    # Rigid-body inertia must satisfy the triangle inequality.
    I = (rp.roll_inertia, rp.pitch_inertia, rp.yaw_inertia)
    for i in range(3):
        if I[i] > I[(i + 1) % 3] + I[(i + 2) % 3] + 1e-15:
            raise ParamsError(
                "robot.Ixx/Iyy/Izz: principal inertias "
                f"{I} violate the triangle inequality; choose physically possible values"
            )
    for key, bound, unit in (("imu_position", 1.0, "m"), ("gyro_bias", 10.0, "rad/s")):
        vec = getattr(params.sensors, key)
        if len(vec) != 3 or not all(isinstance(v, numbers.Real) and math.isfinite(v)
                                    and abs(v) <= bound for v in vec):
            raise ParamsError(f"sensors.{key}: expected 3 numbers in [-{bound:g}, {bound:g}] "
                              f"{unit}, got {vec}")
    b = params.battery
    if b.cutoff_cell_voltage >= b.warning_cell_voltage:
        raise ParamsError("battery.cutoff_cell_voltage: must be below battery.warning_cell_voltage")
    if params.firmware.estimator not in ("complementary", "kalman"):
        raise ParamsError(f"firmware.estimator: got {params.firmware.estimator!r}, "
                          "use 'complementary' or 'kalman'")
    if params.firmware.code not in FIRMWARE_CODES:
        raise ParamsError(f"firmware.code: got {params.firmware.code!r}, use one of "
                          + ", ".join(repr(c) for c in FIRMWARE_CODES))
    sv = params.supervisor
    if not sv.theta_min_deg < rp.equilibrium_tilt_deg < sv.theta_max_deg:
        raise ParamsError("supervisor.theta_min_deg/theta_max_deg: the equilibrium tilt must lie "
                          "inside the angle limits")
    if sv.slip_model not in ("full", "paper"):
        raise ParamsError(f"supervisor.slip_model: got {sv.slip_model!r}, use 'full' or 'paper'")
    if not 0 <= sv.rearm_button < 4:
        raise ParamsError(f"supervisor.rearm_button: got {sv.rearm_button}, use 0..3")
    if rp.wheel_width >= rp.track_width:
        raise ParamsError("robot.wheel_width: must be smaller than robot.track_width")


# --------------------------------------------------------------------------
# YAML in and out.
def _exponent_hint(value: object) -> str:
    """For a string YAML 1.1 left as text although it is a number in exponent form (``1e-8``):
    how to write it so it reads as one."""
    import re

    if isinstance(value, str) and re.fullmatch(r"\s*[-+]?(\d+\.?\d*|\.\d+)[eE][-+]?\d+\s*", value):
        mantissa, _, exponent = value.strip().lower().partition("e")
        fixed = (mantissa if "." in mantissa else mantissa + ".0") + "e" + (
            exponent if exponent[0] in "+-" else "+" + exponent)
        return f" (YAML reads an exponent without a dot and sign as text: write {fixed})"
    return ""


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
        optional = typing.get_origin(hint) is typing.Union and type(None) in typing.get_args(hint)
        base = next(a for a in typing.get_args(hint) if a is not type(None)) if optional else hint
        if dc.is_dataclass(base):
            _check_against_schema(value, base, key_path)
        elif value is None:
            if not optional:
                expected = {bool: "true or false", str: "a string", int: "a whole number"}.get(
                    base, "a list" if typing.get_origin(base) in (list, typing.List) else "a number")
                raise ParamsError(f"{key_path}: missing value, expected {expected}")
        elif base is float:
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ParamsError(f"{key_path}: expected a number, got {value!r}"
                                  + _exponent_hint(value))
            if isinstance(value, int) and abs(value) > 10**300:  # not even a float
                raise ParamsError(f"{key_path}: got a {len(str(abs(value)))}-digit number; "
                                  "that is no plausible value")
        elif base is bool:
            if not isinstance(value, bool):
                raise ParamsError(f"{key_path}: expected true or false, got {value!r}")
        elif base is str:
            if not isinstance(value, str):
                raise ParamsError(f"{key_path}: expected a string, got {value!r}")
        elif base is int:
            if isinstance(value, bool) or not isinstance(value, int):
                raise ParamsError(f"{key_path}: expected a whole number, got {value!r}"
                                  + (f" (write {int(float(value))})" if _exponent_hint(value)
                                     and float(value).is_integer() else ""))
            if not -(2**63) <= value <= 2**63 - 1:  # beyond what the typed loader can hold
                shown = value if abs(value) < 10**30 else f"a {len(str(abs(value)))}-digit number"
                f = fields[key]
                allowed = f"must be in {_interval(f)}" if "range" in f.metadata else \
                    "use at most 2^63 - 1"
                raise ParamsError(f"{key_path}: got {shown}, {allowed}")
        elif typing.get_origin(base) in (list, typing.List):
            (item,) = typing.get_args(base)
            if not isinstance(value, list):
                raise ParamsError(f"{key_path}: expected a list, got {value!r}")
            for i, v in enumerate(value):
                if dc.is_dataclass(item):
                    _check_against_schema(v, item, f"{key_path}[{i}]")
                elif item is str and not isinstance(v, str):
                    raise ParamsError(f"{key_path}[{i}]: expected a string, got {v!r}")
                elif item is float and (isinstance(v, bool) or not isinstance(v, (int, float))
                                        or (isinstance(v, int) and abs(v) > 10**300)):
                    raise ParamsError(f"{key_path}: expected a list of numbers, got {value!r}")


_MAX_YAML_BYTES = 1_000_000


def read_yaml_file(path: typing.Union[str, Path], what: str, fix: str) -> str:
    """Text of a YAML file; :class:`ParamsError` in one line when it is missing or unreadable.

    ``what`` names the file's role ("parameter file"), ``fix`` the remedy for a missing one.
    """
    try:
        p = Path(path)
        if p.exists() and not p.is_file():
            raise ParamsError(f"{path}: not a regular file; give a {what}")
        with open(p, "rb") as f:
            data = f.read(_MAX_YAML_BYTES + 1)
        if len(data) > _MAX_YAML_BYTES:
            raise ParamsError(f"{path}: larger than {_MAX_YAML_BYTES // 1000} kB; a {what} is "
                              "a few lines")
        return data.decode()
    except FileNotFoundError:
        raise ParamsError(f"{path}: no such {what}; {fix}") from None
    except (OSError, UnicodeDecodeError) as err:
        raise ParamsError(f"{path}: cannot read {what} ({err.__class__.__name__})") from None


def _safe_yaml(text: str, source: str) -> object:
    """Parse YAML text; an empty document is an empty mapping."""
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        at = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = getattr(err, "problem", None) or "invalid syntax"
        raise ParamsError(f"{source}: malformed YAML{at}: {problem}") from None
    return {} if data is None else data


def exactly_one(entry: object, key: str) -> tuple[str, object]:
    """(field name, value) of the one field of dataclass ``entry`` that is set: the one-of
    entries of a typed file (a scenario's criteria, disturbances); ParamsError naming ``key``
    otherwise."""
    given = [f.name for f in dc.fields(entry) if getattr(entry, f.name) is not None]
    if len(given) != 1:
        raise ParamsError(f"{key}: give exactly one of {', '.join(f.name for f in dc.fields(entry))}"
                          f", got {', '.join(given) or 'none'}")
    return given[0], getattr(entry, given[0])


def check_name(name: object, source: str, role: str = "it names the report files") -> str:
    """A name (of a spec, a scenario) is a file stem: 1-64 letters, digits, '-', '_' and '.',
    never a path; ParamsError in one line otherwise (``role``: what the name is used for)."""
    import re

    if not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,63}", str(name)) or ".." in str(name):
        raise ParamsError(f"{source}: name: got {name!r}; use 1-64 letters, digits, '-', '_' or "
                          f"'.' ({role})")
    return str(name)


def load_typed(schema: type, data: object, source: str):
    """An instance of dataclass ``schema`` from parsed YAML ``data``: walked against the schema
    (:func:`_check_against_schema`), then loaded by Drake's ``yaml_load_typed`` over the
    defaults; ParamsError in one line, prefixed by ``source``, naming the key."""
    from pydrake.common.yaml import yaml_load_typed

    try:
        _check_against_schema(data, schema, "")
    except ParamsError as err:
        raise ParamsError(f"{source}: {err}") from None
    try:
        return yaml_load_typed(schema=schema, data=yaml.safe_dump(data), defaults=schema())
    except (ValueError, TypeError, OverflowError, RuntimeError) as err:
        first = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
        raise ParamsError(f"{source}: {first}") from None


def params_from_yaml_text(text: str, source: str = "<string>") -> Params:
    """Parse YAML text into validated :class:`Params`.

    Parameters
    ----------
    text : str
        YAML document; an empty document gives the defaults.
    source : str
        Name used in error messages (usually the file name).
    """
    params = load_typed(Params, _safe_yaml(text, source), source)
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
    text = read_yaml_file(path, "parameter file", "check the --params path")
    return params_from_yaml_text(text, source=str(path))


def dump_params(params: Params) -> str:
    """Serialize :class:`Params` to YAML text (all keys, round-trips through :func:`load_params`)."""
    from pydrake.common.yaml import yaml_dump_typed

    return yaml_dump_typed(params)


def copy_params(params: Params, changes: typing.Optional[dict] = None) -> Params:
    """An independent copy (every section copied) with dotted-key changes, not validated.

    ``copy_params(p, {"robot.l": 0.09})``; scenarios and sweeps then modify
    the copy without touching the caller's parameters.
    """
    sections = {f.name: dc.replace(getattr(params, f.name)) for f in dc.fields(params)}
    for dotted, value in (changes or {}).items():
        section, key = dotted.split(".")
        sections[section] = dc.replace(sections[section], **{key: value})
    return Params(**sections)


def replace(params: Params, **changes: float) -> Params:
    """A validated copy with dotted-key changes, e.g. ``replace(p, **{"robot.l": 0.09})``."""
    return copy_params(params, changes).validate()

