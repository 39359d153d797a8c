"""Scenarios of the paper (Sections 3-4), each with pass criteria.

A :class:`Scenario` says how to set the robot up (parameters, controller,
station, commands, duration) and how to judge the run (:class:`Check`).
Criteria compare against something independent where one exists: the
linear model's prediction (paper's A - B K), the non-minimum-phase step
response of the paper's G(s), or a run of the same scenario without the
effect under study.

``paper-fig7``  LQR 4-state from x0 = (-55 deg, 0, 5 deg, 0): recovers with an
                overshoot in phi (paper Fig. 7). No backlash, as in the
                paper's simulation.
``siso-step``   P position loop (Kp = 0.58) around the 3-state LQR, 0.2 m step:
                the undershoot of the non-minimum-phase zero (Sec. 3.1).
``push``        a 0.1 s horizontal push on the body while balancing.
``fall``        a 15 N shove for 0.2 s topples the robot (the LQR recovers from any
                tilt inside the limits): the angle limiter trips, the motors stay
                off (contact model, so the bumpers hit the ground).
``pickup``      contact model lifted by a hand: the slip monitor trips before it
                is set down, and the motors stay off after set-down.
``slippery``    a drive command on a slippery floor (mu = 0.1): the wheels slip and
                the slip monitor trips promptly (contact model).
``uneven``      driving over two 2 mm bumps: no false slip trip, stays up (contact).
``low-battery`` a nearly empty (small) battery: warning, then cut-off.
``backlash``    gearbox backlash while balancing: a sustained limit cycle, absent
                without backlash.
"""

from __future__ import annotations

import dataclasses as dc
import math
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from .closed_loop import SimulationResult, build_closed_loop, simulate
from .controllers import ControllerBase, DesignedController, Lqr
from .params import Params, copy_params
from .station import StationOptions

__all__ = ["Check", "Scenario", "ScenarioRun", "SCENARIOS", "get_scenario", "run_scenario"]


@dataclass
class Check:
    """One pass criterion and its outcome."""

    name: str
    passed: bool
    detail: str

    def __post_init__(self):
        self.passed = bool(self.passed)  # numpy comparisons give numpy booleans


@dataclass
class Scenario:
    """A scenario: setup and pass criteria.

    Attributes
    ----------
    name, description : str
    duration : float
        Default simulated time [s].
    configure : callable(Params) -> None
        Adjusts a copy of the user's parameters for the scenario.
    controller : controller configuration
        Default controller (a user's controller file replaces it).
    station : callable(Params) -> StationOptions
    commands : list of (t, [theta_ref, position_ref, velocity_ref, yaw_rate])
    checks : callable(SimulationResult, Params, DesignedController) -> list of Check
        Checks that compare with a linear model use the ideal loop of the controller that ran.
    """

    name: str
    description: str
    duration: float
    configure: Callable
    controller: ControllerBase
    station: Callable
    checks: Callable
    commands: list = field(default_factory=list)


@dataclass
class ScenarioRun:
    """The outcome of one scenario run."""

    scenario: Scenario
    result: SimulationResult
    checks: list
    params: Params
    controller: DesignedController

    @property
    def passed(self) -> bool:
        """True when every check passed."""
        return all(c.passed for c in self.checks)

    def estimator_errors(self) -> dict[str, float]:
        """RMS errors of the firmware's estimates against the simulated truth.

        Keys: ``tilt_deg`` (body pitch), ``tilt_rate_deg_s`` (pitch rate),
        ``wheel_speed_rad_s`` (mean wheel speed from the encoders). The first
        logged sample precedes the firmware's first update and is left out.
        """
        r = self.result

        def rms(a, b):
            return float(np.sqrt(np.mean((a[1:] - b[1:]) ** 2)))

        wheel_true = 0.5 * (r.get("phi_dot_left") + r.get("phi_dot_right"))
        return {
            "tilt_deg": math.degrees(rms(r.get("theta_hat"), r.get("theta"))),
            "tilt_rate_deg_s": math.degrees(rms(r.get("theta_dot_hat_raw"), r.get("theta_dot"))),
            "wheel_speed_rad_s": rms(r.get("phi_dot_hat"), wheel_true),
        }


def _max_abs(values: np.ndarray, mask: np.ndarray) -> float:
    """max |values[mask]|, or NaN when the run does not reach the window (the check then fails)."""
    return float(np.abs(values[mask]).max()) if np.any(mask) else float("nan")


def _too_short(value: float, what: str) -> str:
    return what if np.isfinite(value) else "the run ends before this window; simulate longer"


def _theta_dev(result: SimulationResult, params: Params) -> np.ndarray:
    return result.get("theta") - params.robot.equilibrium_tilt


def _first(result: SimulationResult, flag: str) -> float | None:
    idx = np.flatnonzero(result.get(flag) > 0.5)
    return float(result.time[idx[0]]) if idx.size else None


def _motors_off_after(result: SimulationResult, t: float) -> bool:
    after = result.time > t + 0.01  # one PI period for the command to reach zero
    voltages = np.abs(result.signals["motor_voltage"][after])
    return bool(after.any() and np.all(voltages == 0.0))


# ---------------------------------------------------------------------------- paper-fig7
FIG7_X0_DEG = (-55.0, 0.0, 5.0, 0.0)


def _linear_prediction(params: Params, controller: DesignedController, x0: np.ndarray,
                       t: np.ndarray, command=None) -> np.ndarray:
    """States of the ideal linear loop of ``controller`` from x0 (paper coordinates)."""
    from .analysis.as_run import ideal_model

    return ideal_model(params, controller).response(x0, t, command)


def _checks_fig7(result: SimulationResult, params: Params, controller) -> list[Check]:
    phi = result.get("phi_left")
    theta = _theta_dev(result, params)
    t = result.time
    x0 = np.radians(FIG7_X0_DEG)
    linear = _linear_prediction(params, controller, x0, t)
    t_peak_lin = t[np.argmax(linear[:, 0])]
    t_peak = t[np.argmax(phi)]
    late = t > 1.5
    # The paper's Fig. 7 shows an overshoot of phi; whether a controller overshoots is its
    # linear model's to say, and where it does the peaks must coincide.
    lin_over = linear[:, 0].max() > math.radians(1.0)
    sim_over = phi.max() > math.radians(1.0)
    return [
        Check("no safety fault", _first(result, "fault_angle") is None and
              _first(result, "fault_slip") is None, "supervisor stayed armed"),
        Check("overshoot in phi as the linear model predicts (paper Fig. 7: it overshoots)",
              lin_over == sim_over,
              f"phi peaks at {math.degrees(phi.max()):+.1f} deg at {t_peak:.2f} s "
              f"(linear model: {math.degrees(linear[:, 0].max()):+.1f} deg at {t_peak_lin:.2f} s)"),
        Check("phi peak timing matches the linear model within 0.5 s",
              not lin_over or abs(t_peak - t_peak_lin) < 0.5,
              f"{t_peak:.2f} s vs {t_peak_lin:.2f} s" if lin_over
              else "no overshoot in the linear model: nothing to time"),
        Check("theta settles within 1 deg after 1.5 s", _max_abs(theta, late) < math.radians(1),
              _too_short(_max_abs(theta, late),
                         f"max |theta| after 1.5 s: {math.degrees(_max_abs(theta, late)):.2f} deg")),
        Check("recovers: |phi(end)| < |phi0| / 2", abs(phi[-1]) < abs(x0[0]) / 2,
              f"phi(end) = {math.degrees(phi[-1]):+.1f} deg"),
    ]


# ---------------------------------------------------------------------------- siso-step
SISO_STEP_M = 0.2
SISO_STEP_TIME = 1.0


def _checks_siso(result: SimulationResult, params: Params, controller: DesignedController):
    t = result.time
    after = t >= SISO_STEP_TIME
    if after.sum() < 2:
        return [Check("the step is applied", False, "the run ends before the step; simulate longer")]
    # Axle position relative to the start: p = r (phi + theta), as the paper's output.
    p = result.get("x") - result.get("x")[0]
    tl = t[t >= SISO_STEP_TIME] - SISO_STEP_TIME
    states = _linear_prediction(params, controller, np.zeros(4), tl, [0.0, SISO_STEP_M, 0.0, 0.0])
    predicted = params.robot.r * (states[:, 0] + states[:, 2])
    undershoot = -np.min(p[after])
    undershoot_lin = -np.min(predicted)
    final = p[-1]
    return [
        Check("no safety fault", _first(result, "fault_angle") is None, "supervisor stayed armed"),
        Check("non-minimum-phase undershoot before moving", undershoot > 0.002,
              f"p dips to {-undershoot * 1e3:.1f} mm (linear model {-undershoot_lin * 1e3:.1f} mm)"),
        Check("undershoot within a factor 2 of the linear model",
              0.5 < undershoot / undershoot_lin < 2.0, f"ratio {undershoot / undershoot_lin:.2f}"),
        Check("reaches the target within 10 %", abs(final - SISO_STEP_M) < 0.1 * SISO_STEP_M,
              f"p(end) = {final * 1e3:.1f} mm for a {SISO_STEP_M * 1e3:.0f} mm step"),
    ]


# ---------------------------------------------------------------------------- push
PUSH_FORCE_N = 4.0
PUSH_TIME, PUSH_LENGTH = 1.0, 0.1


def _push(t: float, _X_WB=None, _V_WB=None):
    force = PUSH_FORCE_N if PUSH_TIME <= t < PUSH_TIME + PUSH_LENGTH else 0.0
    return np.zeros(3), np.array([force, 0.0, 0.0]), np.array([0.0, 0.0, 0.12])


def _checks_push(result: SimulationResult, params: Params, _c):
    theta = _theta_dev(result, params)
    t = result.time
    during = (t > PUSH_TIME) & (t < PUSH_TIME + 1.0)
    late = t > PUSH_TIME + 2.0
    tilt, rest = _max_abs(theta, during), _max_abs(theta, late)
    return [
        Check("the push tilts the robot", tilt > math.radians(1.0),
              _too_short(tilt, f"max |theta| {math.degrees(tilt):.1f} deg")),
        Check("no safety fault", _first(result, "fault_angle") is None, "supervisor stayed armed"),
        Check("back within 1.5 deg 2 s after the push", rest < math.radians(1.5),
              _too_short(rest, f"max |theta| after {PUSH_TIME + 2:.0f} s: {math.degrees(rest):.2f} deg")),
    ]


# ---------------------------------------------------------------------------- fall
SHOVE_FORCE_N, SHOVE_TIME, SHOVE_LENGTH = 15.0, 0.5, 0.2


def _shove(t: float, _X_WB=None, _V_WB=None):
    force = SHOVE_FORCE_N if SHOVE_TIME <= t < SHOVE_TIME + SHOVE_LENGTH else 0.0
    return np.zeros(3), np.array([force, 0.0, 0.0]), np.array([0.0, 0.0, 0.15])


def _checks_fall(result: SimulationResult, params: Params, _c):
    t_trip = _first(result, "fault_angle")
    theta = _theta_dev(result, params)
    lo, hi = (math.radians(params.supervisor.theta_min_deg), math.radians(params.supervisor.theta_max_deg))
    estimate = result.get("theta_hat")
    crossed = np.flatnonzero((estimate <= lo) | (estimate >= hi))
    t_cross = float(result.time[crossed[0]]) if crossed.size else None
    return [
        Check("the angle limiter trips", t_trip is not None,
              f"trip at {t_trip:.3f} s" if t_trip is not None else "never tripped"),
        Check("trips within 10 ms of the estimate leaving the range",
              t_trip is not None and t_cross is not None and abs(t_trip - t_cross) <= 0.01,
              f"estimate left ({params.supervisor.theta_min_deg:.0f}, "
              f"{params.supervisor.theta_max_deg:.0f}) deg at {t_cross} s"),
        Check("motors stay off after the trip", t_trip is not None and _motors_off_after(result, t_trip),
              "all motor voltages are 0 after the trip"),
        Check("the robot is down", abs(theta[-1]) > math.radians(60),
              f"theta(end) = {math.degrees(theta[-1]):.0f} deg from upright"),
    ]


# ---------------------------------------------------------------------------- pickup
PICKUP_GRAB, PICKUP_LIFTED, PICKUP_SETDOWN, PICKUP_RELEASE = 1.0, 1.5, 3.0, 3.5
PICKUP_HEIGHT = 0.15


class _Hand:
    """A hand that grabs the body, lifts it, holds it, and puts it back down (impedance control)."""

    def __init__(self, params: Params):
        self._m = params.robot.m + 2 * params.robot.wheel_mass
        self._g = params.robot.g
        self._r = params.robot.r
        self._com = np.array(params.robot.com_in_body)
        tilt = params.robot.equilibrium_tilt
        self._axis_up = np.array([math.sin(tilt), 0.0, math.cos(tilt)])

    def target_height(self, t: float) -> float:
        if t < PICKUP_GRAB or t >= PICKUP_RELEASE:
            return 0.0
        if t < PICKUP_LIFTED:
            return PICKUP_HEIGHT * (t - PICKUP_GRAB) / (PICKUP_LIFTED - PICKUP_GRAB)
        if t < PICKUP_SETDOWN:
            return PICKUP_HEIGHT
        return PICKUP_HEIGHT * max(0.0, 1 - (t - PICKUP_SETDOWN) / (PICKUP_RELEASE - PICKUP_SETDOWN - 0.1))

    def __call__(self, t: float, X_WB, V_WB):
        if not PICKUP_GRAB <= t < PICKUP_RELEASE:
            return np.zeros(3), np.zeros(3), self._com
        p = X_WB.translation()
        v = V_WB.translational()
        w = V_WB.rotational()
        z_target = self._r + self.target_height(t)
        force = np.array([-20.0 * v[0], -20.0 * v[1],
                          self._m * self._g + 400.0 * (z_target - p[2]) - 40.0 * v[2]])
        # Hold the body axis at the equilibrium tilt (a rotational spring-damper).
        axis = X_WB.rotation().matrix()[:, 2]
        torque = 2.0 * np.cross(axis, self._axis_up) - 0.1 * w
        return torque, force, np.zeros(3)


def _checks_pickup(result: SimulationResult, params: Params, _c):
    t_trip = _first(result, "fault_slip")
    height = result.get("axle_height")
    lifted = float(np.max(height) - params.robot.r)
    lift_start = result.time[np.flatnonzero(height > params.robot.r + 0.005)]
    t_lift = float(lift_start[0]) if lift_start.size else None
    return [
        Check("the robot is lifted", lifted > 0.1, f"axle raised by {lifted * 1e3:.0f} mm"),
        Check("the slip monitor trips before set-down",
              t_trip is not None and PICKUP_GRAB < t_trip < PICKUP_SETDOWN,
              f"trip at {t_trip:.3f} s" if t_trip is not None else "never tripped"),
        Check("detected within 0.2 s of leaving the ground",
              t_trip is not None and t_lift is not None and t_trip - t_lift < 0.2,
              f"left the ground at {t_lift} s"),
        Check("motors stay off after the trip, through set-down (no auto re-arm)",
              t_trip is not None and _motors_off_after(result, t_trip),
              "all motor voltages are 0 after the trip"),
    ]


# ---------------------------------------------------------------------------- slippery
SLIPPERY_MU, DRIVE_TIME, DRIVE_SPEED = 0.1, 1.0, 1.0


def _true_slip_speed(result: SimulationResult, params: Params) -> np.ndarray:
    """Axle speed minus the rolling speed r (phi_dot + theta_dot) (heading direction)."""
    v = result.get("x_dot") * np.cos(result.get("yaw")) + result.get("y_dot") * np.sin(result.get("yaw"))
    rolling = params.robot.r * (0.5 * (result.get("phi_dot_left") + result.get("phi_dot_right"))
                                + result.get("theta_dot"))
    return v - rolling


def _checks_slippery(result: SimulationResult, params: Params, _c):
    slip = np.abs(_true_slip_speed(result, params))
    t_trip = _first(result, "fault_slip")
    slipping = np.flatnonzero(slip > 0.1)
    t_slip = float(result.time[slipping[0]]) if slipping.size else None
    return [
        Check("the wheels really slip", float(slip.max()) > 0.2,
              f"max true slip speed {slip.max():.2f} m/s"),
        Check("the slip monitor trips within 0.3 s of the slip",
              t_trip is not None and t_slip is not None and t_trip - t_slip < 0.3,
              f"slip above 0.1 m/s at {t_slip} s, trip at {t_trip} s"),
        Check("motors stay off after the trip", t_trip is not None and _motors_off_after(result, t_trip),
              "all motor voltages are 0 after the trip"),
    ]


# ---------------------------------------------------------------------------- uneven
BUMPS = [(0.3, 0.002, 0.2), (0.8, 0.002, 0.2)]  # (x, height, length) [m]
UNEVEN_SPEED = 0.3


def _checks_uneven(result: SimulationResult, params: Params, controller: DesignedController):
    theta = _theta_dev(result, params)
    # Reference: the same drive on a flat floor.
    reference = _simulate(SCENARIOS["uneven"], params, controller, float(result.time[-1]), None,
                          bumps=[])
    n = min(len(reference.time), len(result.time))
    extra = float(np.abs(theta[:n] - _theta_dev(reference, params)[:n]).max())
    travelled = float(result.get("x")[-1] - result.get("x")[0])
    climbed = float(result.get("axle_height").max() - params.robot.r)
    end = BUMPS[-1][0] + BUMPS[-1][2] / 2
    return [
        Check("drives over both bumps", travelled > end + 0.1 and climbed > 0.75 * BUMPS[0][1],
              f"travelled {travelled:.2f} m, axle raised by up to {climbed * 1e3:.1f} mm"),
        Check("no safety fault", all(_first(result, f) is None for f in ("fault_angle", "fault_slip")),
              "supervisor stayed armed"),
        Check("the bumps tilt it less than 3 deg beyond the flat-floor drive",
              extra < math.radians(3),
              f"max tilt difference {math.degrees(extra):.1f} deg "
              f"(max |theta| {math.degrees(np.abs(theta).max()):.1f} deg)"),
    ]


# ---------------------------------------------------------------------------- low-battery
def _configure_low_battery(p: Params) -> None:
    # A 10 mAh battery at 5 % charge: discharges within the run (documented).
    p.battery.capacity_ah = 0.01
    p.battery.initial_soc = 0.05


def _checks_low_battery(result: SimulationResult, params: Params, _c):
    t_warn = _first(result, "battery_warning")
    t_trip = _first(result, "fault_battery")
    cells = result.signals["battery_cell_voltage"]
    before = (result.time < t_trip - params.supervisor.battery_persistence) if t_trip is not None else None
    return [
        Check("warning before the cut-off", t_warn is not None and (t_trip is None or t_warn < t_trip),
              f"warning at {t_warn} s, cut-off at {t_trip} s"),
        Check("the cut-off trips", t_trip is not None, f"min cell {cells.min():.3f} V"),
        Check("trips only after a cell stays below the cut-off",
              t_trip is not None and bool(np.all(
                  cells[before].min(axis=1) > params.battery.cutoff_cell_voltage - 0.05)),
              f"persistence {params.supervisor.battery_persistence} s"),
        Check("motors stay off after the cut-off", t_trip is not None and _motors_off_after(result, t_trip),
              "all motor voltages are 0 after the trip"),
    ]


# ---------------------------------------------------------------------------- backlash
#: The balancing motion itself stays below this frequency; a limit cycle lies above it [Hz].
LIMIT_CYCLE_BAND_HZ = 5.0


def limit_cycle(result: SimulationResult, t_from: float) -> tuple[float, float]:
    """(RMS amplitude [rad/s], dominant frequency [Hz]) of the wheel-speed oscillation after
    ``t_from``: the content above :data:`LIMIT_CYCLE_BAND_HZ`, so that the slow balancing
    motion (a recovery, a drift) does not count as oscillation."""
    keep = result.time >= t_from
    if keep.sum() < 16:
        return float("nan"), float("nan")
    v = result.get("phi_dot_left")[keep]
    v = v - np.mean(v)
    dt = float(np.mean(np.diff(result.time)))
    freqs = np.fft.rfftfreq(len(v), dt)
    band = np.fft.rfft(v)
    band[freqs < LIMIT_CYCLE_BAND_HZ] = 0.0
    oscillation = np.fft.irfft(band, len(v))
    spectrum = np.abs(np.fft.rfft(v * np.hanning(len(v))))
    spectrum[freqs < LIMIT_CYCLE_BAND_HZ] = 0.0
    return float(np.sqrt(np.mean(oscillation**2))), float(freqs[np.argmax(spectrum)])


def _checks_backlash(result: SimulationResult, params: Params, controller: DesignedController):
    # Reference: the same run without backlash.
    ref_params = copy_params(params)
    ref_params.motor.backlash_deg = 0.0
    reference = _simulate(SCENARIOS["backlash"], ref_params, controller, result.time[-1], None)
    amp, freq = limit_cycle(result, 2.0)
    amp0, _ = limit_cycle(reference, 2.0)
    return [
        Check("no safety fault", _first(result, "fault_angle") is None, "supervisor stayed armed"),
        Check("sustained oscillation of the wheel speed", amp > 0.2,
              _too_short(amp, f"RMS {amp:.2f} rad/s at {freq:.1f} Hz")),
        Check("caused by backlash: 5x the run without it", amp > 5 * amp0,
              f"RMS {amp:.2f} vs {amp0:.3f} rad/s without backlash"),
        Check("no runaway: stays within 0.3 m of its start",
              float(np.abs(result.get("x") - result.get("x")[0]).max()) < 0.3,
              f"max distance {float(np.abs(result.get('x') - result.get('x')[0]).max()):.2f} m"),
    ]


# ---------------------------------------------------------------------------- registry
def _armed(p: Params) -> None:
    p.supervisor.start_armed = True


def _chain(*fns):
    def configure(p: Params) -> None:
        for fn in fns:
            fn(p)
    return configure


def _no_backlash(p: Params) -> None:
    p.motor.backlash_deg = 0.0


def _backlash_1deg(p: Params) -> None:
    p.motor.backlash_deg = max(p.motor.backlash_deg, 1.0)


SCENARIOS: dict[str, Scenario] = {s.name: s for s in [
    Scenario("paper-fig7", "LQR 4-state recovers from x0 = (-55 deg, 0, 5 deg, 0) (paper Fig. 7)",
             12.0, _chain(_armed, _no_backlash), Lqr(type="lqr4"),
             lambda p: StationOptions(plant="rolling",
                                      initial_theta=p.robot.equilibrium_tilt + math.radians(FIG7_X0_DEG[2]),
                                      initial_phi=math.radians(FIG7_X0_DEG[0])),
             _checks_fig7),
    Scenario("siso-step", "P position loop (Kp = 0.58) on the 3-state LQR: 0.2 m step (Sec. 3.1)",
             10.0, _armed, Lqr(type="lqr3_siso"),
             lambda p: StationOptions(plant="rolling"), _checks_siso,
             commands=[(0.0, [0, 0, 0, 0]), (SISO_STEP_TIME, [0, SISO_STEP_M, 0, 0])]),
    Scenario("push", "a 4 N push for 0.1 s at 12 cm while balancing (LQR 4-state)",
             5.0, _armed, Lqr(type="lqr4"),
             lambda p: StationOptions(plant="rolling", disturbance=_push), _checks_push),
    Scenario("fall", "a 15 N shove topples the robot: the angle limiter trips, motors stay off",
             2.5, _armed, Lqr(type="lqr4"),
             lambda p: StationOptions(plant="contact", disturbance=_shove), _checks_fall),
    Scenario("pickup", "lifted by a hand while balancing: the slip monitor trips (contact model)",
             5.0, _armed, Lqr(type="lqr4"),
             lambda p: StationOptions(plant="contact", disturbance=_Hand(p)), _checks_pickup),
    Scenario("slippery", "a 1 m/s drive command on a slippery floor (mu 0.1): the slip monitor trips",
             3.0, _armed, Lqr(type="lqr4"),
             lambda p: StationOptions(plant="contact", friction=SLIPPERY_MU), _checks_slippery,
             commands=[(0.0, [0, 0, 0, 0]), (DRIVE_TIME, [0, 0, DRIVE_SPEED, 0])]),
    Scenario("uneven", "driving at 0.3 m/s over two 2 mm bumps (contact model)",
             5.5, _armed, Lqr(type="lqr4"),
             lambda p: StationOptions(plant="contact", bumps=list(BUMPS)), _checks_uneven,
             commands=[(0.0, [0, 0, 0, 0]), (0.5, [0, 0, UNEVEN_SPEED, 0])]),
    Scenario("low-battery", "a nearly empty battery: warning, then cut-off",
             8.0, _chain(_armed, _configure_low_battery), Lqr(type="lqr4"),
             lambda p: StationOptions(plant="rolling"), _checks_low_battery),
    Scenario("backlash", "1 deg gearbox backlash while balancing: a limit cycle",
             6.0, _chain(_armed, _backlash_1deg), Lqr(type="lqr4"),
             lambda p: StationOptions(plant="rolling"), _checks_backlash),
]}


def get_scenario(name: str) -> Scenario:
    """The scenario called ``name``; ValueError listing the valid names otherwise."""
    try:
        return SCENARIOS[name]
    except KeyError:
        raise ValueError(f"scenario: unknown {name!r}; choose one of {', '.join(SCENARIOS)}") from None


def _simulate(scenario: Scenario, params: Params, controller: DesignedController, duration: float,
              meshcat, firmware_params: Params | None = None,
              **station_changes) -> SimulationResult:
    """Simulate ``scenario``; ``station_changes`` override its station options (references)."""
    options = dc.replace(scenario.station(params), meshcat=meshcat, **station_changes)
    # Fused where it can be (the same numbers as the modular diagrams, several times faster).
    loop = build_closed_loop(params, controller, options, scenario.commands, fused=True,
                             firmware_params=firmware_params)
    return simulate(loop, duration, meshcat=meshcat)


def run_scenario(name: str, params: Params | None = None, controller=None,
                 duration: float | None = None, meshcat=None,
                 firmware_params: Params | None = None) -> ScenarioRun:
    """Run a scenario and judge it.

    Parameters
    ----------
    name : str
        A key of :data:`SCENARIOS`.
    params : Params, optional
        Base parameters (the scenario adjusts a copy).
    controller : controller configuration, DesignedController or python-control system, optional
        Replaces the scenario's controller (any type; the checks that compare
        with a linear model use this controller's ideal loop).
    duration : float, optional
        Simulated time [s] (default: the scenario's).
    meshcat : Meshcat, optional
        Record the run for an HTML export.
    firmware_params : Params, optional
        The robot the firmware (and a controller configuration) was built for, when it runs
        on another robot ``params`` (Monte Carlo); the scenario adjusts a copy of both.
    """
    scenario = get_scenario(name)
    params = copy_params(params or Params())
    scenario.configure(params)
    params.validate()
    if firmware_params is not None:
        firmware_params = copy_params(firmware_params)
        scenario.configure(firmware_params)
        firmware_params.validate()
    from .controllers import design_controller

    designed = design_controller(controller or scenario.controller, firmware_params or params)
    result = _simulate(scenario, params, designed, duration or scenario.duration, meshcat,
                       firmware_params)
    return ScenarioRun(scenario, result, scenario.checks(result, params, designed), params, designed)
