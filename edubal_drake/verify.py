"""``edubal verify``: a controller and its requirements -> pass/fail checks and a report.

A SPEC (YAML) names the controller (any type of :mod:`edubal_drake.controllers`:
``lqr``/``lqr4``/``lqr3_siso``, ``state_feedback``, ``state_space``,
``transfer_function``, ``pid``, ``observer``, ``python``), the parameters and
their uncertainty, and the requirements::

    name: paper-lqr4
    controller: {type: lqr4, rate_hz: 200, delay_samples: 1}
    params: {robot: {l: 0.0857}}            # optional, same keys as a parameter file
    uncertainty:
      - {key: robot.l, low: 0.080, high: 0.095}
      - {key: servo.t_em, low: 0.08, high: 0.12}
    monte_carlo: {samples: 20000, seed: 0, as_run_samples: 200}   # ideal / as-run samples
    requirements:
      gain_margin_upper_db: 6        # a number: every loop-breaking point of the as-run model
      gain_margin_lower_db: 3        # tolerated gain reduction, dB (the plant is unstable)
      phase_margin_deg: {min: 30, at: [plant_input, "sensor:theta"], model: ideal}
      delay_margin_samples: 1        # extra delay tolerated, in controller samples
      disk_margin: 0.3
      multiloop_disk_margin: 0.1     # both models, all four controller inputs at once
      disk_skew: 0.0                 # 0 balanced, 1 sensitivity S, -1 complementary T
      stable_over_box: true          # worst-case search over the uncertainty box (ideal), and
      stable_over_box_model: both    # the firmware on sampled plants of the box (as_run)
      min_stability_probability: 0.99
      min_certified_tilt_deg: 10     # region of attraction (SOS), confirmed by simulation
      scenarios: [paper-fig7, my_scenario.yaml]   # built-in names or scenario files
      scenario_success_probability: {scenario: push, min: 0.99, samples: 400, seed: 0}
    roa: {saturation: true, samples: 100, rays: 8, seed: 0}

Margins are computed on two models (``analysis.margins``): ``ideal``, the
paper's linear model sampled at the controller rate with its compute delay,
and ``as_run``, the lifted linear model of the firmware as it runs on the
station (``analysis.as_run``: motors, sensors, estimators, 1 kHz PI loops,
the controller and its delay). A margin requirement is a number (it applies
to every loop-breaking point of the as-run model) or a mapping ``{min, at,
model}`` (``at``: a list of points, default all; ``model``: ``as_run``,
``ideal`` or ``both``); each point and model is one :class:`Requirement`
check. Points: ``plant_input``, ``controller_output`` and ``sensor:phi``,
``sensor:phi_dot``, ``sensor:theta``, ``sensor:theta_dot`` (the four signals
the controller reads). The robustness checks use the controller's linear law
and delay: on the ideal model a worst-case search, Monte Carlo and a map; on
the as-run model the firmware as built on sampled plants of the box (corners,
centre, random points) and ``as_run_samples`` Monte Carlo samples.
Every requirement becomes one :class:`Requirement` check; the report lists the
value, the limit and the verdict, in Markdown, HTML (with figures), JSON
and JUnit XML. Exit codes of the CLI: 0 all pass, 1 any fails, 2 bad input.

``scenarios`` and ``scenario_success_probability.scenario`` name built-in scenarios or
scenario files (``*.yaml``, relative to the spec's folder; :mod:`edubal_drake.scenarios`).
``scenario_success_probability`` runs the full nonlinear firmware loop of a
scenario on ``samples`` robots drawn from the uncertainty box (its physical
keys, robot.m/l/r/g; :mod:`~edubal_drake.analysis.scenario_monte_carlo`),
the firmware built once for the nominal robot; it holds when the lower end of
the 95 % Wilson interval of the success rate reaches ``min`` (so 0.99 needs
about 400 clean runs). The runs go to a process pool, or to Dask with
``--dask``.

The region of attraction (``analysis.roa``) is certified for the
continuous-time nonlinear loop (a delay-augmented gain replaced by its
continuous equivalent), for static state feedback only (a dynamic law is
reported as not checked, and fails); ``min_certified_tilt_deg`` holds when
the certified tilt from rest reaches the limit and every simulated sample of
the certified set converges.

No ``from __future__ import annotations`` here: Drake's YAML loader reads the
spec dataclasses' field types at run time.
"""


import dataclasses as dc
import html
import json
import math
import time
import typing
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import yaml

from .jsonout import strict_json
from .params import Params, ParamsError, check_name

__all__ = ["Spec", "load_spec", "spec_params", "spec_uncertainty", "run_verification",
           "VerificationResult", "Requirement", "DEFAULT_SPEC"]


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


@dc.dataclass
class ScenarioProbabilitySpec:
    scenario: str = "push"
    min: float = 0.99
    samples: int = 400
    seed: int = 0
    duration: typing.Optional[float] = None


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


@dc.dataclass
class Spec:
    """A verification specification (see the module docstring).

    ``controller`` (any type of :mod:`edubal_drake.controllers`) is an
    attribute set by :func:`load_spec`, not a field: the controller union is
    loaded by its own typed loader.
    """

    name: str = "controller"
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
_POINTS = {"as_run": ("plant input", "controller output", "sensor phi", "sensor phi_dot",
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
                if p not in _POINTS[m]:
                    raise ParamsError(
                        f"{where}.at: {raw!r} is not a loop-breaking point of the {m} model; use "
                        + ", ".join(q.replace(" ", "_", 1) if not q.startswith("sensor")
                                    else q.replace(" ", ":") for q in _POINTS[m]))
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


def load_spec(path: str | Path | None = None, text: str | None = None) -> Spec:
    """Load and validate a spec; :class:`ParamsError` names the bad key."""
    from pydrake.common.yaml import yaml_load_typed

    from .params import _check_against_schema, _safe_yaml, read_yaml_file

    source = "<default spec>" if path is None else str(path)
    if text is None:
        text = DEFAULT_SPEC if path is None else read_yaml_file(path, "spec file", "check the path")
    data = _safe_yaml(text, source)
    if not isinstance(data, dict):
        raise ParamsError(f"{source}: expected a mapping at the top level")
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
        _check_against_schema(rest, Spec, "")
        _check_against_schema(params_data, Params, "params")
    except ParamsError as err:
        raise ParamsError(f"{source}: {err}") from None
    try:
        spec = yaml_load_typed(schema=Spec, data=yaml.safe_dump(rest), defaults=Spec())
    except (ValueError, TypeError, OverflowError, RuntimeError) as err:
        first = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
        raise ParamsError(f"{source}: {first}") from None
    spec.params = params_data
    spec.name = check_name(spec.name, source)
    # Not a dataclass field (the typed loader would accept it as a YAML key): the mapping
    # forms of the margin requirements, read by margin_requirements().
    spec.margin_mappings = mappings
    try:
        from .analysis.as_run import samples_per_frame
        from .controllers import controller_from_data

        margin_requirements(spec)
        base_dir = Path(path).resolve().parent if path is not None else Path.cwd()
        spec.controller = controller_from_data(controller_data, "controller", base_dir)
        params = spec_params(spec)
        from .analysis.design import motor_pi_gains

        try:
            motor_pi_gains(params)
            samples_per_frame(params, spec.controller.period)
        except ValueError as err:
            raise ParamsError(str(err)) from None
        # Design it now (and linearize a user's system): a controller that cannot be designed
        # or analysed is bad input, reported before any work.
        spec.designed = _design(spec.controller, params)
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
        for key, seed in (("monte_carlo.seed", spec.monte_carlo.seed),
                          ("roa.seed", getattr(spec.roa, "seed", 0))):
            if not 0 <= seed <= 2**63 - 1:
                raise ParamsError(f"{key}: got {seed}; use 0 .. 2^63 - 1")
        _check_requirement_numbers(spec)
        if spec.requirements.min_stability_probability is not None and not spec.uncertainty:
            raise ParamsError("requirements.min_stability_probability: needs an uncertainty list")
        if spec.requirements.stable_over_box and not spec.uncertainty:
            raise ParamsError("requirements.stable_over_box: needs an uncertainty list")
        _check_scenario_probability(spec)
        sp = spec.requirements.scenario_success_probability
        spec.probability_scenario = None if sp is None else _spec_scenario(
            sp.scenario, base_dir, params, "requirements.scenario_success_probability.scenario")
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


def _spec_scenario(name: str, base_dir: Path, params: Params, key: str):
    """The scenario a spec names: a built-in name or a scenario file (relative to the spec's
    folder), checked against the spec's robot; ParamsError naming ``key``."""
    from .scenarios import get_scenario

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
    from .controllers import design_controller

    designed = design_controller(controller, params)
    try:
        designed.linear_law()
    except (ValueError, RuntimeError, ArithmeticError, np.linalg.LinAlgError) as err:
        raise ParamsError(f"controller: cannot linearize the law ({err.__class__.__name__}: "
                          f"{str(err).splitlines()[0] if str(err) else ''})") from None
    return designed


def spec_params(spec: Spec) -> Params:
    """The robot parameters of ``spec`` (its ``params`` over the paper's)."""
    from .params import params_from_yaml_text

    return params_from_yaml_text(yaml.safe_dump(spec.params), source="params")


def spec_uncertainty(spec: Spec):
    """The uncertain parameters of ``spec`` as :class:`~edubal_drake.analysis.robustness.Uncertain`."""
    from .analysis.robustness import Uncertain

    out = []
    for i, u in enumerate(spec.uncertainty):
        try:
            out.append(Uncertain(u.key, u.low, u.high, u.distribution, u.std))
        except ValueError as err:
            raise ParamsError(f"uncertainty[{i}]: {err}") from None
    return out


@dc.dataclass
class Requirement:
    """One checked requirement."""

    name: str
    value: str
    limit: str
    passed: bool
    detail: str = ""
    seconds: float = 0.0


@dc.dataclass
class VerificationResult:
    """All checks of one spec, and the data behind them."""

    spec: Spec
    requirements: list
    data: dict
    figures: dict = dc.field(default_factory=dict)
    #: Folder of the figure files (the HTML report embeds them from there).
    figure_dir: typing.Optional[Path] = None

    @property
    def passed(self) -> bool:
        return all(r.passed for r in self.requirements)

    # ---------------------------------------------------------------- reports
    def to_json(self) -> dict:
        """The result as strict JSON data (RFC 8259: no NaN or Infinity; unbounded -> null)."""
        return strict_json({"name": self.spec.name, "passed": self.passed,
                            "requirements": [dc.asdict(r) for r in self.requirements],
                            "data": self.data})

    def margin_table(self) -> list[list[str]]:
        """Rows (point, then GM lower/upper [dB], PM [deg], delay [s], disk for ideal and as-run)."""
        margins = self.data.get("margins", {})
        by_model = {m: {lp["loop"]: lp for lp in margins.get(m, {}).get("loops", [])} for m in MODELS}
        points = list(dict.fromkeys([*by_model["as_run"], *by_model["ideal"]]))

        def cells(loop):
            if loop is None:
                return ["-"] * 5
            if not loop["stable"]:
                return ["unstable"] + [""] * 4
            return [_num(loop["gain_margin_lower_db"], "{:.2f}", "-inf"),
                    _num(loop["gain_margin_upper_db"], "{:.2f}"),
                    _num(loop["phase_margin_deg"], "{:.1f}"), _num(loop["delay_margin_s"], "{:.4f}"),
                    _num(loop["disk_margin"], "{:.3f}")]

        return [[p, *cells(by_model["ideal"].get(p)), *cells(by_model["as_run"].get(p))]
                for p in points]

    def to_markdown(self) -> str:
        lines = [f"# Verification: {self.spec.name}", "",
                 f"**{'PASS' if self.passed else 'FAIL'}**: "
                 f"{sum(r.passed for r in self.requirements)} of {len(self.requirements)} "
                 "requirements hold.", "",
                 f"Controller: `{json.dumps(strict_json(dc.asdict(self.spec.controller)))}`", "",
                 "| requirement | value | limit | verdict | detail |", "|---|---|---|---|---|"]
        for r in self.requirements:
            lines.append(f"| {r.name} | {r.value} | {r.limit} | {'pass' if r.passed else '**FAIL**'} "
                         f"| {r.detail} |")
        margins = self.data.get("margins", {})
        if margins:
            lines += ["", "## Margins at every loop-breaking point, ideal and as-run", "",
                      f"Ideal: {_MODEL_TEXT['ideal']}. As-run: {_MODEL_TEXT['as_run']}. "
                      "Unbounded margins: inf; `-` not a point of that model.", "",
                      "| point | " + " | ".join(f"{m}: {c}" for m in ("ideal", "as-run") for c in
                                                _MARGIN_COLUMNS) + " |",
                      "|---" * (1 + 2 * len(_MARGIN_COLUMNS)) + "|"]
            lines += ["| " + " | ".join(row) + " |" for row in self.margin_table()]
            for m in MODELS:
                dm = margins.get(m, {}).get("multiloop_disk_margin")
                if dm is not None:
                    lines.append(f"\nMulti-loop disk margin, {m} model (D-scaled bound, all four "
                                 f"controller inputs at once): {dm:.3f}")
        for title, name in self.figures.items():
            lines += ["", f"![{title}]({name})"]
        return "\n".join(lines) + "\n"

    def to_html(self) -> str:
        rows = "".join(
            f"<tr class='{'ok' if r.passed else 'bad'}'><td>{html.escape(r.name)}</td>"
            f"<td>{html.escape(r.value)}</td><td>{html.escape(r.limit)}</td>"
            f"<td>{'pass' if r.passed else 'FAIL'}</td><td>{html.escape(r.detail)}</td></tr>"
            for r in self.requirements)
        figures = "".join(f"<figure><img src='{self._image_source(n)}' alt='{html.escape(t)}'>"
                          f"<figcaption>{html.escape(t)} (also <a href='{html.escape(n)}'>PNG"
                          f"</a>, <a href='{html.escape(_svg_name(n))}'>SVG</a>)</figcaption>"
                          f"</figure>" for t, n in self.figures.items())
        verdict = "PASS" if self.passed else "FAIL"
        header = "".join(f"<th>{m}: {html.escape(c)}</th>" for m in ("ideal", "as-run")
                         for c in _MARGIN_COLUMNS)
        margin_rows = "".join("<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in row) + "</tr>"
                              for row in self.margin_table())
        legend = "".join(f"<li><b>{m}</b>: {html.escape(_MODEL_TEXT[m])}</li>" for m in MODELS)
        margins = (f"<h2>Margins at every loop-breaking point</h2><ul>{legend}</ul>"
                   f"<p>Unbounded margins: inf; -: not a point of that model.</p>"
                   f"<table><tr><th>point</th>{header}</tr>{margin_rows}</table>"
                   ) if self.data.get("margins") else ""
        return f"""<!doctype html><html><head><meta charset="utf-8">
<title>EduBal verification: {html.escape(self.spec.name)}</title>
<style>body{{font-family:sans-serif;margin:2em}} table{{border-collapse:collapse}}
td,th{{border:1px solid #ccc;padding:4px 8px}} tr.ok td:nth-child(4){{color:#1a7f37}}
tr.bad td:nth-child(4){{color:#cf222e;font-weight:bold}} img{{max-width:640px}}</style></head>
<body><h1>EduBal verification: {html.escape(self.spec.name)} - {verdict}</h1>
<table><tr><th>requirement</th><th>value</th><th>limit</th><th>verdict</th><th>detail</th></tr>
{rows}</table>{margins}{figures}</body></html>
"""

    def _image_source(self, name: str) -> str:
        """The figure as a data URI, so the HTML report stands alone (moved or attached as one
        file); its file name when the file is not there."""
        import base64

        path = self.figure_dir / name if self.figure_dir is not None else None
        if path is None or not path.is_file():
            return html.escape(name)
        return "data:image/png;base64," + base64.b64encode(path.read_bytes()).decode()

    def to_junit(self) -> str:
        suite = ET.Element("testsuite", name=f"edubal-verify.{self.spec.name}",
                           tests=str(len(self.requirements)),
                           failures=str(sum(not r.passed for r in self.requirements)),
                           time=f"{sum(r.seconds for r in self.requirements):.3f}")
        for r in self.requirements:
            case = ET.SubElement(suite, "testcase", classname=f"edubal.verify.{self.spec.name}",
                                 name=r.name, time=f"{r.seconds:.3f}")
            if not r.passed:
                failure = ET.SubElement(case, "failure", message=f"{r.value} (limit {r.limit})")
                failure.text = r.detail
        suites = ET.Element("testsuites")
        suites.append(suite)
        return ET.tostring(suites, encoding="unicode", xml_declaration=True)


_MARGIN_COLUMNS = ("GM lower [dB]", "GM upper [dB]", "PM [deg]", "delay [s]", "disk")


def _num(x, pattern: str, none: str = "inf") -> str:
    """A table cell: ``none`` for an unbounded (null) margin."""
    return none if x is None else pattern.format(x)


def _fmt(x: float, unit: str = "") -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "n/a"
    if isinstance(x, float) and math.isinf(x):
        return "inf"
    return f"{x + 0.0:.4g}{unit}"  # + 0.0 turns -0 into 0


_MODEL_TEXT = {
    "ideal": "ideal model (the paper's first-order servo and exact states, sampled at the controller "
             "rate with its compute delay)",
    "as_run": "as-run model (station motors and sensors, estimators, 1 kHz PI loops, controller and "
              "delay, lifted; not in it: saturation, backlash, quantization, noise, supervisor)",
}


def run_verification(spec: Spec, out: Path | None = None, executor=None) -> VerificationResult:
    """Evaluate every requirement of ``spec``; with ``out``, write figures there.

    ``executor`` (any ``concurrent.futures.Executor``, e.g. a Dask client's)
    runs the Monte Carlo chunks.
    """
    from .analysis.as_run import as_run_model, ideal_model
    from .analysis.margins import analyse_as_run_margins, analyse_model_margins
    from .analysis.robustness import monte_carlo, worst_case
    params = spec_params(spec)
    req = spec.requirements
    designed = getattr(spec, "designed", None) or _design(spec.controller, params)
    law = designed.linear_law()
    checks: list[Requirement] = []
    data: dict = {"controller": _controller_data(designed)}

    from .progress import step

    start = time.perf_counter()
    with step("verify: margins of both models"):
        as_run = as_run_model(params, designed)
        ideal = ideal_model(params, designed)
        reports = {
            "ideal": analyse_model_margins(ideal, req.disk_skew, ideal.points, "ideal",
                                           designed.period, designed.delay_samples),
            "as_run": analyse_as_run_margins(as_run, designed, skew=req.disk_skew),
        }
    t_margins = time.perf_counter() - start
    data["margins"] = {name: report.to_dict() for name, report in reports.items()}
    stable = {}
    for name in ("as_run", "ideal"):
        stable[name] = reports[name].loops[0].stable
        checks.append(Requirement(
            f"nominal closed loop stable [{name}]", "stable" if stable[name] else "UNSTABLE",
            "stable", stable[name], f"{_MODEL_TEXT[name]}; its margins are gated by it",
            t_margins / 2))

    for mr in margin_requirements(spec):
        label, unit, value_of = MARGIN_KEYS[mr.key]
        for name in mr.models:
            report = reports[name]
            for point in (mr.points or [lp.loop for lp in report.loops]):
                loop = report.loop(point)
                value = value_of(loop, designed.period)
                ok = stable[name] and loop.stable and value >= mr.minimum
                checks.append(Requirement(
                    f"{label} [{name}, {point}]", _fmt(value, unit), f">= {mr.minimum:g}{unit}",
                    bool(ok), f"{name} model, loop broken at {point}"
                    + ("" if stable[name] else "; the nominal loop is unstable")))
    if req.multiloop_disk_margin is not None:
        for name in MODELS:
            dm = reports[name].multiloop_disk_margin
            checks.append(Requirement(
                f"multi-loop disk margin [{name}, all four controller inputs]", _fmt(dm),
                f">= {req.multiloop_disk_margin:g}",
                bool(stable[name] and dm >= req.multiloop_disk_margin),
                f"{name} model; D-scaled bound, phi, phi_dot, theta, theta_dot perturbed at once"))

    uncertain = spec_uncertainty(spec)
    rate = 1.0 / designed.period
    if req.stable_over_box and req.stable_over_box_model in ("ideal", "both"):
        start = time.perf_counter()
        with step("verify: worst case over the box"):
            wc = worst_case(params, uncertain, law, rate,
                            designed.delay_samples, seed=spec.monte_carlo.seed)
        data["worst_case"] = {"values": wc.values, "measure": wc.measure,
                              "evaluations": wc.evaluations}
        checks.append(Requirement(
            "stable over the uncertainty box (worst case) [ideal]",
            f"spectral radius - 1 = {wc.measure:.4g}", "< 0", not wc.destabilizing,
            "ideal model (worst-case search); worst point: "
            + ", ".join(f"{k} = {v:.5g}" for k, v in wc.values.items()),
            time.perf_counter() - start))
    if req.stable_over_box and req.stable_over_box_model in ("as_run", "both"):
        checks.append(_as_run_box_requirement(params, uncertain, as_run, spec, data))
    mc = None
    if req.min_stability_probability is not None or (uncertain and out is not None):
        start = time.perf_counter()
        mc = monte_carlo(params, uncertain, law,
                         spec.monte_carlo.samples, spec.monte_carlo.seed, rate, designed.delay_samples,
                         executor=executor, margin_samples=200 if out is not None else 0)
        lo, hi = mc.confidence_interval()
        data["monte_carlo"] = {"samples": mc.n, "seed": mc.seed,
                               "stability_probability": mc.stability_probability,
                               "confidence_interval_95": [lo, hi]}
        if req.min_stability_probability is not None:
            checks.append(Requirement(
                "stability probability (Monte Carlo) [ideal]", f"{mc.stability_probability:.5f}",
                f">= {req.min_stability_probability:g}",
                mc.stability_probability >= req.min_stability_probability,
                f"ideal model; {mc.n} samples, seed {mc.seed}, 95 % interval [{lo:.5f}, {hi:.5f}]",
                time.perf_counter() - start))
            checks.append(_as_run_probability(params, uncertain, as_run, spec, data))

    roa_check = None
    if req.min_certified_tilt_deg is not None:
        with step("verify: region of attraction"):
            roa_check = _roa_requirement(spec, params, designed, checks, data)

    if req.scenarios:
        from .scenarios import get_scenario, run_scenario

        loaded = getattr(spec, "loaded_scenarios", None)  # set by load_spec
        for scenario in loaded or [get_scenario(name) for name in req.scenarios]:
            start = time.perf_counter()
            with step(f"verify: scenario {scenario.name}"):
                run = run_scenario(scenario, params, designed)
            failed = [c for c in run.checks if not c.passed]
            checks.append(Requirement(
                f"scenario {scenario.name}", f"{len(run.checks) - len(failed)}/{len(run.checks)} checks",
                "all", run.passed, "; ".join(f"{c.name}: {c.detail}" for c in (failed or run.checks)),
                time.perf_counter() - start))

    if req.scenario_success_probability is not None:
        checks.append(_scenario_probability(spec, params, executor, data))

    result = VerificationResult(spec, checks, data)
    if out is not None:
        nyquist = {"ideal model": ideal.broken("controller output"),
                   "as-run model": as_run.broken("controller output")}
        with step("verify: figures"):
            result.figures = _figures(result, nyquist, law, designed, mc, params, out, roa_check)
            result.figure_dir = out
    return result


def _scenario_probability(spec: Spec, params: Params, executor, data: dict) -> "Requirement":
    """The full firmware loop of a scenario over the uncertainty box (Wilson interval)."""
    from .analysis.scenario_monte_carlo import process_pool, scenario_monte_carlo

    sp = spec.requirements.scenario_success_probability
    start = time.perf_counter()
    uncertain = spec_uncertainty(spec)
    scenario = getattr(spec, "probability_scenario", None) or sp.scenario  # set by load_spec
    if executor is None and sp.samples > 4:
        with process_pool() as pool:
            mc = scenario_monte_carlo(params, spec.controller, scenario, uncertain, sp.samples,
                                      sp.seed, executor=pool, duration=sp.duration)
    else:
        mc = scenario_monte_carlo(params, spec.controller, scenario, uncertain, sp.samples,
                                  sp.seed, executor=executor, duration=sp.duration)
    lo, hi = mc.interval()
    data["scenario_monte_carlo"] = mc.to_dict()
    varied = ", ".join(mc.values) or "nothing (no physical key in the box)"
    ignored = f"; not varied (not in the full loop): {', '.join(mc.ignored_keys)}" \
        if mc.ignored_keys else ""
    return Requirement(
        f"success probability of scenario {mc.scenario} (full loop, Monte Carlo) [as-run firmware]",
        f"{mc.success_probability:.4f} (95 % Wilson [{lo:.4f}, {hi:.4f}])",
        f">= {sp.min:g} (interval's lower end)", lo >= sp.min,
        f"nonlinear simulations of the firmware as built for the nominal robot on {mc.n} robots "
        f"(seed {mc.seed}; varied: {varied}{ignored}); {int((~mc.passed).sum())} runs failed",
        time.perf_counter() - start)


def _as_run_box_requirement(params, uncertain, as_run, spec, data) -> "Requirement":
    """The firmware as built, on the plants at the corners, centre and random points of the box."""
    from .analysis.robustness import AS_RUN_KEYS, as_run_box_check

    start = time.perf_counter()
    box = [u.key for u in uncertain if u.key in AS_RUN_KEYS]
    left = [u.key for u in uncertain if u.key not in AS_RUN_KEYS]
    check = as_run_box_check(params, uncertain, as_run, random_samples=16, seed=spec.monte_carlo.seed)
    data["as_run_box"] = {"values": check.values, "measure": check.measure,
                          "points": check.evaluations, "keys": box, "not_varied": left}
    note = (f"as-run model: the firmware as built on the plant at {check.evaluations} points of "
            f"the box of {', '.join(box) or 'no as-run parameter'} (corners, centre, 16 random; a "
            "sampled check, not a search)")
    if left:
        note += f"; {', '.join(left)} not varied (not parameters of the as-run plant)"
    if check.values:
        note += "; worst point: " + ", ".join(f"{k} = {v:.5g}" for k, v in check.values.items())
    return Requirement("stable over the uncertainty box (sampled) [as_run]",
                       f"spectral radius - 1 = {check.measure:.4g}", "< 0",
                       bool(box) and not check.destabilizing,
                       note if box else note + "; nothing of the as-run plant varied: not checked",
                       time.perf_counter() - start)


def _as_run_probability(params, uncertain, as_run, spec, data) -> "Requirement":
    """The firmware as built on Monte Carlo samples of the plant (keys of the as-run plant)."""
    from .analysis.robustness import AS_RUN_KEYS, as_run_monte_carlo

    start = time.perf_counter()
    limit = spec.requirements.min_stability_probability
    n = spec.monte_carlo.as_run_samples
    keys = [u.key for u in uncertain if u.key in AS_RUN_KEYS]
    left = [u.key for u in uncertain if u.key not in AS_RUN_KEYS]
    name = "stability probability (Monte Carlo) [as_run]"
    if not keys or n == 0:
        why = "monte_carlo.as_run_samples is 0" if n == 0 else \
            f"none of {', '.join(left)} is a parameter of the as-run plant"
        return Requirement(name, "not checked", f">= {limit:g}", False,
                           f"as-run model not checked: {why} (a requirement that is not checked "
                           "fails)", 0.0)
    mc = as_run_monte_carlo(params, uncertain, as_run, n, spec.monte_carlo.seed)
    lo, hi = mc.confidence_interval()
    data["as_run_monte_carlo"] = {"samples": n, "seed": mc.seed, "keys": keys, "not_varied": left,
                                  "stability_probability": mc.stability_probability,
                                  "confidence_interval_95": [lo, hi]}
    note = (f"as-run model: the firmware as built on {n} sampled plants ({', '.join(keys)}), seed "
            f"{mc.seed}, 95 % interval [{lo:.4f}, {hi:.4f}]")
    if left:
        note += f"; {', '.join(left)} not varied (not parameters of the as-run plant)"
    return Requirement(name, f"{mc.stability_probability:.5f}", f">= {limit:g}",
                       mc.stability_probability >= limit, note, time.perf_counter() - start)


def _controller_data(designed) -> dict:
    """What the report says about the controller: its type, rate, delay and linear law."""
    law = designed.linear_law()
    return {"type": designed.kind, "period": designed.period,
            "delay_samples": designed.delay_samples, "states": law.states,
            "law": {name: getattr(law, name).tolist() for name in "ABCD"},
            "state_feedback": None if designed.state_feedback is None
            else designed.state_feedback.tolist(),
            "info": {k: v for k, v in designed.info.items()
                     if isinstance(v, (str, int, float, list, type(None)))}}


def _roa_requirement(spec: Spec, params: Params, designed, checks: list, data: dict):
    """The certified region of attraction and its confirmation by simulation."""
    from .analysis.roa import certify_roa, check_roa

    limit = spec.requirements.min_certified_tilt_deg
    start = time.perf_counter()
    K = designed.state_feedback
    if K is None:
        checks.append(Requirement(
            "certified tilt (region of attraction, SOS) [ideal]", "not checked", f">= {limit:g} deg",
            False, f"the SOS certificate covers static state feedback only; a {designed.kind} "
            "controller with dynamics was not checked (a requirement that is not checked fails)", 0.0))
        return None
    try:
        cert = certify_roa(params, K, saturation=spec.roa.saturation)
    except (RuntimeError, ValueError) as err:
        checks.append(Requirement("certified tilt (region of attraction, SOS) [ideal]", "none",
                                  f">= {limit:g} deg", False, str(err),
                                  time.perf_counter() - start))
        return None
    check = check_roa(params, cert, samples=spec.roa.samples, rays=spec.roa.rays,
                      seed=spec.roa.seed)
    data["region_of_attraction"] = check.to_dict()
    tilt = math.degrees(cert.certified_tilt)
    ok = tilt >= limit and check.all_samples_converged
    sat = f"input saturated at {cert.u_max:.3g} rad/s" if cert.u_max else "no input saturation"
    checks.append(Requirement(
        "certified tilt (region of attraction, SOS) [ideal]", f"{tilt:.2f} deg", f">= {limit:g} deg", ok,
        f"the paper's continuous nonlinear model, not the as-run loop; {sat}; "
        f"{int(check.converged.sum())}/{len(check.converged)} sampled states of the set "
        f"converge in simulation; simulated boundary from rest {math.degrees(check.simulated_tilt):.1f}"
        f" deg (ratio {check.ratio:.2f}); certificate {cert.seconds:.1f} s, {cert.solves} SDPs",
        time.perf_counter() - start))
    return check


def _svg_name(png: str) -> str:
    return png[:-4] + ".svg" if png.endswith(".png") else png


def _save(fig, out: Path, png: str) -> None:
    """A figure as PNG (for the report) and SVG (vector, for a thesis)."""
    fig.savefig(out / png, dpi=110)
    fig.savefig(out / _svg_name(png))


def _figures(result, nyquist: dict, law, designed, mc, params, out: Path, roa_check=None) -> dict:
    """Nyquist, Monte Carlo margin histograms, stability map, region-of-attraction slice."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .analysis.margins import frequency_grid, loop_response
    from .analysis.robustness import Uncertain, stability_map

    out.mkdir(parents=True, exist_ok=True)
    figures = {}
    name = result.spec.name
    fig, ax = plt.subplots(figsize=(6, 4.5))
    near = [np.array([-1.0 + 0j])]
    for (label, loop), color in zip(nyquist.items(), ("C0", "C1")):
        omega = frequency_grid(loop.A, loop.dt)
        L = loop_response(loop, omega)[:, 0, 0]
        ax.plot(L.real, L.imag, color=color, label=f"{label} (omega > 0)")
        ax.plot(L.real, -L.imag, "--", color=color, alpha=0.5)
        # the direction of increasing frequency: arrows along the curve where it is in view
        shown = np.nonzero(np.abs(L + 1) < 4)[0]
        for k in shown[np.linspace(0, len(shown) - 1, 6).astype(int)[1:-1]] if shown.size > 6 else []:
            ax.annotate("", xy=(L[k + 1].real, L[k + 1].imag), xytext=(L[k].real, L[k].imag),
                        arrowprops=dict(arrowstyle="-|>", color=color, lw=1.2))
        near.append(L[np.abs(L + 1) < 4])
    ax.plot([-1], [0], "r+", ms=12, mew=2, label="-1")
    phi = np.linspace(0, 2 * np.pi, 200)
    ax.plot(np.cos(phi), np.sin(phi), color="0.6", lw=0.8, ls=":", label="unit circle")
    # limits: the whole curve within |L + 1| < 4 (where the margins are read), -1 included
    pts = np.concatenate(near)
    pts = np.concatenate([pts, pts.conj()])
    pad = 0.15 * max(np.ptp(pts.real), np.ptp(pts.imag), 1.0)
    ax.set_xlim(pts.real.min() - pad, pts.real.max() + pad)
    ax.set_ylim(pts.imag.min() - pad, pts.imag.max() + pad)
    ax.set_aspect("equal", adjustable="box")  # the unit circle round
    ax.set_xlabel("Re L [-]")
    ax.set_ylabel("Im L [-]")
    ax.set_title(f"{name}: Nyquist of the loop broken at the wheel-speed reference u\n"
                 f"({designed.kind}, {1 / designed.period:g} Hz, delay {designed.delay_samples} "
                 "samples)", fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    _save(fig, out, f"{name}_nyquist.png")
    plt.close(fig)
    figures["Nyquist diagram at the wheel-speed reference, ideal and as-run"] = f"{name}_nyquist.png"

    if mc is not None and mc.margins:
        fig, axes = plt.subplots(1, 3, figsize=(10, 3.2))
        for ax, (key, label) in zip(axes, (("gain_margin_lower_db", "lower GM [dB]"),
                                           ("phase_margin_deg", "phase margin [deg]"),
                                           ("disk_margin", "disk margin [-]"))):
            values = mc.margins[key]
            values = values[np.isfinite(values)]
            # Samples that barely differ (a narrow box) get one bar around their value.
            spread = np.ptp(values) if values.size else 0.0
            if values.size and spread <= 1e-9 * max(1.0, float(np.max(np.abs(values)))):
                ax.hist(values, bins=1, range=(values[0] - 0.5, values[0] + 0.5))
            else:
                ax.hist(values, bins=30)
            ax.set_xlabel(label)
        axes[0].set_ylabel("samples")
        fig.suptitle(f"{name}: margins over {len(mc.margins['disk_margin'])} Monte Carlo samples",
                     fontsize=9)
        fig.tight_layout()
        _save(fig, out, f"{name}_margin_histograms.png")
        plt.close(fig)
        figures["Margin distributions (Monte Carlo)"] = f"{name}_margin_histograms.png"

    xs, ys, m = stability_map(params, Uncertain("robot.l", 0.02, 0.3),
                              Uncertain("servo.t_em", 0.02, 0.5), law, 1 / designed.period,
                              designed.delay_samples, points=90)
    from matplotlib.patches import Patch

    fig, ax = plt.subplots(figsize=(6, 4.5))
    span = float(np.max(np.abs(m))) + 1.0
    stable_colour, unstable_colour = "#9ecae1", "#fc9272"
    ax.contourf(xs, ys, m, levels=[-span, 0.0, span], colors=[stable_colour, unstable_colour])
    ax.contourf(xs, ys, m, levels=[0.0, span], colors="none", hatches=["//"])
    ax.contour(xs, ys, m, levels=[0.0], colors="k", linewidths=2)
    nominal, = ax.plot(params.robot.l, params.servo.t_em, "w*", ms=12, mec="k", label="nominal")
    ax.legend(handles=[Patch(facecolor=stable_colour, label="stable (spectral radius < 1)"),
                       Patch(facecolor=unstable_colour, hatch="//", label="unstable"),
                       nominal], fontsize=8, loc="upper right")
    ax.set_xlabel("l [m]")
    ax.set_ylabel("t_EM [s]")
    ax.set_title(f"{name}: stability map of the sampled loop (black: boundary)", fontsize=9)
    fig.tight_layout()
    _save(fig, out, f"{name}_stability_map.png")
    plt.close(fig)
    figures["Stability over l and t_EM"] = f"{name}_stability_map.png"

    if roa_check is not None:
        from .analysis.roa import plot_roa_slice

        fig, ax = plt.subplots(figsize=(6, 4.5))
        plot_roa_slice(roa_check, ax)
        ax.set_title(f"{name}: region of attraction, slice phi = phi_d = 0", fontsize=9)
        fig.tight_layout()
        _save(fig, out, f"{name}_roa_slice.png")
        plt.close(fig)
        figures["Region of attraction: certified set, simulated boundary, samples"] = \
            f"{name}_roa_slice.png"
    return figures
