"""Scenarios: how to set the robot up, what happens to it, and how to judge the run.

A scenario is a YAML file loaded typed (Drake's ``yaml_load_typed``, every number checked
against its range before anything runs)::

    name: lifted-on-a-slippery-floor
    description: pushed, lifted and set down on a slippery, bumpy floor
    duration: 5.0                      # [s]
    plant: contact                     # or rolling (planar, no slip: no ground, no lifting)
    armed: true                        # the supervisor starts armed
    controller: {type: lqr4}           # optional; a user's controller replaces it
    params: {motor.backlash_deg: 1.0}  # optional: parameter changes (dotted keys)
    initial: {tilt_deg: 5.0, wheel_angle_deg: -55.0}   # from the upright equilibrium
    ground: {friction: 0.9, bumps: [{x: 0.3, height: 0.002, length: 0.2}]}  # contact plant
    disturbances:
      - push: {start: 1.0, duration: 0.1, force: [4.0, 0, 0], height: 0.12}
      - hand_lift: {grab: 1.0, lifted: 1.5, set_down: 3.0, release: 3.5, height: 0.15}
    sensor_faults:
      - {sensor: gyro, kind: bias, value: 0.05, channel: y, start: 1.0, end: 2.0}
    commands:                          # piecewise constant from each "at" [s]
      - {at: 1.0, position: 0.2}       # also tilt_deg, velocity [m/s], yaw_rate_deg_s
    criteria:                          # the vocabulary of edubal_drake.criteria
      - trips: {fault: slip, after: 1.0, before: 3.0}
      - motors_off_after_trip: {}

The paper's scenarios (Sections 3-4) are such files, shipped in the package
(``edubal_drake/data/scenarios``) and named by :data:`SCENARIOS`:

``paper-fig7``  LQR 4-state from x0 = (-55 deg, 0, 5 deg, 0): recovers with an
                overshoot in phi (paper Fig. 7). No backlash, as in the paper's simulation.
``siso-step``   P position loop (Kp = 0.58) around the 3-state LQR, 0.2 m step:
                the undershoot of the non-minimum-phase zero (Sec. 3.1).
``push``        a 0.1 s horizontal push on the body while balancing.
``fall``        a 15 N shove for 0.2 s topples the robot: the angle limiter trips, the motors
                stay off (contact model, so the bumpers hit the ground).
``pickup``      lifted by a hand: the slip monitor trips before it is set down, and the motors
                stay off after set-down (contact model).
``slippery``    a drive command on a slippery floor (mu = 0.1): the wheels slip and the slip
                monitor trips promptly (contact model).
``uneven``      driving over two 2 mm bumps: no false slip trip, stays up (contact).
``low-battery`` a nearly empty (small) battery: warning, then cut-off.
``backlash``    gearbox backlash while balancing: a sustained limit cycle, absent
                without backlash.
``gyro-dropout`` the gyro stops answering while balancing: the sensor check trips, motors off.

Wherever a scenario is named (``edubal simulate --scenario``, ``montecarlo``, a spec's
``requirements.scenarios``) a scenario file (``*.yaml``) can be given instead.

Note: no ``from __future__ import annotations``; Drake's YAML loader reads the field types.
"""

import dataclasses as dc
import math
import typing
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from .criteria import (  # noqa: F401 (Check and limit_cycle are part of this module's API)
    CRITERIA,
    Check,
    Criterion,
    limit_cycle,
)
from .disturbances import Disturbance, HandLift, disturbance_callable
from .params import (
    Params,
    ParamsError,
    check_field_ranges,
    check_name,
    copy_params,
    parameter_range,
    ranged_field,
)
from .shipped import SCENARIO_DIR  # (where the built-in scenario files are)
from .systems.sensor_faults import SensorFault, fault_port

__all__ = ["Check", "Scenario", "ScenarioRun", "SCENARIOS", "get_scenario", "run_scenario",
           "load_scenario", "scenario_from_yaml_text", "Initial", "Ground", "Bump",
           "CommandStep", "limit_cycle", "SCENARIO_DIR"]

#: The built-in scenarios, in the order of the paper.
BUILT_IN = ("paper-fig7", "siso-step", "push", "fall", "pickup", "slippery", "uneven",
            "low-battery", "backlash", "gyro-dropout")
PLANTS = ("rolling", "contact")


@dc.dataclass
class Initial:
    """The initial state, from the upright equilibrium at rest.

    Attributes
    ----------
    tilt_deg : float
        Body tilt from the equilibrium tilt [deg].
    wheel_angle_deg : float
        Wheel angle relative to the body [deg] (the paper's phi).
    """

    tilt_deg: float = ranged_field(0.0, -80.0, 80.0, "deg")
    wheel_angle_deg: float = ranged_field(0.0, -3600.0, 3600.0, "deg")


@dc.dataclass
class Bump:
    """A box across the floor (contact plant): its centre ``x`` [m], ``height`` [m], ``length``
    along x [m]."""

    x: float = ranged_field(0.5, -1000.0, 1000.0, "m")
    height: float = ranged_field(0.002, 0.0, 0.05, "m", lo_open=True)
    length: float = ranged_field(0.2, 0.0, 100.0, "m", lo_open=True)


@dc.dataclass
class Ground:
    """The floor of the contact plant: Coulomb ``friction`` wheel/ground and ``bumps``."""

    friction: float = ranged_field(0.9, 0.01, 3.0, "1")
    bumps: typing.List[Bump] = dc.field(default_factory=list)


@dc.dataclass
class CommandStep:
    """The firmware's command from ``at`` [s] on (until the next step).

    Attributes
    ----------
    at : float [s]
    tilt_deg : float
        Tilt reference [deg].
    position : float
        Position reference [m].
    velocity : float
        Velocity reference [m/s] (the firmware integrates it into the position target).
    yaw_rate_deg_s : float
        Yaw-rate reference [deg/s].
    """

    at: float = ranged_field(0.0, 0.0, 3600.0, "s")
    tilt_deg: float = ranged_field(0.0, -30.0, 30.0, "deg")
    position: float = ranged_field(0.0, -1e4, 1e4, "m")
    velocity: float = ranged_field(0.0, -10.0, 10.0, "m/s")
    yaw_rate_deg_s: float = ranged_field(0.0, -1440.0, 1440.0, "deg/s")

    def vector(self) -> list:
        """The firmware's command vector (theta_ref [rad], position_ref [m], velocity_ref [m/s],
        yaw_rate [rad/s]) (:data:`edubal_drake.ports.COMMAND_NAMES`)."""
        return [math.radians(self.tilt_deg), self.position, self.velocity,
                math.radians(self.yaw_rate_deg_s)]


@dc.dataclass
class Scenario:
    """A scenario file, loaded typed (see the module docstring for the keys).

    ``controller`` holds a controller configuration (None: the paper's 4-state LQR); it is read
    by the controller union, not by the typed loader.
    """

    name: str = ""
    description: str = ""
    duration: float = ranged_field(5.0, 0.0, 3600.0, "s", lo_open=True)
    plant: str = "rolling"
    armed: bool = True
    params: typing.Dict[str, float] = dc.field(default_factory=dict)
    initial: Initial = dc.field(default_factory=Initial)
    ground: Ground = dc.field(default_factory=Ground)
    disturbances: typing.List[Disturbance] = dc.field(default_factory=list)
    sensor_faults: typing.List[SensorFault] = dc.field(default_factory=list)
    commands: typing.List[CommandStep] = dc.field(default_factory=list)
    criteria: typing.List[Criterion] = dc.field(default_factory=list)
    controller: typing.Any = None

    # -------------------------------------------------------------- setting the robot up
    def configure(self, params: Params) -> None:
        """Apply the scenario's parameter changes and arming (``armed``: the supervisor starts
        armed; otherwise it waits for the button) to ``params`` (in place)."""
        for key, value in self.params.items():
            section, name = key.split(".")
            setattr(getattr(params, section), name, _typed_value(params, key, value))
        params.supervisor.start_armed = self.armed

    def configured(self, params: Params) -> Params:
        """A validated copy of ``params`` with the scenario's changes (ParamsError naming
        ``params.<key>`` when a change makes the robot invalid)."""
        p = copy_params(params)
        self.configure(p)
        try:
            p.validate()
            fault_port(self.sensor_faults, p.battery.cells)  # channels of this robot's battery
        except ParamsError as err:
            raise ParamsError(f"scenario {self.name}: {err}") from None
        return p

    def default_controller(self):
        """The scenario's controller configuration (the paper's 4-state LQR when it names
        none)."""
        from .controllers import Lqr

        return self.controller if self.controller is not None else Lqr(type="lqr4")

    def station(self, params: Params):
        """The station options of this scenario for the (configured) robot ``params``."""
        from .station import StationOptions

        tilt = self.initial.tilt_deg
        return StationOptions(
            plant=self.plant, friction=self.ground.friction,
            bumps=[(b.x, b.height, b.length) for b in self.ground.bumps],
            disturbance=disturbance_callable(self.disturbances, params),
            initial_theta=params.robot.equilibrium_tilt + math.radians(tilt) if tilt else None,
            initial_phi=math.radians(self.initial.wheel_angle_deg))

    def command_schedule(self) -> list:
        """[(t [s], command vector)] for :func:`~edubal_drake.closed_loop.build_closed_loop`."""
        return [(c.at, c.vector()) for c in sorted(self.commands, key=lambda c: c.at)]

    def evaluate(self, run: "ScenarioRun") -> list:
        """Every criterion's checks on ``run``."""
        checks = []
        for i, entry in enumerate(self.criteria):
            checks += entry.chosen(f"criteria[{i}]")[1].evaluate(run)
        return checks

    # -------------------------------------------------------------- checking the file
    def validate(self, source: str, ground_keys: typing.Iterable[str] = ()) -> "Scenario":
        """Check the whole file before anything runs; ParamsError in one line naming the key.

        ``ground_keys``: the keys the file gave under ``ground`` (a friction the rolling plant
        would ignore is an error, not silently dropped).
        """
        try:
            self.name = check_name(self.name, "scenario", "it names the scenario")
            if self.plant not in PLANTS:
                raise ParamsError(f"plant: got {self.plant!r}, use one of {', '.join(PLANTS)}")
            check_field_ranges(self)
            for key, value in self.params.items():
                _typed_value(Params(), key, value)
            for i, d in enumerate(self.disturbances):
                chosen = d.chosen(f"disturbances[{i}]")
                if self.plant == "rolling" and isinstance(chosen, HandLift):
                    raise ParamsError(f"disturbances[{i}]: a hand lifts the robot off the "
                                      "ground; use plant: contact")
            if self.plant == "rolling" and set(ground_keys):
                raise ParamsError(f"ground.{sorted(ground_keys)[0]}: the rolling plant rolls "
                                  "without slip on a flat floor; use plant: contact")
            most_cells = int(parameter_range("battery.cells")[1])
            fault_port(self.sensor_faults, most_cells)
            times = sorted(c.at for c in self.commands)
            if any(b == a for a, b in zip(times, times[1:])):
                raise ParamsError("commands: two entries at the same time; give each 'at' once")
            if not self.criteria:
                raise ParamsError("criteria: give at least one (a run with no criteria passes "
                                  f"whatever happens); the vocabulary: {', '.join(CRITERIA)}")
            for i, entry in enumerate(self.criteria):
                key, criterion = entry.chosen(f"criteria[{i}]")
                criterion.check(f"criteria[{i}].{key}", self)
        except ParamsError as err:
            raise ParamsError(f"{source}: {err}") from None
        return self


def _typed_value(params: Params, key: str, value: float):
    """``value`` for the dotted parameter ``key`` in that field's type (ParamsError naming
    ``params.<key>``): numbers only, whole numbers for integer fields."""
    section, _, name = key.partition(".")
    fields = {f.name: f for f in dc.fields(params)}
    if section not in fields or not name:
        raise ParamsError(f"params.{key}: unknown; use a dotted key such as motor.backlash_deg")
    values = getattr(params, section)
    if name not in {f.name for f in dc.fields(values)}:
        raise ParamsError(f"params.{key}: unknown key of {section}")
    current = getattr(values, name)
    if isinstance(current, bool) or (current is not None and
                                     not isinstance(current, (int, float))):
        raise ParamsError(f"params.{key}: only numbers can be changed by a scenario")
    if isinstance(current, int):
        if value != int(value):
            raise ParamsError(f"params.{key}: got {value}, expected a whole number")
        return int(value)
    return float(value)


# ------------------------------------------------------------------------------ loading
def scenario_from_yaml_text(text: str, source: str = "<string>",
                            base_dir: typing.Optional[Path] = None,
                            default_name: typing.Optional[str] = None) -> Scenario:
    """Parse a scenario file's text into a validated :class:`Scenario` (ParamsError naming the
    key). ``base_dir``: where a controller file's relative paths start (default: cwd);
    ``default_name``: the name when the text gives none."""
    from .controllers import controller_from_data
    from .params import _safe_yaml, load_typed

    data = _safe_yaml(text, source)
    if not isinstance(data, dict):
        raise ParamsError(f"{source}: expected a mapping of keys (name, duration, criteria, ...)")
    data = dict(data)
    if "name" not in data and default_name is not None:
        data["name"] = default_name
    controller = data.pop("controller", None)
    try:
        if isinstance(data.get("params"), dict):
            for key, value in data["params"].items():
                if not isinstance(key, str):
                    raise ParamsError(f"params: {key!r} is no dotted parameter key (such as "
                                      "motor.backlash_deg)")
                if isinstance(value, bool) or not isinstance(value, (int, float)) \
                        or abs(value) > 1e300 or not math.isfinite(value):
                    raise ParamsError(f"params.{key}: expected a finite number, got {value!r}")
        elif data.get("params") is not None:
            raise ParamsError("params: expected a mapping of dotted keys to numbers")
    except ParamsError as err:
        raise ParamsError(f"{source}: {err}") from None
    scenario = load_typed(Scenario, data, source)
    if controller is not None:
        try:
            scenario.controller = controller_from_data(controller, "controller",
                                                       base_dir or Path.cwd())
        except ParamsError as err:
            raise ParamsError(f"{source}: {err}") from None
    ground = data.get("ground") if isinstance(data.get("ground"), dict) else {}
    return scenario.validate(source, ground_keys=ground.keys())


def load_scenario(path: typing.Union[str, Path]) -> Scenario:
    """Load and validate a scenario file; its ``name`` defaults to the file's stem."""
    from .params import read_yaml_file

    text = read_yaml_file(path, "scenario file", "check the scenario path")
    return scenario_from_yaml_text(text, str(path), Path(path).resolve().parent,
                                   default_name=Path(path).stem)


def is_scenario_file(name: str) -> bool:
    """True when ``name`` names a scenario file rather than a built-in scenario."""
    return str(name).endswith((".yaml", ".yml")) or "/" in str(name)


class _BuiltInScenarios(Mapping):
    """The built-in scenarios by name, each file loaded on first use."""

    def __init__(self):
        self._loaded: dict = {}

    def __getitem__(self, name: str) -> Scenario:
        if name not in BUILT_IN:
            raise KeyError(name)
        if name not in self._loaded:
            self._loaded[name] = load_scenario(SCENARIO_DIR / f"{name}.yaml")
        return self._loaded[name]

    def __iter__(self):
        return iter(BUILT_IN)

    def __len__(self) -> int:
        return len(BUILT_IN)


#: The built-in scenarios: name -> :class:`Scenario` (files in :data:`SCENARIO_DIR`).
SCENARIOS: Mapping = _BuiltInScenarios()


def get_scenario(name: typing.Union[str, Path, Scenario],
                 base_dir: typing.Optional[Path] = None) -> Scenario:
    """The scenario ``name``: a built-in name, a scenario file (``*.yaml``, relative to
    ``base_dir`` when given) or a :class:`Scenario` (returned as it is). ParamsError (a
    ValueError) listing the valid names otherwise."""
    if isinstance(name, Scenario):
        return name
    if isinstance(name, Path) or is_scenario_file(str(name)):
        path = Path(name)
        return load_scenario(path if base_dir is None or path.is_absolute() else base_dir / path)
    if name in SCENARIOS:
        return SCENARIOS[name]
    raise ParamsError(f"unknown scenario {name!r}; choose one of {', '.join(SCENARIOS)} or "
                      "give a scenario file (.yaml)")


# ------------------------------------------------------------------------------ running
@dc.dataclass
class ScenarioRun:
    """The outcome of one scenario run."""

    scenario: Scenario
    result: object
    checks: list
    params: Params
    controller: object
    firmware_params: typing.Optional[Params] = None

    @property
    def passed(self) -> bool:
        """True when every check passed."""
        return all(c.passed for c in self.checks)

    def reference(self, params: typing.Optional[dict] = None, flat_floor: bool = False):
        """The same run (robot, controller, duration) with dotted parameter changes
        ``params`` and/or without the ground's bumps: what criteria compare with."""
        robot = copy_params(self.params, params or {})
        robot.validate()
        changes = {"bumps": []} if flat_floor else {}
        return _simulate(self.scenario, robot, self.controller, float(self.result.time[-1]), None,
                         self.firmware_params, **changes)

    def estimator_errors(self) -> dict:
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


def _simulate(scenario: Scenario, params: Params, controller, duration: float, meshcat,
              firmware_params: typing.Optional[Params] = None, **station_changes):
    """Simulate ``scenario``; ``station_changes`` override its station options (references)."""
    from .closed_loop import build_closed_loop, simulate

    options = dc.replace(scenario.station(params), meshcat=meshcat, **station_changes)
    # Fused where it can be (the same numbers as the modular diagrams, several times faster).
    loop = build_closed_loop(params, controller, options, scenario.command_schedule(),
                             fused=True, firmware_params=firmware_params,
                             sensor_faults=scenario.sensor_faults)
    return simulate(loop, duration, meshcat=meshcat)


def run_scenario(name: typing.Union[str, Path, Scenario], params: typing.Optional[Params] = None,
                 controller=None, duration: typing.Optional[float] = None, meshcat=None,
                 firmware_params: typing.Optional[Params] = None) -> ScenarioRun:
    """Run a scenario and judge it.

    Parameters
    ----------
    name : str, Path or Scenario
        A built-in name (:data:`SCENARIOS`), a scenario file or a loaded scenario.
    params : Params, optional
        Base parameters (the scenario changes a copy).
    controller : controller configuration, DesignedController or python-control system, optional
        Replaces the scenario's controller (any type; the criteria that compare
        with a linear model use this controller's ideal loop).
    duration : float, optional
        Simulated time [s] (default: the scenario's).
    meshcat : Meshcat, optional
        Record the run for an HTML export.
    firmware_params : Params, optional
        The robot the firmware (and a controller configuration) was built for, when it runs
        on another robot ``params`` (Monte Carlo); the scenario changes a copy of both.
    """
    from .controllers import design_controller

    scenario = get_scenario(name)
    params = scenario.configured(params or Params())
    if firmware_params is not None:
        firmware_params = scenario.configured(firmware_params)
    designed = design_controller(controller or scenario.default_controller(),
                                 firmware_params or params)
    result = _simulate(scenario, params, designed, duration or scenario.duration, meshcat,
                       firmware_params)
    run = ScenarioRun(scenario, result, [], params, designed, firmware_params)
    run.checks = scenario.evaluate(run)
    return run
