"""The pass criteria a scenario file may name: a small vocabulary, each judged on a logged run.

A scenario's ``criteria:`` is a list; each entry names exactly one criterion with its
numbers (SI units, angles in degrees, times in seconds from the start of the run)::

    criteria:
      - no_trip: {}
      - tilt_reaches: {deg: 1.0, after: 1.0, before: 2.0}
      - settles: {within_deg: 1.5, by: 3.0}
      - trips: {fault: slip, within: 0.3, of: slip}
      - motors_off_after_trip: {}
      - final_position: {target: 0.2, tolerance: 0.02}

"tilt" is the body's pitch from its upright equilibrium (the true state, not the estimate).
Each criterion gives one or more :class:`Check` (a name, pass/fail and what was measured).
Criteria that compare with a model use something independent of the run: the ideal linear
loop of the controller that ran (``matches_linear_model``, ``nonminimum_phase_undershoot``)
or a second simulation of the same scenario without the effect under study
(``limit_cycle``: without backlash; ``tilt_beside_flat_floor``: without the bumps).

Note: no ``from __future__ import annotations``; Drake's YAML loader reads the field types.
"""

import dataclasses as dc
import math
import typing

import numpy as np

from .params import ParamsError, exactly_one, ranged_field

__all__ = ["Check", "Criterion", "CRITERIA", "FAULTS", "EVENTS", "limit_cycle",
           "LIMIT_CYCLE_BAND_HZ", "first_time", "true_slip_speed",
           # the vocabulary (CRITERIA's classes)
           "NoTrip", "Trips", "MotorsOffAfterTrip", "MaxTilt", "Settles", "TiltReaches",
           "FinalTilt", "FinalPosition", "FinalWheelAngle", "StaysWithin", "Travels",
           "AxleRises", "WheelsSlip", "WarnsBeforeCutoff", "CutoffOnlyAfterPersistence",
           "MatchesLinearModel", "NonminimumPhaseUndershoot", "LimitCycle",
           "TiltBesideFlatFloor"]

#: Supervisor faults by their short name (``status`` signals ``fault_<name>``).
FAULTS = ("angle", "slip", "battery", "sensor")
#: Events a trip can be timed against: when the tilt estimate leaves the supervisor's limits,
#: when the axle leaves the ground (5 mm), when the wheels slip (0.1 m/s), when the run starts.
EVENTS = ("estimate_outside_limits", "liftoff", "slip", "start")


@dc.dataclass
class Check:
    """One pass criterion and its outcome."""

    name: str
    passed: bool
    detail: str

    def __post_init__(self):
        self.passed = bool(self.passed)  # numpy comparisons give numpy booleans


# ------------------------------------------------------------------------------ helpers
def _tilt(run) -> np.ndarray:
    return run.result.get("theta") - run.params.robot.equilibrium_tilt


def _window(run, after: float, before: typing.Optional[float]) -> np.ndarray:
    t = run.result.time
    return (t >= after) & (t <= (math.inf if before is None else before))


def _max_abs(values: np.ndarray, mask: np.ndarray) -> float:
    """max |values[mask]|, or NaN when the run does not reach the window (the check fails)."""
    return float(np.abs(values[mask]).max()) if np.any(mask) else float("nan")


def _measured(value: float, text: str) -> str:
    return text if np.isfinite(value) else "the run ends before this window; simulate longer"


def _span(after: float, before: typing.Optional[float]) -> str:
    if before is None:
        return f"after {after:g} s" if after > 0 else "during the run"
    return f"between {after:g} and {before:g} s"


def first_time(run, flag: str) -> typing.Optional[float]:
    """First log time at which the status flag ``flag`` is set, None if never."""
    idx = np.flatnonzero(run.result.get(flag) > 0.5)
    return float(run.result.time[idx[0]]) if idx.size else None


def _first_trip(run, fault: str) -> typing.Optional[float]:
    names = FAULTS if fault == "any" else (fault,)
    times = [t for t in (first_time(run, f"fault_{n}") for n in names) if t is not None]
    return min(times) if times else None


def _motors_off_after(run, t: float) -> bool:
    after = run.result.time > t + 0.01  # one PI period for the command to reach zero
    voltages = np.abs(run.result.signals["motor_voltage"][after])
    return bool(after.any() and np.all(voltages == 0.0))


def true_slip_speed(run) -> np.ndarray:
    """Axle speed minus the rolling speed r (phi_dot + theta_dot), along the heading [m/s]."""
    r = run.result
    v = r.get("x_dot") * np.cos(r.get("yaw")) + r.get("y_dot") * np.sin(r.get("yaw"))
    rolling = run.params.robot.r * (0.5 * (r.get("phi_dot_left") + r.get("phi_dot_right"))
                                    + r.get("theta_dot"))
    return v - rolling


def _event_time(run, event: str) -> typing.Optional[float]:
    r, p = run.result, run.params
    if event == "start":
        return float(r.time[0])
    if event == "estimate_outside_limits":
        lo = math.radians(p.supervisor.theta_min_deg)
        hi = math.radians(p.supervisor.theta_max_deg)
        estimate = r.get("theta_hat")
        idx = np.flatnonzero((estimate <= lo) | (estimate >= hi))
    elif event == "liftoff":
        idx = np.flatnonzero(r.get("axle_height") > p.robot.r + 0.005)
    else:  # slip
        idx = np.flatnonzero(np.abs(true_slip_speed(run)) > 0.1)
    return float(r.time[idx[0]]) if idx.size else None


def _check_choice(value: str, choices: tuple, key: str) -> None:
    if value not in choices:
        raise ParamsError(f"{key}: got {value!r}, use one of {', '.join(choices)}")


def _check_window(after: float, before: typing.Optional[float], key: str) -> None:
    if before is not None and before <= after:
        raise ParamsError(f"{key}.before: must be after 'after' ({after} s), got {before}")


# ------------------------------------------------------------------------------ criteria
class _Criterion:
    """What every criterion has: ``check`` (its consistency with the scenario, when the file
    loads; ParamsError naming ``key``) and ``evaluate(run)`` (its checks on a run)."""

    def check(self, key: str, scenario) -> None:
        """Nothing to check against the scenario (criteria that need more override it)."""

    def evaluate(self, run) -> list:
        raise NotImplementedError


@dc.dataclass
class NoTrip(_Criterion):
    """The supervisor never trips on any of ``faults``."""

    faults: typing.List[str] = dc.field(default_factory=lambda: list(FAULTS))

    def check(self, key: str, scenario) -> None:
        if not self.faults:
            raise ParamsError(f"{key}.faults: empty (it would pass whatever happens); give some "
                              f"of {', '.join(FAULTS)} or leave it out for all")
        for i, f in enumerate(self.faults):
            _check_choice(f, FAULTS, f"{key}.faults[{i}]")

    def evaluate(self, run) -> list:
        tripped = {f: first_time(run, f"fault_{f}") for f in self.faults}
        tripped = {f: t for f, t in tripped.items() if t is not None}
        name = ("no safety fault" if set(self.faults) >= set(FAULTS)
                else f"no {' or '.join(self.faults)} fault")
        return [Check(name, not tripped,
                      "supervisor stayed armed" if not tripped else
                      ", ".join(f"{f} fault at {t:.3f} s" for f, t in tripped.items()))]


@dc.dataclass
class Trips(_Criterion):
    """The supervisor trips on ``fault`` (``any``: any fault) between ``after`` and ``before``,
    and, with ``within``, at most ``within`` seconds from the event ``of`` (before or after)."""

    fault: str = "angle"
    after: float = ranged_field(0.0, 0.0, 3600.0, "s")
    before: typing.Optional[float] = ranged_field(None, 0.0, 3600.0, "s")
    within: typing.Optional[float] = ranged_field(None, 0.0, 3600.0, "s")
    of: typing.Optional[str] = None

    def check(self, key: str, scenario) -> None:
        _check_choice(self.fault, (*FAULTS, "any"), f"{key}.fault")
        _check_window(self.after, self.before, key)
        if (self.within is None) != (self.of is None):
            raise ParamsError(f"{key}: give 'within' and 'of' together (the event the trip is "
                              f"timed against: one of {', '.join(EVENTS)})")
        if self.of is not None:
            _check_choice(self.of, EVENTS, f"{key}.of")

    def evaluate(self, run) -> list:
        t_trip = _first_trip(run, self.fault)
        what = "a fault" if self.fault == "any" else f"the {self.fault} fault"
        tripped = t_trip is not None and self.after <= t_trip <= (
            math.inf if self.before is None else self.before)
        checks = [Check(f"the supervisor trips on {what} {_span(self.after, self.before)}",
                        tripped, f"trip at {t_trip:.3f} s" if t_trip is not None
                        else "never tripped")]
        if self.of is not None:
            t_event = _event_time(run, self.of)
            apart = None if t_trip is None or t_event is None else abs(t_trip - t_event)
            checks.append(Check(
                f"trips within {self.within:g} s of {self.of.replace('_', ' ')}",
                apart is not None and apart <= self.within,
                f"{self.of.replace('_', ' ')} at {t_event} s, trip at {t_trip} s"))
        return checks


@dc.dataclass
class MotorsOffAfterTrip(_Criterion):
    """After the first trip (of ``fault``; ``any``), every motor voltage stays 0 to the end
    (no automatic re-arm)."""

    fault: str = "any"

    def check(self, key: str, scenario) -> None:
        _check_choice(self.fault, (*FAULTS, "any"), f"{key}.fault")

    def evaluate(self, run) -> list:
        t_trip = _first_trip(run, self.fault)
        return [Check("motors stay off after the trip",
                      t_trip is not None and _motors_off_after(run, t_trip),
                      "all motor voltages are 0 after the trip" if t_trip is not None
                      else "never tripped")]


@dc.dataclass
class _TiltWindow(_Criterion):
    """A bound ``deg`` on the largest |tilt| between ``after`` and ``before``."""

    deg: float = ranged_field(1.0, 0.0, 180.0, "deg")
    after: float = ranged_field(0.0, 0.0, 3600.0, "s")
    before: typing.Optional[float] = ranged_field(None, 0.0, 3600.0, "s")

    def check(self, key: str, scenario) -> None:
        _check_window(self.after, self.before, key)

    def largest(self, run) -> float:
        """max |tilt| in the window [rad] (NaN when the run does not reach it)."""
        return _max_abs(_tilt(run), _window(run, self.after, self.before))


@dc.dataclass
class MaxTilt(_TiltWindow):
    """|tilt| stays at most ``deg`` between ``after`` and ``before``."""

    deg: float = ranged_field(10.0, 0.0, 180.0, "deg")

    def evaluate(self, run) -> list:
        tilt = self.largest(run)
        return [Check(f"|tilt| at most {self.deg:g} deg {_span(self.after, self.before)}",
                      tilt <= math.radians(self.deg),
                      _measured(tilt, f"max |tilt| {math.degrees(tilt):.2f} deg"))]


@dc.dataclass
class Settles(_Criterion):
    """From ``by`` on, |tilt| stays within ``within_deg`` to the end of the run."""

    within_deg: float = ranged_field(1.0, 0.0, 180.0, "deg")
    by: float = ranged_field(1.0, 0.0, 3600.0, "s")

    def evaluate(self, run) -> list:
        tilt = _max_abs(_tilt(run), _window(run, self.by, None))
        return [Check(f"tilt settles within {self.within_deg:g} deg by {self.by:g} s",
                      tilt <= math.radians(self.within_deg),
                      _measured(tilt, f"max |tilt| after {self.by:g} s: "
                                      f"{math.degrees(tilt):.2f} deg"))]


@dc.dataclass
class TiltReaches(_TiltWindow):
    """|tilt| reaches at least ``deg`` between ``after`` and ``before`` (the disturbance
    really acts)."""

    def evaluate(self, run) -> list:
        tilt = self.largest(run)
        return [Check(f"|tilt| reaches {self.deg:g} deg {_span(self.after, self.before)}",
                      tilt >= math.radians(self.deg),
                      _measured(tilt, f"max |tilt| {math.degrees(tilt):.1f} deg"))]


@dc.dataclass
class FinalTilt(_Criterion):
    """|tilt| at the end of the run at least ``min_deg`` (fallen) and/or at most ``max_deg``."""

    min_deg: typing.Optional[float] = ranged_field(None, 0.0, 180.0, "deg")
    max_deg: typing.Optional[float] = ranged_field(None, 0.0, 180.0, "deg")

    def check(self, key: str, scenario) -> None:
        if self.min_deg is None and self.max_deg is None:
            raise ParamsError(f"{key}: give min_deg, max_deg or both")
        if self.min_deg is not None and self.max_deg is not None and self.min_deg > self.max_deg:
            raise ParamsError(f"{key}: min_deg {self.min_deg} above max_deg {self.max_deg} "
                              "can never pass")

    def evaluate(self, run) -> list:
        tilt = math.degrees(abs(float(_tilt(run)[-1])))
        lo = -math.inf if self.min_deg is None else self.min_deg
        hi = math.inf if self.max_deg is None else self.max_deg
        bounds = " and ".join(b for b in (f"at least {self.min_deg:g} deg"
                                          if self.min_deg is not None else "",
                                          f"at most {self.max_deg:g} deg"
                                          if self.max_deg is not None else "") if b)
        return [Check(f"final |tilt| {bounds}", lo <= tilt <= hi,
                      f"tilt(end) = {tilt:.1f} deg from upright")]


@dc.dataclass
class FinalPosition(_Criterion):
    """The axle ends within ``tolerance`` of ``target`` metres from where it started
    (world x)."""

    target: float = ranged_field(0.0, -1e4, 1e4, "m")
    tolerance: float = ranged_field(0.05, 0.0, 1e4, "m", lo_open=True)

    def evaluate(self, run) -> list:
        x = run.result.get("x")
        final = float(x[-1] - x[0])
        return [Check(f"ends within {self.tolerance * 1e3:.0f} mm of {self.target:g} m",
                      abs(final - self.target) <= self.tolerance,
                      f"p(end) = {final * 1e3:.1f} mm from the start")]


@dc.dataclass
class FinalWheelAngle(_Criterion):
    """|wheel angle| (phi, relative to the body) at the end at most ``max_deg``."""

    max_deg: float = ranged_field(10.0, 0.0, 1e5, "deg")

    def evaluate(self, run) -> list:
        phi = math.degrees(float(run.result.get("phi_left")[-1]))
        return [Check(f"final |phi| at most {self.max_deg:g} deg", abs(phi) <= self.max_deg,
                      f"phi(end) = {phi:+.1f} deg")]


@dc.dataclass
class StaysWithin(_Criterion):
    """The axle stays within ``distance`` of its start the whole run (no runaway)."""

    distance: float = ranged_field(0.3, 0.0, 1e4, "m", lo_open=True)

    def evaluate(self, run) -> list:
        x = run.result.get("x")
        far = float(np.abs(x - x[0]).max())
        return [Check(f"stays within {self.distance:g} m of its start", far <= self.distance,
                      f"max distance {far:.2f} m")]


@dc.dataclass
class Travels(_Criterion):
    """The axle ends at least ``at_least`` metres ahead of its start."""

    at_least: float = ranged_field(0.1, -1e4, 1e4, "m")

    def evaluate(self, run) -> list:
        x = run.result.get("x")
        travelled = float(x[-1] - x[0])
        return [Check(f"travels at least {self.at_least:g} m", travelled >= self.at_least,
                      f"travelled {travelled:.2f} m")]


@dc.dataclass
class AxleRises(_Criterion):
    """The axle rises at least ``at_least`` metres above its resting height at some time."""

    at_least: float = ranged_field(0.001, 0.0, 10.0, "m", lo_open=True)

    def evaluate(self, run) -> list:
        rise = float(run.result.get("axle_height").max() - run.params.robot.r)
        return [Check(f"the axle rises by at least {self.at_least * 1e3:g} mm",
                      rise >= self.at_least, f"axle raised by up to {rise * 1e3:.1f} mm")]


@dc.dataclass
class WheelsSlip(_Criterion):
    """The true slip speed (axle speed minus rolling speed) reaches ``at_least`` m/s."""

    at_least: float = ranged_field(0.2, 0.0, 100.0, "m/s", lo_open=True)

    def evaluate(self, run) -> list:
        slip = float(np.abs(true_slip_speed(run)).max())
        return [Check("the wheels really slip", slip >= self.at_least,
                      f"max true slip speed {slip:.2f} m/s")]


@dc.dataclass
class WarnsBeforeCutoff(_Criterion):
    """The battery warning comes, and before the battery cut-off if that trips."""

    def evaluate(self, run) -> list:
        t_warn, t_trip = first_time(run, "battery_warning"), first_time(run, "fault_battery")
        return [Check("warning before the cut-off",
                      t_warn is not None and (t_trip is None or t_warn < t_trip),
                      f"warning at {t_warn} s, cut-off at {t_trip} s")]


@dc.dataclass
class CutoffOnlyAfterPersistence(_Criterion):
    """The battery cut-off trips, and only after a cell stayed below the cut-off voltage for
    the supervisor's persistence time (no cell that low before, 50 mV of slack)."""

    def evaluate(self, run) -> list:
        p = run.params
        t_trip = first_time(run, "fault_battery")
        cells = run.result.signals["battery_cell_voltage"]
        if t_trip is None:
            return [Check("the cut-off trips only after a cell stays below it", False,
                          f"never tripped (min cell {cells.min():.3f} V)")]
        before = run.result.time < t_trip - p.supervisor.battery_persistence
        ok = bool(np.all(cells[before].min(axis=1) > p.battery.cutoff_cell_voltage - 0.05))
        return [Check("the cut-off trips only after a cell stays below it", ok,
                      f"trip at {t_trip:.2f} s, persistence {p.supervisor.battery_persistence} s")]


@dc.dataclass
class MatchesLinearModel(_Criterion):
    """The wheel angle phi overshoots (by more than ``overshoot_deg``) exactly when the ideal
    linear loop of the controller that ran does from the same initial state, and where it does
    the peaks come within ``peak_time_tolerance`` seconds (paper Fig. 7)."""

    overshoot_deg: float = ranged_field(1.0, 0.0, 180.0, "deg")
    peak_time_tolerance: float = ranged_field(0.5, 0.0, 3600.0, "s", lo_open=True)

    def check(self, key: str, scenario) -> None:
        if any(any(v != 0 for v in c.vector()) for c in scenario.commands):
            raise ParamsError(f"{key}: compares a run without commands with the linear model; "
                              "remove the scenario's commands")

    def evaluate(self, run) -> list:
        from .analysis.models.as_run import ideal_model

        phi, t = run.result.get("phi_left"), run.result.time
        x0 = np.array([math.radians(run.scenario.initial.wheel_angle_deg), 0.0,
                       math.radians(run.scenario.initial.tilt_deg), 0.0])
        linear = ideal_model(run.params, run.controller).response(x0, t)
        threshold = math.radians(self.overshoot_deg)
        lin_over, sim_over = linear[:, 0].max() > threshold, phi.max() > threshold
        t_lin, t_sim = t[np.argmax(linear[:, 0])], t[np.argmax(phi)]
        return [
            Check("overshoot in phi as the linear model predicts", lin_over == sim_over,
                  f"phi peaks at {math.degrees(phi.max()):+.1f} deg at {t_sim:.2f} s (linear "
                  f"model: {math.degrees(linear[:, 0].max()):+.1f} deg at {t_lin:.2f} s)"),
            Check(f"phi peak timing matches the linear model within {self.peak_time_tolerance:g} s",
                  not lin_over or abs(t_sim - t_lin) <= self.peak_time_tolerance,
                  f"{t_sim:.2f} s vs {t_lin:.2f} s" if lin_over
                  else "no overshoot in the linear model: nothing to time"),
        ]


@dc.dataclass
class NonminimumPhaseUndershoot(_Criterion):
    """After the scenario's position step, the axle first moves against the step by at least
    ``at_least`` metres (the non-minimum-phase zero, paper Sec. 3.1), within a factor
    [``ratio_min``, ``ratio_max``] of the ideal linear loop's undershoot for the same step."""

    at_least: float = ranged_field(0.002, 0.0, 10.0, "m", lo_open=True)
    ratio_min: float = ranged_field(0.5, 0.0, 1.0, "1", lo_open=True)
    ratio_max: float = ranged_field(2.0, 1.0, 100.0, "1")

    def check(self, key: str, scenario) -> None:
        step = _position_step(scenario)
        if step is None:
            raise ParamsError(f"{key}: needs a position step in the scenario's commands (an "
                              "entry after 0 s whose position differs from the one before)")
        if any(any(v != 0 for v in c.vector()) for c in scenario.commands if c.at < step[0]):
            raise ParamsError(f"{key}: the step must start from rest: make the commands before "
                              f"{step[0]:g} s zero")

    def evaluate(self, run) -> list:
        from .analysis.models.as_run import ideal_model

        at, command = _position_step(run.scenario)
        t = run.result.time
        after = t >= at
        if after.sum() < 2:
            return [Check("the step is applied", False,
                          "the run ends before the step; simulate longer")]
        step = command[1]  # from a zero command (checked when the file loads)
        x = run.result.get("x")
        p = x - x[np.argmax(after)]  # from where the axle was at the step
        states = ideal_model(run.params, run.controller).response(np.zeros(4), t[after] - at,
                                                                   command)
        predicted = run.params.robot.r * (states[:, 0] + states[:, 2])
        sign = math.copysign(1.0, step)
        undershoot = -sign * float(np.min(sign * p[after]))
        undershoot_lin = -sign * float(np.min(sign * predicted))
        ratio = undershoot / undershoot_lin if undershoot_lin > 0 else math.nan
        return [
            Check("non-minimum-phase undershoot before moving", undershoot >= self.at_least,
                  f"p moves {-sign * undershoot * 1e3:+.1f} mm against the step first (linear "
                  f"model {-sign * undershoot_lin * 1e3:+.1f} mm)"),
            Check(f"undershoot within [{self.ratio_min:g}, {self.ratio_max:g}] x the linear model",
                  self.ratio_min <= ratio <= self.ratio_max, f"ratio {ratio:.2f}"),
        ]


def _position_step(scenario):
    """(time, command vector) of the first command after 0 s that changes the position."""
    previous = 0.0
    for c in sorted(scenario.commands, key=lambda c: c.at):
        if c.at > 0 and c.position != previous:
            return c.at, c.vector()
        previous = c.position
    return None


#: The balancing motion itself stays below this frequency; a limit cycle lies above it [Hz].
LIMIT_CYCLE_BAND_HZ = 5.0


def limit_cycle(result, t_from: float) -> tuple[float, float]:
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


@dc.dataclass
class LimitCycle(_Criterion):
    """After ``after``, the wheel speed oscillates above 5 Hz with an RMS of at least
    ``at_least`` rad/s, ``times_without_backlash`` times the same run without backlash."""

    after: float = ranged_field(2.0, 0.0, 3600.0, "s")
    at_least: float = ranged_field(0.2, 0.0, 1e3, "rad/s", lo_open=True)
    times_without_backlash: float = ranged_field(5.0, 1.0, 1e6, "1")

    def evaluate(self, run) -> list:
        amp, freq = limit_cycle(run.result, self.after)
        amp0, _ = limit_cycle(run.reference(params={"motor.backlash_deg": 0.0}), self.after)
        return [
            Check("sustained oscillation of the wheel speed", amp >= self.at_least,
                  _measured(amp, f"RMS {amp:.2f} rad/s at {freq:.1f} Hz")),
            Check(f"caused by backlash: {self.times_without_backlash:g}x the run without it",
                  amp >= self.times_without_backlash * amp0,
                  f"RMS {amp:.2f} vs {amp0:.3f} rad/s without backlash"),
        ]


@dc.dataclass
class TiltBesideFlatFloor(_Criterion):
    """The ground's bumps tilt the robot at most ``max_extra_deg`` beyond the same run on a
    flat floor."""

    max_extra_deg: float = ranged_field(3.0, 0.0, 180.0, "deg")

    def check(self, key: str, scenario) -> None:
        if not scenario.ground.bumps:
            raise ParamsError(f"{key}: compares with a flat floor; give ground.bumps")

    def evaluate(self, run) -> list:
        reference = run.reference(flat_floor=True)
        n = min(len(reference.time), len(run.result.time))
        flat = reference.get("theta") - run.params.robot.equilibrium_tilt
        extra = float(np.abs(_tilt(run)[:n] - flat[:n]).max())
        return [Check(f"the bumps tilt it less than {self.max_extra_deg:g} deg beyond the "
                      "flat-floor drive", extra <= math.radians(self.max_extra_deg),
                      f"max tilt difference {math.degrees(extra):.1f} deg (max |tilt| "
                      f"{math.degrees(np.abs(_tilt(run)).max()):.1f} deg)")]


#: The vocabulary: the key a scenario file uses -> its criterion class.
CRITERIA = {
    "no_trip": NoTrip, "trips": Trips, "motors_off_after_trip": MotorsOffAfterTrip,
    "max_tilt": MaxTilt, "settles": Settles, "tilt_reaches": TiltReaches,
    "final_tilt": FinalTilt, "final_position": FinalPosition,
    "final_wheel_angle": FinalWheelAngle, "stays_within": StaysWithin, "travels": Travels,
    "axle_rises": AxleRises, "wheels_slip": WheelsSlip,
    "warns_before_cutoff": WarnsBeforeCutoff,
    "cutoff_only_after_persistence": CutoffOnlyAfterPersistence,
    "matches_linear_model": MatchesLinearModel,
    "nonminimum_phase_undershoot": NonminimumPhaseUndershoot,
    "limit_cycle": LimitCycle, "tilt_beside_flat_floor": TiltBesideFlatFloor,
}


@dc.dataclass
class Criterion:
    """One entry of a scenario's ``criteria:``: exactly one of its keys (see :data:`CRITERIA`)."""

    no_trip: typing.Optional[NoTrip] = None
    trips: typing.Optional[Trips] = None
    motors_off_after_trip: typing.Optional[MotorsOffAfterTrip] = None
    max_tilt: typing.Optional[MaxTilt] = None
    settles: typing.Optional[Settles] = None
    tilt_reaches: typing.Optional[TiltReaches] = None
    final_tilt: typing.Optional[FinalTilt] = None
    final_position: typing.Optional[FinalPosition] = None
    final_wheel_angle: typing.Optional[FinalWheelAngle] = None
    stays_within: typing.Optional[StaysWithin] = None
    travels: typing.Optional[Travels] = None
    axle_rises: typing.Optional[AxleRises] = None
    wheels_slip: typing.Optional[WheelsSlip] = None
    warns_before_cutoff: typing.Optional[WarnsBeforeCutoff] = None
    cutoff_only_after_persistence: typing.Optional[CutoffOnlyAfterPersistence] = None
    matches_linear_model: typing.Optional[MatchesLinearModel] = None
    nonminimum_phase_undershoot: typing.Optional[NonminimumPhaseUndershoot] = None
    limit_cycle: typing.Optional[LimitCycle] = None
    tilt_beside_flat_floor: typing.Optional[TiltBesideFlatFloor] = None

    def chosen(self, key: str):
        """(key, criterion) of the one criterion this entry names (ParamsError naming ``key``
        otherwise)."""
        return exactly_one(self, key)
