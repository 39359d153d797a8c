"""The spec of ``edubal verify``: its typed schema, loading, and every check of its values
before any work (ParamsError naming the key); the format is described in
:mod:`edubal_drake.verify`.

No ``from __future__ import annotations`` here: Drake's YAML loader reads the
spec dataclasses' field types at run time.
"""

import dataclasses as dc
import math
import typing
from pathlib import Path

import yaml

from ..params import Params, ParamsError, check_name

__all__ = ["Spec", "Requirements", "UncertainSpec", "MonteCarloSpec", "RoaSpec",
           "ScenarioProbabilitySpec", "MarginRequirement", "MARGIN_KEYS", "MODELS",
           "DEFAULT_SPEC", "BASE_KEYS", "load_spec", "load_base", "margin_requirements",
           "spec_params", "spec_uncertainty"]


@dc.dataclass
class UncertainSpec:
    key: str = ""
    low: float = 0.0
    high: float = 0.0
    distribution: str = "uniform"
    std: typing.Optional[float] = None


@dc.dataclass
class MonteCarloSpec:
    samples: int = 10000
    seed: int = 0
    as_run_samples: int = 200


@dc.dataclass
class RoaSpec:
    saturation: bool = True
    samples: int = 100
    rays: int = 8
    seed: int = 0
    #: Sobol samples of the volume measure (0: not measured; 128 take about 2-4 s).
    volume_samples: int = 128
    #: Pointwise evaluations and trajectories of the falsification search.
    falsification_budget: int = 1500
    falsification_trajectories: int = 20


@dc.dataclass
class ScenarioProbabilitySpec:
    scenario: str = "push"
    min: float = 0.99
    samples: int = 400
    seed: int = 0
    duration: typing.Optional[float] = None


@dc.dataclass
class RobustMarginSpec:
    """``requirements.robust_stability_margin``: the certified robust stability margin."""

    #: The box scaled by ``min`` about its centre must be proved stable (1: the box itself).
    min: float = 1.0
    #: ideal, as_run or both.
    model: str = "both"
    #: Effort per model: wall time [s], sub-boxes, and the bounds' relative gap to stop at.
    seconds: float = 30.0
    max_boxes: int = 20000
    tolerance: float = 0.05


@dc.dataclass
class WorstCaseDiskSpec:
    """``requirements.worst_case_disk_margin``: the worst disk margin over the uncertainty box,
    passing when its certified lower bound reaches ``min``."""

    #: The least disk margin (skew ``requirements.disk_skew``) every robot of the box must have.
    min: float = 0.3
    #: The loop-breaking point of the ideal model: plant_input or sensor:NAME.
    at: str = "plant_input"
    #: The model: ideal (the as-run loop's parameter dependence is not yet bounded).
    model: str = "ideal"
    #: The box scaled by ``scale`` about its centre (1: the box itself).
    scale: float = 1.0
    #: Effort: wall time [s], sub-boxes, and the bounds' relative gap to stop at.
    seconds: float = 30.0
    max_boxes: int = 20000
    tolerance: float = 0.05


@dc.dataclass
class Requirements:
    disk_skew: float = 0.0
    gain_margin_upper_db: typing.Optional[float] = None
    gain_margin_lower_db: typing.Optional[float] = None
    phase_margin_deg: typing.Optional[float] = None
    delay_margin_samples: typing.Optional[float] = None
    disk_margin: typing.Optional[float] = None
    multiloop_disk_margin: typing.Optional[float] = None
    stable_over_box: bool = False
    stable_over_box_model: str = "both"
    min_stability_probability: typing.Optional[float] = None
    min_certified_tilt_deg: typing.Optional[float] = None
    scenarios: typing.List[str] = dc.field(default_factory=list)
    scenario_success_probability: typing.Optional[ScenarioProbabilitySpec] = None
    robust_stability_margin: typing.Optional[RobustMarginSpec] = None
    worst_case_disk_margin: typing.Optional[WorstCaseDiskSpec] = None


@dc.dataclass
class Spec:
    """A verification specification (see the module docstring).

    ``controller`` (any type of :mod:`edubal_drake.controllers`) is an
    attribute set by :func:`load_spec`, not a field: the controller union is
    loaded by its own typed loader.
    """

    name: str = "controller"
    #: Which firmware code verify judges (``params.firmware.code``): "python", "c" (the C
    #: firmware in float32, as a robot runs it) or "c-double"; empty: the params' own.
    firmware: str = ""
    params: typing.Dict[str, typing.Dict[str, typing.Any]] = dc.field(default_factory=dict)
    uncertainty: typing.List[UncertainSpec] = dc.field(default_factory=list)
    monte_carlo: MonteCarloSpec = dc.field(default_factory=MonteCarloSpec)
    roa: RoaSpec = dc.field(default_factory=RoaSpec)
    requirements: Requirements = dc.field(default_factory=Requirements)


#: The spec ``make verify`` uses without a SPEC: the paper's full-state controller.
DEFAULT_SPEC = """
name: paper-lqr4
controller: {type: lqr4, rate_hz: 200, delay_samples: 1, design: dlqr}
uncertainty:
  - {key: robot.l, low: 0.075, high: 0.095}
  - {key: robot.m, low: 0.85, high: 1.05}
  - {key: servo.t_em, low: 0.085, high: 0.115}
  - {key: servo.K, low: 0.9, high: 1.1}
monte_carlo: {samples: 20000, seed: 0}
requirements:
  gain_margin_upper_db: 6
  gain_margin_lower_db: 3
  phase_margin_deg: 30
  delay_margin_samples: 1
  disk_margin: 0.3
  multiloop_disk_margin: 0.1
  stable_over_box: true
  min_stability_probability: 0.999
  min_certified_tilt_deg: 10
  scenarios: [paper-fig7]
"""


#: Margin requirement keys: (check name, unit, LoopMargins value getter).
MARGIN_KEYS = {
    "gain_margin_upper_db": ("upper gain margin", " dB", lambda m, period: m.gain_margin_upper_db),
    "gain_margin_lower_db": ("lower gain margin (gain reduction tolerated)", " dB",
                             lambda m, period: -m.gain_margin_lower_db),
    "phase_margin_deg": ("phase margin", " deg", lambda m, period: m.phase_margin_deg),
    "delay_margin_samples": ("delay margin", " controller samples",
                             lambda m, period: m.delay_margin_s / period),
    "disk_margin": ("disk margin", "", lambda m, period: m.disk_margin),
}
MODELS = ("as_run", "ideal")
POINTS = {"as_run": ("plant input", "controller output", "sensor phi", "sensor phi_dot",
                      "sensor theta", "sensor theta_dot"),
           "ideal": ("plant input", "controller output", "sensor phi", "sensor phi_dot",
                     "sensor theta", "sensor theta_dot")}


@dc.dataclass
class MarginRequirement:
    """A margin requirement: ``key`` >= ``minimum`` at ``points`` (None: all) of ``models``."""

    key: str
    minimum: float
    points: typing.Optional[typing.List[str]]
    models: typing.Tuple[str, ...]


def _point_name(text: str) -> str:
    """``plant_input`` / ``sensor:theta`` / ``sensor theta`` -> the model's point name."""
    name = str(text).strip().lower().replace(":", " ")
    for spaced in ("plant input", "controller output"):
        if name == spaced.replace(" ", "_"):
            return spaced
    if name.startswith("sensor_"):
        name = "sensor " + name[len("sensor_"):]
    return " ".join(name.split())


def _margin_requirement(key: str, value) -> MarginRequirement:
    where = f"requirements.{key}"
    if isinstance(value, dict):
        unknown = set(value) - {"min", "at", "model"}
        if unknown:
            raise ParamsError(f"{where}.{sorted(unknown)[0]}: unknown key; use min, at, model")
        if "min" not in value:
            raise ParamsError(f"{where}.min: missing; give the smallest acceptable value")
        minimum, at, model = value["min"], value.get("at"), value.get("model", "as_run")
    else:
        minimum, at, model = value, None, "as_run"
    if isinstance(minimum, bool) or not isinstance(minimum, (int, float)) or not math.isfinite(minimum):
        raise ParamsError(f"{where}: expected a finite number (or a mapping with min), got {minimum!r}")
    if model not in (*MODELS, "both"):
        raise ParamsError(f"{where}.model: got {model!r}, use as_run, ideal or both")
    models = MODELS if model == "both" else (model,)
    points = None
    if at is not None:
        if isinstance(at, str):
            at = [at]
        if not isinstance(at, list) or not at:
            raise ParamsError(f"{where}.at: expected a list of loop-breaking points")
        points = [_point_name(p) for p in at]
        for m in models:
            for raw, p in zip(at, points):
                if p not in POINTS[m]:
                    raise ParamsError(
                        f"{where}.at: {raw!r} is not a loop-breaking point of the {m} model; use "
                        + ", ".join(q.replace(" ", "_", 1) if not q.startswith("sensor")
                                    else q.replace(" ", ":") for q in POINTS[m]))
    return MarginRequirement(key, float(minimum), points, models)


def margin_requirements(spec: Spec) -> list:
    """The spec's margin requirements (numbers and mappings), in the order of MARGIN_KEYS."""
    mappings = getattr(spec, "margin_mappings", {})
    out = []
    for key in MARGIN_KEYS:
        if key in mappings:
            out.append(_margin_requirement(key, mappings[key]))
        elif getattr(spec.requirements, key) is not None:
            out.append(_margin_requirement(key, getattr(spec.requirements, key)))
    return out


#: What a base file (``base:``, ``--base``) may set: everything of a spec but its name and
#: controller.
BASE_KEYS = ("firmware", "params", "uncertainty", "monte_carlo", "roa", "requirements")
#: Sections merged key by key with a base (the others are taken whole from one side).
_MERGED = {"params": 2, "monte_carlo": 1, "roa": 1, "requirements": 1}


def _merge(lower: object, upper: object, depth: int) -> object:
    """``upper`` over ``lower``, mappings merged ``depth`` levels deep."""
    if depth <= 0 or not isinstance(lower, dict) or not isinstance(upper, dict):
        return upper
    out = dict(lower)
    for key, value in upper.items():
        out[key] = _merge(lower.get(key), value, depth - 1) if key in lower else value
    return out


def load_base(path: str | Path) -> dict:
    """A base file's mapping (a course's shared requirements), its scenario files made
    relative to its own folder; ParamsError naming the key."""
    from ..params import _safe_yaml, read_yaml_file
    from ..scenarios import is_scenario_file

    data = _safe_yaml(read_yaml_file(path, "base file", "check the path"), str(path))
    if not isinstance(data, dict):
        raise ParamsError(f"{path}: expected a mapping at the top level")
    for key in data:
        if key not in BASE_KEYS:
            raise ParamsError(f"{path}: {key}: not a key of a base file; a base sets "
                              + ", ".join(BASE_KEYS) + " (name and controller are the spec's)")
    folder = Path(path).resolve().parent
    req = data.get("requirements")
    if isinstance(req, dict):
        req = dict(req)
        if isinstance(req.get("scenarios"), list):
            req["scenarios"] = [str(folder / n) if isinstance(n, str) and is_scenario_file(n)
                                and not Path(n).is_absolute() else n for n in req["scenarios"]]
        sp = req.get("scenario_success_probability")
        if isinstance(sp, dict) and isinstance(sp.get("scenario"), str) \
                and is_scenario_file(sp["scenario"]) and not Path(sp["scenario"]).is_absolute():
            req["scenario_success_probability"] = {**sp, "scenario": str(folder / sp["scenario"])}
        data["requirements"] = req
    return data


def _dotted(data: dict) -> dict:
    """A spec's keys as dotted paths to their values (sections merged key by key split as
    deep as they merge): ``requirements.phase_margin_deg``, ``params.robot.g``."""
    out = {}

    def walk(prefix: str, value, depth: int) -> None:
        if depth > 0 and isinstance(value, dict) and value:
            for key, inner in value.items():
                walk(f"{prefix}.{key}", inner, depth - 1)
        else:
            out[prefix] = value

    for key, value in data.items():
        walk(key, value, _MERGED.get(key, 0))
    return out


def _with_base(data: dict, base: dict, forced: bool) -> tuple:
    """The spec's mapping with ``base``: the spec's own keys over the base's; with
    ``forced`` (the ``--base`` flag) only the spec's name and controller, everything else
    the base's (or the defaults). Also the dotted keys of the spec that are not what is
    judged: with ``forced`` every key it sets to something else, without it those the base
    sets to something else."""
    own = {k: v for k, v in data.items() if k != "base" and v is not None}  # null: unset
    settings = _dotted({k: v for k, v in own.items() if k not in ("name", "controller")})
    theirs = _dotted(base)
    missing = object()
    if forced:
        merged = {**{k: own[k] for k in ("name", "controller") if k in own}, **base}
        differ = sorted(k for k, v in settings.items() if theirs.get(k, missing) != v)
        return merged, differ
    merged = dict(base)
    for key, value in own.items():
        merged[key] = _merge(base.get(key), value, _MERGED.get(key, 0)) if key in base \
            else value
    differ = sorted(k for k, v in settings.items() if k in theirs and theirs[k] != v)
    return merged, differ


def load_spec(path: str | Path | None = None, text: str | None = None,
              firmware: str | None = None, base: str | Path | None = None,
              require_controller: bool = False, base_data: dict | None = None) -> Spec:
    """Load and validate a spec; :class:`ParamsError` names the bad key. ``firmware``
    replaces the spec's ``firmware`` (the ``--firmware`` flag). Without a ``controller``
    the spec judges the paper's LQR, unless ``require_controller`` (a batch: a hand-in
    names its controller).

    A spec's ``base: FILE`` (relative to the spec's folder) names a base file: a mapping of
    :data:`BASE_KEYS` (a course's shared uncertainty and requirements) under the spec's own
    keys (sections merged key by key). ``base`` (the ``--base`` flag) replaces the spec's
    own ``base:`` and everything but the spec's name and controller: a student cannot
    loosen, or change, what the course judges; ``base_data`` is that file already read
    (:func:`load_base`; ``base`` then only names it). ``spec.base_overrides`` lists the dotted keys
    (``requirements.phase_margin_deg``) the spec sets to another value than the base's:
    used with its own ``base:``, ignored with ``base``.
    """

    from ..params import _check_against_schema, _safe_yaml, load_typed, read_yaml_file

    source = "<default spec>" if path is None else str(path)
    if text is None:
        text = DEFAULT_SPEC if path is None else read_yaml_file(path, "spec file", "check the path")
    data = _safe_yaml(text, source)
    if not isinstance(data, dict):
        raise ParamsError(f"{source}: expected a mapping at the top level")
    known = ("name", "controller", "base", *BASE_KEYS)
    for key in data:
        if key not in known:
            raise ParamsError(f"{source}: {key}: unknown key; a spec has " + ", ".join(known))
    if require_controller and "controller" not in data:
        raise ParamsError(f"{source}: controller: missing; a spec names its controller, e.g. "
                          "controller: {type: lqr4, rate_hz: 200, delay_samples: 1}")
    overrides: list = []
    base_path = None
    forced = base is not None or base_data is not None
    if forced:
        base_path = Path(base if base is not None else "<base>")
    elif data.get("base") is not None:
        if not isinstance(data["base"], str) or not data["base"].strip() or "\0" in data["base"]:
            raise ParamsError(f"{source}: base: expected a file name (a base YAML beside the "
                              "spec, e.g. ../course.yaml)")
        folder = Path(path).resolve().parent if path is not None else Path.cwd()
        base_path = folder / data["base"]
    if base_path is not None:
        if base_data is None:
            try:
                base_data = load_base(base_path)
            except ParamsError as err:
                raise ParamsError(f"{source}: base: {err}") from None
        data, overrides = _with_base(data, base_data, forced=forced)
    elif "base" in data:
        data = {k: v for k, v in data.items() if k != "base"}
    params_data = data.get("params", {}) or {}
    controller_data = data.get("controller", {}) or {}
    rest = {k: v for k, v in data.items() if k not in ("params", "controller")}
    # Margin requirements may be mappings {min, at, model}: parsed here, not by the typed loader.
    mappings = {}
    if isinstance(rest.get("requirements"), dict):
        req_data = dict(rest["requirements"])
        for key in MARGIN_KEYS:
            if isinstance(req_data.get(key), dict):
                mappings[key] = req_data.pop(key)
        rest["requirements"] = req_data
    try:
        _check_against_schema(params_data, Params, "params")
    except ParamsError as err:
        raise ParamsError(f"{source}: {err}") from None
    spec = load_typed(Spec, rest, source)
    spec.params = params_data
    if firmware is not None:
        spec.firmware = firmware
    spec.name = check_name(spec.name, source)
    # Not a dataclass field (the typed loader would accept it as a YAML key): the mapping
    # forms of the margin requirements, read by margin_requirements().
    spec.margin_mappings = mappings
    spec.base_file = None if base_path is None else str(base_path)
    spec.base_overrides = overrides
    try:
        from ..analysis.models.as_run import samples_per_frame
        from ..controllers import controller_from_data

        margin_requirements(spec)
        base_dir = Path(path).resolve().parent if path is not None else Path.cwd()
        spec.controller = controller_from_data(controller_data, "controller", base_dir)
        params = spec_params(spec)
        from ..design import motor_pi_gains

        try:
            motor_pi_gains(params)
            samples_per_frame(params, spec.controller.period)
        except ValueError as err:
            raise ParamsError(str(err)) from None
        # Design it now (and linearize a user's system): a controller that cannot be designed
        # or analysed is bad input, reported before any work.
        spec.designed = _design(spec.controller, params)
        from ..firmware import check_firmware_code

        check_firmware_code(params, spec.designed, "firmware")
        spec_uncertainty(spec)
        if len(spec.requirements.scenarios) > 20:
            raise ParamsError("requirements.scenarios: at most 20")
        # Not dataclass fields (the typed loader would accept them as YAML keys): the scenarios
        # loaded (built-in names or files beside the spec), checked against the robot.
        spec.loaded_scenarios = [_spec_scenario(name, base_dir, params,
                                                f"requirements.scenarios[{i}]")
                                 for i, name in enumerate(spec.requirements.scenarios)]
        if not -1.0 <= spec.requirements.disk_skew <= 1.0:
            raise ParamsError("requirements.disk_skew: use a skew in [-1, 1]")
        if not 1 <= spec.monte_carlo.samples <= 10_000_000:
            raise ParamsError("monte_carlo.samples: use 1 .. 10000000")
        if not 0 <= spec.monte_carlo.as_run_samples <= 100_000:
            raise ParamsError("monte_carlo.as_run_samples: use 0 .. 100000 (a few ms each)")
        if not (1 <= spec.roa.samples <= 1_000_000 and 1 <= spec.roa.rays <= 100_000):
            raise ParamsError("roa.samples, roa.rays: use 1 .. 1000000 samples and 1 .. 100000 "
                              "rays")
        for key, value, high in (("roa.volume_samples", spec.roa.volume_samples, 65536),
                                 ("roa.falsification_budget", spec.roa.falsification_budget,
                                  1_000_000),
                                 ("roa.falsification_trajectories",
                                  spec.roa.falsification_trajectories, 100_000)):
            low = 0 if key == "roa.volume_samples" else 1
            if not low <= value <= high:
                raise ParamsError(f"{key}: got {value}; use {low} .. {high}")
        for key, seed in (("monte_carlo.seed", spec.monte_carlo.seed),
                          ("roa.seed", getattr(spec.roa, "seed", 0))):
            if not 0 <= seed <= 2**63 - 1:
                raise ParamsError(f"{key}: got {seed}; use 0 .. 2^63 - 1")
        _check_requirement_numbers(spec)
        if spec.requirements.min_stability_probability is not None and not spec.uncertainty:
            raise ParamsError("requirements.min_stability_probability: needs an uncertainty list")
        if spec.requirements.stable_over_box and not spec.uncertainty:
            raise ParamsError("requirements.stable_over_box: needs an uncertainty list")
        _check_robust_margin(spec)
        _check_worst_case_disk(spec)
        _check_scenario_probability(spec)
        sp = spec.requirements.scenario_success_probability
        spec.probability_scenario = None if sp is None else _spec_scenario(
            sp.scenario, base_dir, params, "requirements.scenario_success_probability.scenario")
        if sp is not None:
            from ..analysis.robust.scenario_monte_carlo import check_box_against_scenario

            check_box_against_scenario(spec.probability_scenario, spec_uncertainty(spec))
        if spec.requirements.stable_over_box_model not in (*MODELS, "both"):
            raise ParamsError(f"requirements.stable_over_box_model: got "
                              f"{spec.requirements.stable_over_box_model!r}, use as_run, ideal or both")
    except ParamsError as err:
        raise ParamsError(f"{source}: {err}") from None
    return spec


def _check_requirement_numbers(spec: Spec) -> None:
    """Every requirement number finite and in its meaningful range (ParamsError naming it);
    the margin requirements are checked by :func:`margin_requirements`."""
    import math

    req = spec.requirements
    p = req.min_stability_probability
    if p is not None and not (math.isfinite(p) and 0.0 <= p <= 1.0):
        raise ParamsError(f"requirements.min_stability_probability: got {p}; use a probability "
                          "in [0, 1]")
    t = req.min_certified_tilt_deg
    if t is not None and not (math.isfinite(t) and 0.0 <= t <= 90.0):
        raise ParamsError(f"requirements.min_certified_tilt_deg: got {t}; use [0, 90] deg")
    for r in margin_requirements(spec):
        low, high = {"gain_margin_upper_db": (0.0, 100.0), "gain_margin_lower_db": (0.0, 100.0),
                     "phase_margin_deg": (0.0, 180.0), "delay_margin_samples": (0.0, 1000.0),
                     "disk_margin": (0.0, 2.0), "multiloop_disk_margin": (0.0, 2.0)}.get(
                         r.key, (-math.inf, math.inf))
        if not low <= r.minimum <= high:
            raise ParamsError(f"requirements.{r.key}: got {r.minimum}; use [{low:g}, {high:g}]")
    m = req.multiloop_disk_margin
    if m is not None and not (isinstance(m, (int, float)) and math.isfinite(m) and 0 <= m <= 2):
        raise ParamsError(f"requirements.multiloop_disk_margin: got {m}; use [0, 2]")
    if not math.isfinite(req.disk_skew):
        raise ParamsError("requirements.disk_skew: use a skew in [-1, 1]")


def _check_box_effort(key: str, entry, numbers: tuple) -> None:
    """A proof-over-a-box requirement's ``numbers`` (name, low, high) and its effort (seconds,
    tolerance, max_boxes) in range; ParamsError naming ``key.field``."""
    import math

    for name, low, high in (*numbers, ("seconds", 0.1, 3600.0), ("tolerance", 1e-4, 0.9)):
        value = getattr(entry, name)
        if not (isinstance(value, (int, float)) and math.isfinite(value) and low <= value <= high):
            raise ParamsError(f"{key}.{name}: got {value}; use {low:g} .. {high:g}")
    if not 1 <= entry.max_boxes <= 10**6:
        raise ParamsError(f"{key}.max_boxes: got {entry.max_boxes}; use 1 .. 1000000")


def _check_robust_margin(spec: Spec) -> None:
    """``requirements.robust_stability_margin``: every number in range (ParamsError naming it)."""
    rm = spec.requirements.robust_stability_margin
    if rm is None:
        return
    key = "requirements.robust_stability_margin"
    if not spec.uncertainty:
        raise ParamsError(f"{key}: needs an uncertainty list (the box it scales)")
    _check_box_effort(key, rm, (("min", 1e-6, 64.0),))
    if rm.model not in (*MODELS, "both"):
        raise ParamsError(f"{key}.model: got {rm.model!r}; use as_run, ideal or both")


def _check_worst_case_disk(spec: Spec) -> None:
    """``requirements.worst_case_disk_margin``: every field in range (ParamsError naming it)."""
    wc = spec.requirements.worst_case_disk_margin
    if wc is None:
        return
    key = "requirements.worst_case_disk_margin"
    if not spec.uncertainty:
        raise ParamsError(f"{key}: needs an uncertainty list (the box it bounds the margin over)")
    _check_box_effort(key, wc, (("min", 1e-6, 10.0), ("scale", 1e-6, 64.0)))
    from ..analysis.margins import IDEAL_POINTS

    if not isinstance(wc.at, str) or _point_name(wc.at) not in IDEAL_POINTS:
        raise ParamsError(f"{key}.at: got {wc.at!r}; use one point of the ideal model: plant_input, "
                          "sensor:phi, sensor:phi_dot, sensor:theta or sensor:theta_dot")
    if wc.model != "ideal":
        raise ParamsError(f"{key}.model: got {wc.model!r}; use ideal (the as-run loop's worst case "
                          "is not bounded yet; robust_stability_margin and stable_over_box check "
                          "the as-run loop over the box)")
    from ..analysis.robust.families import IDEAL_KEYS, _max_scale

    box = [u for u in spec_uncertainty(spec) if u.key in IDEAL_KEYS and u.high > u.low]
    if box:
        import numpy as np

        lows, highs = np.array([u.low for u in box]), np.array([u.high for u in box])
        largest = _max_scale([u.key for u in box], 0.5 * (lows + highs), 0.5 * (highs - lows))
        if wc.scale > largest:
            raise ParamsError(f"{key}.scale: got {wc.scale:g}; the box scaled by it leaves the "
                              f"parameters' ranges, use at most {largest:.4g}")


def _spec_scenario(name: str, base_dir: Path, params: Params, key: str):
    """The scenario a spec names: a built-in name or a scenario file (relative to the spec's
    folder), checked against the spec's robot; ParamsError naming ``key``."""
    from ..scenarios import get_scenario

    try:
        scenario = get_scenario(name, base_dir)
        scenario.configured(params)
        return scenario
    except ParamsError as err:
        raise ParamsError(f"{key}: {err}") from None


def _check_scenario_probability(spec: Spec) -> None:
    """Ranges of ``requirements.scenario_success_probability`` (ParamsError naming the key)."""
    import math

    sp = spec.requirements.scenario_success_probability
    if sp is None:
        return
    key = "requirements.scenario_success_probability"
    if not (math.isfinite(sp.min) and 0.0 <= sp.min <= 1.0):
        raise ParamsError(f"{key}.min: got {sp.min}; use a probability in [0, 1]")
    if not 1 <= sp.samples <= 100_000:
        raise ParamsError(f"{key}.samples: got {sp.samples}; use 1 .. 100000 runs")
    if sp.seed < 0 or sp.seed > 2**63 - 1:
        raise ParamsError(f"{key}.seed: got {sp.seed}; use 0 .. 2^63 - 1")
    if sp.duration is not None and not (math.isfinite(sp.duration) and 0 < sp.duration <= 600):
        raise ParamsError(f"{key}.duration: got {sp.duration}; use (0, 600] s")


def _design(controller, params: Params):
    """The controller designed on ``params``, its linear law found (ParamsError if it cannot be)."""
    from ..controllers import design_controller
    from ..controllers.state_space import check_law

    designed = design_controller(controller, params)
    try:
        law = designed.linear_law()
    except ParamsError:
        raise
    except Exception as err:  # noqa: BLE001 - a user's LeafSystem may raise anything
        raise ParamsError(f"controller: cannot linearize the law ({err.__class__.__name__}: "
                          f"{' '.join(str(err).split())[:200]})") from None
    check_law(law, "controller (its linearization)")
    return designed


def spec_params(spec: Spec) -> Params:
    """The robot parameters of ``spec`` (its ``params`` over the paper's, its ``firmware``)."""
    from ..params import FIRMWARE_CODES, params_from_yaml_text

    params = params_from_yaml_text(yaml.safe_dump(spec.params), source="params")
    if spec.firmware:
        if spec.firmware not in FIRMWARE_CODES:
            raise ParamsError(f"firmware: got {spec.firmware!r}, use one of "
                              + ", ".join(FIRMWARE_CODES))
        params.firmware.code = spec.firmware
    return params


def spec_uncertainty(spec: Spec):
    """The uncertain parameters of ``spec`` as :class:`~edubal_drake.analysis.robust.sampled.Uncertain`."""
    from ..analysis.robust.sampled import Uncertain

    out, seen = [], {}
    for i, u in enumerate(spec.uncertainty):
        if u.key in seen:
            raise ParamsError(f"uncertainty[{i}].key: {u.key} is already uncertainty[{seen[u.key]}]; "
                              "give each parameter once")
        seen[u.key] = i
        try:
            out.append(Uncertain(u.key, u.low, u.high, u.distribution, u.std))
        except ValueError as err:
            raise ParamsError(f"uncertainty[{i}]: {err}") from None
    return out

