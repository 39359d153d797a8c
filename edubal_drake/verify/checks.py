"""The checks of ``edubal verify``: every requirement of a spec evaluated on the models it
names (ideal and as-run margins at every loop-breaking point, robustness over the box, the
region of attraction, scenarios and their success probability).
"""

from __future__ import annotations

import math
import time
from pathlib import Path

from ..params import Params
from .report import (
    _MODEL_TEXT,
    MODEL_PHRASE,
    Requirement,
    VerificationResult,
    _figures,
    _fmt,
    _roa_figure,
    delay_text,
    point_phrase,
    samples_text,
)
from .spec import (
    MARGIN_KEYS,
    MODELS,
    Spec,
    _design,
    margin_requirements,
    spec_params,
    spec_uncertainty,
)

__all__ = ["run_verification"]


#: What each firmware code means for the verdict (the report says it).
FIRMWARE_JUDGED = {
    "python": "the Python firmware (the blocks of edubal_drake.systems); the C firmware a robot "
              "runs was not checked (firmware: c)",
    "c": "the C firmware of firmware/ in float32, as a robot runs it (software in the loop: "
         "scenarios and the as-run margins from its own code)",
    "c-double": "the C firmware of firmware/ built in double precision (not what a robot runs)",
}


def run_verification(spec: Spec, out: Path | None = None, executor=None) -> VerificationResult:
    """Evaluate every requirement of ``spec``; with ``out``, write figures there.

    ``executor`` (any ``concurrent.futures.Executor``, e.g. a Dask client's)
    runs the Monte Carlo chunks.
    """
    params = spec_params(spec)
    designed = getattr(spec, "designed", None) or _design(spec.controller, params)
    if spec.requirements.min_certified_tilt_deg is None:
        return _evaluate(spec, params, designed, out, executor, None, None)
    from ..analysis.isolation import Children

    # the sampled-data region of attraction (the longest row) in a child process of its own
    # from the start, beside everything else (a solver abort or a timeout is a failed
    # requirement of that row alone)
    # ... and the continuous certificate's convex program in a second child of its own (an
    # abort there is that row's alone), also from the start: both overlap the margins,
    # robustness and scenarios computed here meanwhile
    with Children(1) as sampled_child, Children(1) as continuous_child:
        sampled = _start_sampled_roa(spec, params, designed, sampled_child)
        continuous = (_start_continuous_certificate(spec, params, designed, continuous_child),
                      continuous_child)
        return _evaluate(spec, params, designed, out, executor, sampled, sampled_child,
                         continuous)


def _evaluate(spec: Spec, params: Params, designed, out: Path | None, executor, sampled,
              sampled_child, continuous=None) -> VerificationResult:
    """:func:`run_verification`'s requirements, the sampled-data row ``sampled`` already
    started in ``sampled_child`` (both None without a region-of-attraction requirement)."""
    from ..analysis.margins import analyse_as_run_margins, analyse_model_margins
    from ..analysis.models.as_run import as_run_model, ideal_model
    from ..analysis.robust.sampled import monte_carlo, worst_case
    from ..progress import step

    req = spec.requirements
    law = designed.linear_law()
    checks: list[Requirement] = []
    data: dict = {"controller": _controller_data(designed),
                  "firmware": {"code": params.firmware.code,
                               "judged": FIRMWARE_JUDGED[params.firmware.code]}}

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
            t_margins / 2, section="stability", model=name, key="stable",
            sentence=f"{MODEL_PHRASE[name]}, the nominal closed loop is unstable: no margin "
                     "of this model can hold."))

    for mr in margin_requirements(spec):
        label, unit, value_of = MARGIN_KEYS[mr.key]
        short = label.split(" (")[0]
        for name in mr.models:
            report = reports[name]
            for point in (mr.points or [lp.loop for lp in report.loops]):
                loop = report.loop(point)
                value = value_of(loop, designed.period)
                ok = stable[name] and loop.stable and value >= mr.minimum
                if mr.key == "delay_margin_samples":
                    value_text = said = delay_text(loop.delay_margin_s, designed.period)
                    limit_text = samples_text(mr.minimum, designed.period)
                else:
                    value_text, said = _fmt(value, unit), _fmt(value, unit, digits=3)
                    limit_text = f"{mr.minimum:g}{unit}"
                where = f"{MODEL_PHRASE[name]}, the {short} at {point_phrase(name, point)}"
                if not stable[name]:
                    sentence = f"{where} does not exist: the nominal loop is unstable."
                elif not loop.stable:
                    sentence = f"{where} does not exist: the loop broken there is unstable."
                else:
                    sentence = f"{where} is {said}, below the required {limit_text}."
                checks.append(Requirement(
                    f"{label} [{name}, {point}]", value_text, f">= {limit_text}",
                    bool(ok), f"{name} model, loop broken at {point}"
                    + ("" if stable[name] else "; the nominal loop is unstable"),
                    section="margins", model=name, point=point, key=mr.key,
                    sentence=sentence))
    if req.multiloop_disk_margin is not None:
        for name in MODELS:
            dm = reports[name].multiloop_disk_margin
            checks.append(Requirement(
                f"multi-loop disk margin [{name}, all four controller inputs]", _fmt(dm),
                f">= {req.multiloop_disk_margin:g}",
                bool(stable[name] and dm >= req.multiloop_disk_margin),
                f"{name} model; D-scaled bound, phi, phi_dot, theta, theta_dot perturbed at once",
                section="margins", model=name, point="sensors",
                key="multiloop_disk_margin",
                sentence=f"{MODEL_PHRASE[name]}, the multi-loop disk margin (all four sensors "
                         f"perturbed at once) is {_fmt(dm, digits=3)}, below the required "
                         f"{req.multiloop_disk_margin:g}."
                if stable[name] else f"{MODEL_PHRASE[name]}, the multi-loop disk margin does "
                "not exist: the nominal loop is unstable."))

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
            "stable over the uncertainty box (worst-case search, sampled) [ideal]",
            f"spectral radius - 1 = {wc.measure:.4g}", "< 0", not wc.destabilizing,
            "ideal model (worst-case search over sampled points and local optimization, not a "
            "proof: see robust_stability_margin); worst point: "
            + ", ".join(f"{k} = {v:.5g}" for k, v in wc.values.items()),
            time.perf_counter() - start, section="robustness", model="ideal", key="stable_over_box",
            sentence="On the ideal model, the loop is unstable at a point of the uncertainty box "
                     f"({_point_text(wc.values)}; spectral radius - 1 = {wc.measure:.3g})."))
    if req.stable_over_box and req.stable_over_box_model in ("as_run", "both"):
        checks.append(_as_run_box_requirement(params, uncertain, as_run, spec, data))
    if req.robust_stability_margin is not None:
        rm = req.robust_stability_margin
        for name in (MODELS if rm.model == "both" else (rm.model,)):
            with step(f"verify: robust stability margin [{name}]"):
                checks.append(_robust_margin_requirement(name, params, uncertain, designed,
                                                         as_run, rm, data))
    if req.worst_case_disk_margin is not None:
        with step("verify: worst-case disk margin [ideal]"):
            checks.append(_worst_case_disk_requirement(params, uncertain, designed,
                                                       req.worst_case_disk_margin, req.disk_skew,
                                                       spec.monte_carlo.seed, data))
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
                time.perf_counter() - start, section="robustness", model="ideal",
                key="min_stability_probability",
                sentence=f"On the ideal model, the loop is stable on "
                         f"{round(mc.stability_probability * mc.n)} of {mc.n} sampled robots, "
                         f"a probability below the required {req.min_stability_probability:g}."))
            checks.append(_as_run_probability(params, uncertain, as_run, spec, data))

    # The scenarios and the figures that do not need the regions of attraction are done
    # while the region-of-attraction rows run in their child processes (their rows stay
    # after those in the report).
    later: list[Requirement] = []
    if req.scenarios:
        from ..scenarios import get_scenario, run_scenario

        loaded = getattr(spec, "loaded_scenarios", None)  # set by load_spec
        for scenario in loaded or [get_scenario(name) for name in req.scenarios]:
            start = time.perf_counter()
            with step(f"verify: scenario {scenario.name}"):
                run = run_scenario(scenario, params, designed)
            failed = [c for c in run.checks if not c.passed]
            later.append(Requirement(
                f"scenario {scenario.name}", f"{len(run.checks) - len(failed)}/{len(run.checks)} checks",
                "all", run.passed, "; ".join(f"{c.name}: {c.detail}" for c in (failed or run.checks)),
                time.perf_counter() - start, section="scenarios", model="as_run", key="scenarios",
                sentence=f"In scenario {scenario.name} (the firmware on the nonlinear robot), "
                         f"{len(failed)} of {len(run.checks)} checks fail: "
                         + "; ".join(f"{c.name} ({c.detail})" for c in failed) + "."))

    if req.scenario_success_probability is not None:
        later.append(_scenario_probability(spec, params, executor, data))

    figures: dict = {}
    if out is not None:
        nyquist = {"ideal model": ideal.broken("controller output"),
                   "as-run model": as_run.broken("controller output")}
        with step("verify: figures"):
            figures = _figures(spec.name, nyquist, law, designed, mc, params, out)

    roa_check = None
    if req.min_certified_tilt_deg is not None:
        with step("verify: regions of attraction (continuous, sampled-data)"):
            start = time.perf_counter()
            started, children = continuous or (None, None)
            roa_check = _roa_requirement(spec, params, designed, checks, data, started,
                                         children)
            _finish_sampled_roa(sampled, checks, data, sampled_child,
                                req.min_certified_tilt_deg, start)

    checks.extend(later)
    result = VerificationResult(spec, checks, data)
    if out is not None:
        if roa_check is not None:
            figures.update(_roa_figure(spec.name, out, roa_check))
        result.figures = figures
        result.figure_dir = out
    return result


def _scenario_probability(spec: Spec, params: Params, executor, data: dict) -> "Requirement":
    """The full firmware loop of a scenario over the uncertainty box (Wilson interval)."""
    from ..analysis.robust.scenario_monte_carlo import process_pool, scenario_monte_carlo

    sp = spec.requirements.scenario_success_probability
    start = time.perf_counter()
    uncertain = spec_uncertainty(spec)
    scenario = getattr(spec, "probability_scenario", None) or sp.scenario  # set by load_spec
    from ..analysis.isolation import can_have_children

    if executor is None and sp.samples > 4 and can_have_children():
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
        time.perf_counter() - start, section="scenarios", model="as_run",
        key="scenario_success_probability",
        sentence=f"Scenario {mc.scenario} succeeds on {mc.success_probability:.3g} of {mc.n} "
                 f"sampled robots (95 % interval from {lo:.3g}), below the required {sp.min:g}; "
                 f"{int((~mc.passed).sum())} runs failed.")


def _robust_margin_requirement(model: str, params, uncertain, designed, as_run, rm,
                               data) -> "Requirement":
    """The certified robust stability margin of one model over the spec's box: passes when the
    box scaled by ``rm.min`` is proved stable (the certificate's lower bound)."""
    from ..analysis.robust import robust_stability_margin
    from ..analysis.robust.families import IDEAL_KEYS, AsRunFamily, IdealFamily
    from ..analysis.robust.sampled import AS_RUN_KEYS

    start = time.perf_counter()
    allowed = IDEAL_KEYS if model == "ideal" else AS_RUN_KEYS
    box = [u for u in uncertain if u.key in allowed]
    left = [u.key for u in uncertain if u.key not in allowed]
    label = f"robust stability margin (certified) [{model}]"
    if not box:
        return Requirement(label, "not checked", f">= {rm.min:g}", False,
                           f"{model} model: nothing of the box is a parameter it varies",
                           time.perf_counter() - start, section="robustness", model=model,
                           key="robust_stability_margin",
                           sentence=f"{MODEL_PHRASE[model]}, the robust stability margin was not "
                                    "checked: no key of the uncertainty box is one of its "
                                    f"parameters ({', '.join(allowed)}).")
    family = IdealFamily(params, box, designed) if model == "ideal" else \
        AsRunFamily(params, box, as_run)
    result = robust_stability_margin(family, tolerance=rm.tolerance, max_boxes=rm.max_boxes,
                                     seconds=rm.seconds)
    entry = result.to_dict()
    entry["not_varied"] = left
    data.setdefault("robust_stability_margin", {})[model] = entry
    upper = "inf" if not math.isfinite(result.upper) else f"{result.upper:.4g}"
    value = f"k in [{result.lower:.4g}, {upper}]"
    note = (f"{model} model; {result.statement()} Effort: {rm.seconds:g} s, {rm.max_boxes} "
            f"sub-boxes at most, gap {result.gap:.3g}" if math.isfinite(result.gap) else
            f"{model} model; {result.statement()}")
    if left:
        note += f"; not varied (not parameters of this model's certificate): {', '.join(left)}"
    if result.upper < rm.min:
        d = result.destabilizing
        sentence = (f"{MODEL_PHRASE[model]}, the loop is unstable at {result.upper:.3g} box "
                    f"half-widths ({_point_text(d.values)}; a mode at "
                    f"{d.mode['frequency_rad_s']:.3g} rad/s), inside the required "
                    f"{rm.min:g}.")
    else:
        reached = (f"the certificate reached {result.lower:.3g} box half-widths" if result.lower
                   else "the certificate proved no scaled box")
        found = (f"an unstable point at {upper} half-widths" if math.isfinite(result.upper) else
                 f"no unstable point up to {result.searched_to:.3g} half-widths")
        sentence = (f"{MODEL_PHRASE[model]}, stability over the box scaled by {rm.min:g} is not "
                    f"proved: {reached} in {rm.seconds:g} s ({found}).")
    return Requirement(label, value, f">= {rm.min:g} (proved)", result.lower >= rm.min, note,
                       time.perf_counter() - start, section="robustness", model=model,
                       key="robust_stability_margin", sentence=sentence)


def _worst_case_disk_requirement(params, uncertain, designed, wc, skew: float, seed: int,
                                 data) -> "Requirement":
    """The worst disk margin of the ideal loop at ``wc.at`` over the spec's box scaled by
    ``wc.scale``: passes when its certified lower bound reaches ``wc.min``."""
    from ..analysis.robust import worst_case_disk_margin
    from ..analysis.robust.families import IDEAL_KEYS, IdealFamily

    start = time.perf_counter()
    box = [u for u in uncertain if u.key in IDEAL_KEYS]
    left = [u.key for u in uncertain if u.key not in IDEAL_KEYS]
    from .spec import _point_name

    at = _point_name(wc.at)
    label = f"worst-case disk margin (certified) [ideal, {at}]"
    if not box:
        return Requirement(label, "not checked", f">= {wc.min:g}", False,
                           "ideal model: nothing of the box is a parameter it varies",
                           time.perf_counter() - start, section="robustness", model="ideal",
                           point=at, key="worst_case_disk_margin",
                           sentence="On the ideal model, the worst-case disk margin was not "
                                    "checked: no key of the uncertainty box is one of its "
                                    f"parameters ({', '.join(IDEAL_KEYS)}).")
    family = IdealFamily(params, box, designed)
    scale = wc.scale   # at most family.max_scale: checked when the spec was read
    result = worst_case_disk_margin(family, scale=scale, skew=skew, tolerance=wc.tolerance,
                                    seconds=wc.seconds, max_boxes=wc.max_boxes, seed=seed, point=at)
    entry = result.to_dict()
    entry["not_varied"] = left
    data.setdefault("worst_case_disk_margin", {})["ideal"] = entry
    value = f"alpha in [{result.lower:.4g}, {result.upper:.4g}]"
    note = (f"ideal model, loop broken at {at}, skew {skew:g}, box scaled by {scale:g}; "
            f"{result.statement()} Effort: {wc.seconds:g} s, {wc.max_boxes} sub-boxes at most, "
            f"gap {result.gap:.3g}")
    if left:
        note += f"; not varied (not parameters of the ideal model): {', '.join(left)}"
    if not result.upper > 0:
        sentence = (f"On the ideal model, the loop is unstable at {_point_text(result.point)} in the "
                    "box: it has no disk margin there.")
    elif result.upper < wc.min:
        sentence = (f"On the ideal model, the disk margin at the {at} falls to {result.upper:.3g} "
                    f"at {_point_text(result.point)} (peak at {result.frequency_rad_s:.3g} rad/s), "
                    f"below the required {wc.min:g}.")
    else:
        reached = (f"the proof reached {result.lower:.3g}" if result.lower else
                   "nothing was proved")
        sentence = (f"On the ideal model, a disk margin of {wc.min:g} at the {at} over the box is "
                    f"not proved: {reached} in {wc.seconds:g} s (the least found is "
                    f"{result.upper:.3g}).")
    return Requirement(label, value, f">= {wc.min:g} (proved)", result.lower >= wc.min, note,
                       time.perf_counter() - start, section="robustness", model="ideal",
                       point=at, key="worst_case_disk_margin", sentence=sentence)


def _as_run_box_requirement(params, uncertain, as_run, spec, data) -> "Requirement":
    """The firmware as built, on the plants at the corners, centre and random points of the box."""
    from ..analysis.robust.sampled import AS_RUN_KEYS, as_run_box_check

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
    sentence = ("As run, nothing of the uncertainty box is a parameter of the as-run plant: "
                "stability over the box was not checked there." if not box else
                f"As run, the firmware is unstable on a robot of the box "
                f"({_point_text(check.values)}; spectral radius - 1 = {check.measure:.3g}).")
    return Requirement("stable over the uncertainty box (sampled) [as_run]",
                       f"spectral radius - 1 = {check.measure:.4g}", "< 0",
                       bool(box) and not check.destabilizing,
                       note if box else note + "; nothing of the as-run plant varied: not checked",
                       time.perf_counter() - start, section="robustness", model="as_run",
                       key="stable_over_box", sentence=sentence)


def _as_run_probability(params, uncertain, as_run, spec, data) -> "Requirement":
    """The firmware as built on Monte Carlo samples of the plant (keys of the as-run plant)."""
    from ..analysis.robust.sampled import AS_RUN_KEYS, as_run_monte_carlo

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
                           "fails)", 0.0, section="robustness", model="as_run",
                           key="min_stability_probability",
                           sentence=f"As run, the stability probability was not checked ({why}); "
                                    "a requirement that is not checked fails.")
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
                       mc.stability_probability >= limit, note, time.perf_counter() - start,
                       section="robustness", model="as_run", key="min_stability_probability",
                       sentence=f"As run, the firmware's loop is stable on "
                                f"{round(mc.stability_probability * n)} of {n} sampled robots, "
                                f"a probability below the required {limit:g}.")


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


#: The most states of a dynamic law the region-of-attraction certificate takes (its LMIs
#: have 4 + states + 1 rows; the falsification search's cost grows with the states too).
MAX_ROA_LAW_STATES = 12

#: The most states of the sampled-data loop (plant, law, delay line) the certificates take.
MAX_ROA_LOOP_STATES = 4 + MAX_ROA_LAW_STATES


def _check_roa_size(designed, with_delay: bool = True) -> None:
    """ValueError (the row is then "not checked") for a loop too large for the certificates'
    semidefinite programs: the plant's 4 states, the law's and (the sampled-data loop's) the
    compute delay's."""
    states = designed.linear_law().states
    delay = designed.delay_samples if with_delay else 0
    n = 4 + states + delay
    if n > MAX_ROA_LOOP_STATES:
        raise ValueError(f"a loop of {n} states (4 of the plant, {states} of the law"
                         + (f", {delay} of delay" if with_delay else "")
                         + f") is not checked: the certificates take at most {MAX_ROA_LOOP_STATES}")


#: The continuous certificate's row.
ROA_NAME = "certified tilt (region of attraction, continuous) [ideal]"


def _start_continuous_certificate(spec: Spec, params: Params, designed, children):
    """Start the continuous certificate's convex program in a child process: ("running",
    future, law) or ("error", reason, None), what :func:`_roa_requirement` takes."""
    from ..analysis.roa.continuous import continuous_law
    from ..analysis.roa.polytopic import certify_roa_box

    K = designed.state_feedback
    law = None
    try:
        if K is None:  # a dynamic law: on the augmented state, by its continuous equivalent
            states = designed.linear_law().states
            if states > MAX_ROA_LAW_STATES:
                raise ValueError(f"a {designed.kind} law with {states} states is not checked: "
                                 f"the certificate takes at most {MAX_ROA_LAW_STATES} law "
                                 "states")
            law = continuous_law(designed)
        _check_roa_size(designed, with_delay=False)  # a delay-augmented row's memory counts
    except (RuntimeError, ValueError, ArithmeticError) as err:
        return "error", str(err).splitlines()[0] if str(err) else err.__class__.__name__, None
    return "running", children.submit(certify_roa_box, params, K,
                                      saturation=spec.roa.saturation, law=law), law


def _roa_requirement(spec: Spec, params: Params, designed, checks: list, data: dict,
                     started=None, children=None):
    """The certified region of attraction (the polytopic LMI's optimum over boxes, in a child
    process, ``started`` by :func:`_start_continuous_certificate` in ``children``, or here)
    and its confirmation by simulation."""
    from ..analysis.isolation import Children
    from ..analysis.roa.continuous import check_roa, simulated_volume_fraction
    from ..analysis.roa.falsification import falsify_certificate

    limit = spec.requirements.min_certified_tilt_deg
    start = time.perf_counter()
    try:
        if started is None:
            with Children(1) as own:
                kind, value, law = _start_continuous_certificate(spec, params, designed, own)
                if kind == "running":
                    value = own.result(value, what="region-of-attraction certificate")
        else:
            kind, value, law = started
            if kind == "running":
                value = children.result(value, what="region-of-attraction certificate")
        if kind == "error":
            raise ValueError(value)
        cert = value
        check = check_roa(params, cert, samples=spec.roa.samples, rays=spec.roa.rays,
                          seed=spec.roa.seed)
        found = falsify_certificate(params, cert, budget=spec.roa.falsification_budget,
                                    trajectories=spec.roa.falsification_trajectories,
                                    refine=spec.roa.falsification_trajectories,
                                    seed=spec.roa.seed)
        volume = simulated_volume_fraction(params, cert, spec.roa.volume_samples,
                                           seed=spec.roa.seed) if spec.roa.volume_samples else None
    except (RuntimeError, ValueError, ArithmeticError) as err:  # LinAlgError is a ValueError
        reason = str(err).splitlines()[0] if str(err) else err.__class__.__name__
        checks.append(Requirement(ROA_NAME, "none", f">= {limit:g} deg", False, reason,
                                  time.perf_counter() - start, section="region of attraction",
                                  model="ideal", key="min_certified_tilt_deg",
                                  sentence="The continuous loop's region of attraction was "
                                           f"not certified: {reason}."))
        return None
    data["region_of_attraction"] = {**check.to_dict(), "falsification": found.to_dict(),
                                    "volume": volume.to_dict() if volume else None}
    tilt = math.degrees(cert.certified_tilt)
    ok = (tilt >= limit and check.all_samples_converged and not found.counterexample
          and (volume is None or volume.certified_diverging == 0))
    volume_text = (f"{volume.fraction:.3f} of the simulated region in the box "
                   f"+-({', '.join(f'{b:.3g}' for b in volume.box)}) is certified "
                   f"({volume.samples} Sobol samples)" if volume else
                   "volume not measured (roa.volume_samples: 0)")
    falsified = ("a falsification search FOUND a counterexample" if found.counterexample else
                 f"a falsification search found no counterexample ({found.evaluations} "
                 f"evaluations, max V_dot/V {found.worst_vdot_ratio:.3g} 1/s)")
    sat = f"input saturated at {cert.u_max:.3g} rad/s" if cert.u_max else "no input saturation"
    if law is not None:
        sat += (f"; the {designed.kind} law's {cert.states - 4} states by its continuous "
                "equivalent (inverse zero-order hold; its compute delay, any anti-windup and any "
                "output limit of its own left out), the certified tilt with the law at rest")
    checks.append(Requirement(
        ROA_NAME, f"{tilt:.2f} deg", f">= {limit:g} deg", ok,
        f"the paper's continuous nonlinear model, not the as-run loop; proved by a polytopic "
        f"LMI (the tilt acceleration's nonlinearity enclosed exactly by interval arithmetic, "
        f"the set the optimum of a convex program over boxes, analysis/roa/polytopic.py; "
        f"V_dot <= -{cert.margin:.3g} |z/scale|^2 on it); {sat}; "
        f"{int(check.converged.sum())}/{len(check.converged)} sampled states of the set "
        f"converge in simulation; simulated boundary from rest {math.degrees(check.simulated_tilt):.1f}"
        f" deg (ratio {check.ratio:.2f}); {volume_text}; {falsified}; certificate "
        f"{cert.seconds:.1f} s, {cert.solves} SDPs",
        time.perf_counter() - start, section="region of attraction", model="ideal",
        key="min_certified_tilt_deg",
        sentence=roa_sentence("continuous nonlinear loop (the paper's model)", tilt, limit,
                              int((~check.converged).sum()), len(check.converged),
                              found.counterexample, volume.certified_diverging if volume else 0)))
    return check


def _start_sampled_roa(spec: Spec, params: Params, designed, children):
    """Start the sampled-data row in a child process (beside the continuous one); returns
    what :func:`_finish_sampled_roa` takes."""
    from ..analysis.roa.sampled import sampled_loop

    try:  # static state feedback by its row; a dynamic law by its discrete linear law
        _check_roa_size(designed)
        loop = sampled_loop(params, designed, saturation=spec.roa.saturation)
    except (RuntimeError, ValueError, ArithmeticError) as err:
        return ("error", "not checked: " + (str(err).splitlines()[0] if str(err) else
                                            err.__class__.__name__))
    return ("running", children.submit(sampled_roa_row, params, loop, spec.roa,
                                       spec.requirements.min_certified_tilt_deg))


def _finish_sampled_roa(started, checks: list, data: dict, children, limit: float,
                        start: float) -> None:
    name = SAMPLED_ROA_NAME
    kind, value = started
    if kind == "running":
        try:
            kind, value = children.result(value, what="sampled-data region of attraction")
        except RuntimeError as err:
            kind, value = "error", str(err)
    if kind == "error":
        checks.append(Requirement(name, "none", f">= {limit:g} deg", False, value,
                                  time.perf_counter() - start, section="region of attraction",
                                  key="min_certified_tilt_deg",
                                  sentence="The sampled-data loop's region of attraction was not "
                                           f"certified: {value}."))
        return
    requirement, row_data = value  # its seconds: the child's own, from its start
    checks.append(requirement)
    data["region_of_attraction_sampled"] = row_data


#: The sampled-data certificate's row.
SAMPLED_ROA_NAME = "certified tilt (region of attraction, sampled-data) [sampled]"


def sampled_roa_row(params: Params, loop, roa, limit: float):
    """The sampled-data row, evaluated whole (run in a child process by verify): ("ok",
    (Requirement, data)) or ("error", reason)."""
    import numpy as np

    from ..analysis.roa.falsification import falsify_sampled_certificate
    from ..analysis.roa.sampled import (
        SampledLoopSimulator,
        certify_sampled_roa,
        sampled_recoverable_tilt,
        sampled_volume_fraction,
    )

    name = SAMPLED_ROA_NAME
    started = time.perf_counter()
    try:
        cert = certify_sampled_roa(params, loop)
        found = falsify_sampled_certificate(params, cert, budget=roa.falsification_budget,
                                            trajectories=5 * roa.falsification_trajectories,
                                            seed=roa.seed)
        sim = SampledLoopSimulator(params, loop)
        rng = np.random.default_rng(roa.seed)
        starts = cert.sample(roa.samples, rng)
        decreasing = [bool(cert.value(sim.step(z))[0] < cert.value(z)[0]) for z in starts]
        simulated = sampled_recoverable_tilt(params, loop, steps=12)
        volume = (sampled_volume_fraction(params, cert, roa.volume_samples, seed=roa.seed)
                  if roa.volume_samples else None)
    except (RuntimeError, ValueError, ArithmeticError) as err:
        return "error", str(err).splitlines()[0] if str(err) else err.__class__.__name__
    tilt = math.degrees(cert.certified_tilt)
    ratio = cert.certified_tilt / simulated if simulated else 0.0
    row_data = {**cert.to_dict(), "simulated_tilt_deg": math.degrees(simulated), "ratio": ratio,
                "samples": len(starts), "samples_decreasing_in_simulation": int(sum(decreasing)),
                "volume": volume.to_dict() if volume else None, "falsification": found.to_dict()}
    ok = (tilt >= limit and all(decreasing) and not found.counterexample
          and (volume is None or volume.certified_diverging == 0))
    volume_text = (f"{volume.fraction:.3f} of the sampled loop's simulated region in the box "
                   f"+-({', '.join(f'{b:.3g}' for b in volume.box)}) is certified "
                   f"({volume.samples} Sobol samples)" if volume else
                   "volume not measured (roa.volume_samples: 0)")
    sat = (f"input saturated at {loop.u_max:.3g} rad/s" if loop.u_max else
           "no input saturation")
    falsified = ("a falsification search FOUND a counterexample" if found.counterexample else
                 f"a falsification search found no counterexample ({found.evaluations} "
                 f"evaluations, worst change of V over a period "
                 f"{found.worst_decrease:.3g} of V)")
    return "ok", (Requirement(
        name, f"{tilt:.2f} deg", f">= {limit:g} deg", ok,
        f"proved: {cert.statement}; the {loop.kind} at {1 / loop.period:.4g} Hz with "
        f"{loop.delay} sample(s) of compute delay ({loop.n - 4} controller states); {sat}; "
        f"V decreased over one period in Drake's simulation of the "
        f"sampled loop from {sum(decreasing)}/{len(decreasing)} sampled states of the set; "
        f"simulated boundary from rest {math.degrees(simulated):.1f} deg (ratio {ratio:.2f}); "
        f"{volume_text}; {falsified}; the set found by {cert.method}, certificate "
        f"{cert.seconds:.1f} s, {cert.solves} SDPs",
        time.perf_counter() - started, section="region of attraction", key="min_certified_tilt_deg",
        sentence=roa_sentence("sampled-data loop (as the firmware samples it)", tilt, limit,
                              len(decreasing) - sum(decreasing), len(decreasing),
                              found.counterexample, volume.certified_diverging if volume else 0,
                              converge="decrease V over a period")), row_data)


def roa_sentence(loop: str, tilt: float, limit: float, failing: int, samples: int,
                 counterexample, diverging: int, converge: str = "converge") -> str:
    """Why a region-of-attraction row fails, in one sentence."""
    reasons = []
    if tilt < limit:
        reasons.append(f"its certified tilt is {tilt:.3g} deg, below the required {limit:g} deg")
    if failing:
        reasons.append(f"{failing} of {samples} sampled states of the certified set do not "
                       f"{converge} in simulation")
    if counterexample:
        reasons.append("a falsification search found a state of the set that is not attracted")
    if diverging:
        reasons.append(f"{diverging} certified volume samples diverge in simulation")
    return f"The {loop} fails: " + "; ".join(reasons or ["see its detail"]) + "."


def _point_text(values: dict) -> str:
    """A parameter point in words: ``robot.l = 0.0921, servo.K = 0.9``."""
    return ", ".join(f"{k} = {v:.4g}" for k, v in values.items()) or "the nominal point"