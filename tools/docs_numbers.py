"""Result numbers of docs/verification.md, docs/robustness.md, docs/modeling.md,
docs/controllers.md and README.md, computed (``make docs`` checks them).

Each block between ``<!-- NAME -->`` and ``<!-- /NAME -->`` in a docs file is the output of
one function here; ``python tools/docs_numbers.py`` rewrites them, ``--check`` exits 1 when a
block differs from what the code computes now (tests/test_docs.py does the same).

    python tools/docs_numbers.py [--check]
"""

from __future__ import annotations

import argparse
import functools
import math
import re
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
SPEC = REPO / "examples" / "specs" / "paper_lqr4.yaml"
HINF = REPO / "examples" / "controllers" / "hinf_mixsyn.yaml"

#: The table's rows: (model, loop-breaking point, the name shown).
ROWS = (("ideal", "plant input", "plant input (u)"),
        ("ideal", "sensor phi_dot", "sensor phi_dot"),
        ("ideal", "sensor theta", "sensor theta"),
        ("ideal", "sensor theta_dot", "sensor theta_dot"),
        ("as_run", "plant input", "plant input (voltage)"),
        ("as_run", "controller output", "controller output (u)"),
        ("as_run", "sensor phi_dot", "sensor phi_dot"),
        ("as_run", "sensor theta", "sensor theta"),
        ("as_run", "sensor theta_dot", "sensor theta_dot"))


def _g(x: float, digits: int = 3) -> str:
    """``digits`` significant digits, trailing zeros kept (5.00, 95.4, 206)."""
    if not math.isfinite(x):
        return "unbounded"
    text = f"{x:#.{digits}g}"
    return text[:-1] if text.endswith(".") else text


def _w(w: float) -> str:
    """A frequency [rad/s] as a table shows it."""
    if not math.isfinite(w):
        return "infinity"
    return f"{w:.0f}" if w >= 10 else _g(w, 2)


@functools.lru_cache(maxsize=None)  # (several blocks read the same margins)
def _reports(settling_band: float | None = None) -> dict:
    """The margins of both models, as verify computes them (at the 2 % PI reading when
    ``settling_band`` is given)."""
    from edubal_drake.analysis.margins import analyse_controller_margins
    from edubal_drake.verify import load_spec
    from edubal_drake.verify.checks import spec_params

    spec = load_spec(SPEC)
    params = spec_params(spec)
    designed = spec.designed
    if settling_band is not None:
        from edubal_drake.controllers import design_controller
        from edubal_drake.params import replace

        params = replace(params, **{"pi_design.settling_band": settling_band})
        designed = design_controller(spec.controller, params)
    return analyse_controller_margins(params, designed)


def margins_table() -> str:
    """The paper LQR-4 (paper_lqr4.yaml) at every point of both models, and what it means."""
    r = _reports()
    lines = ["| point | model | GM lower | GM upper | PM [deg] at [rad/s] | delay margin | "
             "disk at [rad/s] |", "|---|---|---|---|---|---|---|"]
    for model, point, shown in ROWS:
        m = r[model].loop(point)
        lines.append(
            f"| {shown} | {model.replace('_', '-')} | {m.gain_margin_lower:.3f} | "
            f"{_g(m.gain_margin_upper)} | {_g(m.phase_margin_deg)} at "
            f"{m.phase_crossover_frequency:.0f} | {_g(m.delay_margin_s * 1e3)} ms | "
            f"{m.disk_margin:.3f} at {_w(m.disk_margin_frequency)} |")
    ideal, run = r["ideal"], r["as_run"]
    phi_i, phi_r = ideal.loop("sensor phi"), run.loop("sensor phi")
    lines += ["", f"(`sensor phi`: no gain reduction destabilizes; upper {_g(phi_i.gain_margin_upper)}"
              f" ideal, {_g(phi_r.gain_margin_upper)} as run.) All four controller inputs "
              f"perturbed at once: a multi-loop disk margin of "
              f"{ideal.multiloop_disk_margin:.3f} ideal (at "
              f"{_w(ideal.multiloop_disk_margin_frequency)} rad/s), "
              f"{run.multiloop_disk_margin:.3f} as run (at "
              f"{_w(run.multiloop_disk_margin_frequency)} rad/s). As it runs, the loop "
              f"tolerates {_g(run.loop('controller output').gain_margin_upper)}x of gain at the "
              f"wheel-speed reference ({_g(run.loop('plant input').gain_margin_upper)}x at the "
              f"motor voltage) where the ideal model promises "
              f"{_g(ideal.loop('plant input').gain_margin_upper)}x, a pitch-rate gain increase "
              f"of {_g(run.loop('sensor theta_dot').gain_margin_upper)}x (ideal "
              f"{_g(ideal.loop('sensor theta_dot').gain_margin_upper)}x) and "
              f"{_g(run.loop('sensor theta_dot').delay_margin_s * 1e3)} ms of extra delay on "
              f"the gyro path (ideal {_g(ideal.loop('sensor theta_dot').delay_margin_s * 1e3)}"
              f" ms); the wheel-speed sensor path takes "
              f"{_g(run.loop('sensor phi_dot').delay_margin_s * 1e3)} ms (ideal "
              f"{_g(ideal.loop('sensor phi_dot').delay_margin_s * 1e3)} ms)."]
    return "\n".join(lines) + "\n"


def _ms(seconds: float) -> str:
    """A delay as README's prose says it: two significant digits, whole milliseconds above 10."""
    ms = seconds * 1e3
    return f"{ms:.0f}" if math.isfinite(ms) and ms >= 10 else _g(ms, 2)


def readme_summary() -> str:
    """README's sentence on what the paper LQR keeps as it runs."""
    r = _reports()
    ideal, run = r["ideal"], r["as_run"]
    return (f"As the firmware runs it, the paper's LQR keeps far less margin than its model "
            f"promises:\n{_g(run.loop('controller output').gain_margin_upper, 2)}x of gain "
            f"at the wheel-speed reference instead of "
            f"{_g(ideal.loop('plant input').gain_margin_upper, 2)}x, "
            f"{_ms(run.loop('sensor theta_dot').delay_margin_s)} ms of extra delay on the\n"
            f"pitch-rate path instead of {_ms(ideal.loop('sensor theta_dot').delay_margin_s)} ms, "
            f"{_ms(run.loop('sensor phi_dot').delay_margin_s)} ms at the wheel-speed sensor "
            f"instead of\n{_ms(ideal.loop('sensor phi_dot').delay_margin_s)} ms "
            f"([docs/verification.md](docs/verification.md)).\n")


def _digits4(text: str) -> str:
    """A computed value as README shows it: as computed up to 4 significant digits, else
    rounded to 4 (trailing zeros kept: -90.20)."""
    x = float(text)
    if len(text.lstrip("-").replace(".", "").lstrip("0")) <= 4:
        return text
    out = f"{x:#.4g}"
    return out[:-1] if out.endswith(".") else out


@functools.lru_cache(maxsize=None)
def _reproduction():
    """`edubal paper`'s reproduction (several blocks read it)."""
    from edubal_drake.analysis.reproduce import reproduce

    return reproduce()


def readme_reproduce() -> str:
    """README's reproduction table (the rows of `edubal paper`, grouped)."""
    rows = {row.quantity.split(" (")[0]: row for row in _reproduction().rows}
    order = ("match", "within parameter rounding")

    def verdict(keys):
        found = {rows[k].verdict for k in keys}
        return " / ".join([v for v in order if v in found]
                          + sorted(found.difference(order)))

    def vector(prefix, n, column):
        keys = [f"{prefix}[{i}]" for i in range(n)]
        cells = [getattr(rows[k], column) for k in keys]
        return "(" + ", ".join(c if column == "paper" else _digits4(c) for c in cells) + ")"

    g = ["G(s) numerator s^2", "G(s) numerator s^0", "G(s) denominator s^3",
         "G(s) denominator s^2", "G(s) denominator s^1"]

    def transfer(column):
        n2, n0, d3, d2, d1 = (getattr(rows[k], column) if column == "paper"
                              else _digits4(getattr(rows[k], column)) for k in g)
        return f"({n2} s^2 + {n0}) / (s^4 + {d3} s^3 + {d2} s^2 + {d1} s)"

    tilt = rows["equilibrium tilt [deg]"]
    lines = ["| quantity | paper | computed (Drake) | verdict |", "|---|---|---|---|"]
    for name, prefix, n in (("K_LQR,4x4", "K_LQR,4x4", 4), ("K_LQR,3x3", "K_LQR,3x3", 3)):
        lines.append(f"| {name} | {vector(prefix, n, 'paper')} | {vector(prefix, n, 'computed')}"
                     f" | {verdict([f'{prefix}[{i}]' for i in range(n)])} |")
    lines.append(f"| G(s) | {transfer('paper')} | {transfer('computed')} | {verdict(g)} |")
    lines.append(f"| equilibrium tilt | {tilt.paper} deg | {_digits4(tilt.computed)} deg (from "
                 f"the URDF's COM) | {tilt.verdict} |")
    return "\n".join(lines) + "\n"


def critical_gain() -> str:
    """docs/modeling.md: the P loop's critical gain, ours (python-control's gain margin of our
    G(s)) against the Routh-Hurwitz closed form on the paper's printed G(s)."""
    from edubal_drake.analysis.reproduce import printed_critical_gain

    # (indented as the list item it stands in, its closing marker too)
    return (f"   Ours is {_reproduction().computation.critical_gain:.4f}, the printed G(s)'s "
            f"{printed_critical_gain():.4f}.\n   ")


def pi_design() -> str:
    """docs/modeling.md: the PI speed loop's pole placement (beside it the time constant a 2 %
    reading of "settled" would give)."""
    from edubal_drake.design import motor_pi_for
    from edubal_drake.params import Params

    params = Params()
    pi, spec = motor_pi_for(params), params.pi_design
    # (indented as the list item it stands in, its closing marker too)
    return (f"   a 2 % band would give {spec.settling_time / -math.log(0.02):.3f} s. The second "
            f"pole follows from\n   `sqrt(p1 p2) = {spec.natural_frequency_max:g} rad/s` "
            f"(`{pi.poles[1]:.0f} 1/s`): `Kp = {pi.kp:.3f} V s/rad`, `Ki = {pi.ki:.2f} V/rad`,\n"
            f"   zero at `{pi.zero:.1f} 1/s`, static gain {pi.dc_gain:.0f}.\n   ")


def servo_table() -> str:
    """docs/modeling.md: 63 % of a 5 rad/s wheel-speed step, the firmware's PI in Drake, the
    continuous PI on G_EM and the paper's first-order servo (analysis/servo_step.py's runs)."""
    from edubal_drake.analysis.servo_response import (
        continuous_pi_step,
        first_order_step,
        rise_time,
        wheel_servo_step,
    )
    from edubal_drake.params import Params

    params = Params()
    run = wheel_servo_step(params, step=5.0)
    rows = ((f"the firmware's PI at {params.firmware.pi_rate_hz / 1000:g} kHz with the "
             f"{params.firmware.speed_filter_hz:g} Hz speed filter, free wheel (Drake)", run.speed),
            ("the same PI on `G_EM`, continuous (python-control)",
             continuous_pi_step(params, run.t, step=5.0)),
            ("the paper's first-order servo", first_order_step(params, run.t, step=5.0)))
    lines = ["   | servo | 63 % of a 5 rad/s step |", "   |---|---|"]
    for i, (name, speed) in enumerate(rows):
        ms = f"{rise_time(run.t, speed, 5.0) * 1e3:.0f} ms"
        if i == 2:
            ms += f" (`t_EM` = {params.servo.t_em * 1e3:.1f} ms)"
        lines.append(f"   | {name} | {ms} |")
    return "\n".join(lines) + "\n   "


def two_percent_pi() -> str:
    """The as-run margins with the 2 % reading of the PI specification."""
    from edubal_drake.design import design_motor_pi
    from edubal_drake.params import Params

    params = Params()
    params.pi_design.settling_band = 0.02
    kp = design_motor_pi(params.motor, params.pi_design).kp
    run = _reports(settling_band=0.02)["as_run"]
    return (f"with the 2 % reading of the PI specification (dominant pole at "
            f"{_g(-math.log(0.02) / params.pi_design.settling_time, 2)} 1/s, `Kp = "
            f"{kp:.2f}`, the repository's design before) the as-run upper gain margins "
            f"fall to {run.loop('plant input').gain_margin_upper:.2f} at the voltage and "
            f"{run.loop('sensor theta_dot').gain_margin_upper:.2f} at the pitch rate, and the "
            f"phase margins to {run.loop('plant input').phase_margin_deg:.0f} deg at the "
            f"voltage and {run.loop('sensor phi_dot').phase_margin_deg:.0f} deg at the "
            f"wheel-speed sensor.\n")


def roa_box() -> str:
    """The continuous certificate of the paper's continuous LQR: the box optimum (what
    verify runs) beside the alternation, against the simulated recoverable tilt."""
    import numpy as np

    from edubal_drake.analysis.roa.continuous import ClosedLoopSimulator
    from edubal_drake.analysis.roa.polytopic import certify_roa_box, certify_roa_polytopic
    from edubal_drake.controllers import ControllerConfig, design_controller
    from edubal_drake.params import Params

    params = Params()
    K = design_controller(ControllerConfig(type="lqr4", design="continuous"),
                          params).state_feedback
    lines = ["| | box optimum (verify) | alternation | simulated tilt | ratio | SDPs | "
             "under a 1e-9 change of K |", "|---|---|---|---|---|---|---|"]
    for saturation in (True, False):
        box = certify_roa_box(params, K, saturation=saturation)
        old = certify_roa_polytopic(params, K, saturation=saturation)
        moved = [certify_roa_box(params, np.asarray(K) * (1 + d), saturation=saturation)
                 for d in (1e-9, -1e-9)]
        alt = [certify_roa_polytopic(params, np.asarray(K) * (1 + d), saturation=saturation)
               for d in (1e-9, -1e-9)]
        sim = ClosedLoopSimulator(params, box.K, box.u_max).boundary_along(
            [0, 0, 1, 0], limit=math.pi / 2 - 1e-3)
        spread = max(abs(c.certified_tilt - box.certified_tilt) for c in moved)
        spread_old = max(abs(c.certified_tilt - old.certified_tilt) for c in alt)
        what = f"saturated at {box.u_max:.3g} rad/s" if saturation else "no saturation"
        lines.append(f"| {what} | {math.degrees(box.certified_tilt):.1f} deg | "
                     f"{math.degrees(old.certified_tilt):.1f} deg | {math.degrees(sim):.1f} deg | "
                     f"{box.certified_tilt / sim:.2f} | {box.solves} | box "
                     f"{math.degrees(spread):.2g} deg, alternation "
                     f"{math.degrees(spread_old):.2g} deg |")
    return "\n".join(lines) + "\n"


def roa_sampled() -> str:
    """The sampled-data certificate of the paper spec's loop (200 Hz, one sample of delay)
    against the sampled loop's recoverable tilt (runs to convergence)."""
    from edubal_drake.analysis.roa.sampled import (
        certify_sampled_roa,
        sampled_loop,
        sampled_recoverable_tilt,
    )
    from edubal_drake.verify import load_spec
    from edubal_drake.verify.checks import spec_params

    spec = load_spec(SPEC)
    params = spec_params(spec)
    lines = ["| sampled-data, 200 Hz, 1 sample of delay | certified tilt | recoverable tilt "
             "(sampled loop, runs to convergence) | ratio | SDPs |", "|---|---|---|---|---|"]
    for saturation in (True, False):
        loop = sampled_loop(params, spec.designed, saturation=saturation)
        cert = certify_sampled_roa(params, loop)
        sim = sampled_recoverable_tilt(params, loop, steps=12)
        what = f"saturated at {loop.u_max:.3g} rad/s" if saturation else "no saturation"
        lines.append(f"| {what} | {math.degrees(cert.certified_tilt):.1f} deg | "
                     f"{math.degrees(sim):.1f} deg | {cert.certified_tilt / sim:.2f} | "
                     f"{cert.solves} |")
    return "\n".join(lines) + "\n"


def robust_upper() -> str:
    """The robust stability margin's upper bound over the paper spec's box, both models, for
    the paper LQR and the H-infinity example (examples/controllers/hinf_mixsyn.yaml): the
    destabilizing robot nearest the centre and its critical mode (deterministic: seeded rays,
    fixed bisections; the lower bounds depend on the effort and are not here)."""
    from edubal_drake.analysis.models.as_run import as_run_model
    from edubal_drake.analysis.robust.certificate import destabilizing_point
    from edubal_drake.analysis.robust.families import IDEAL_KEYS, AsRunFamily, IdealFamily
    from edubal_drake.analysis.robust.sampled import AS_RUN_KEYS
    from edubal_drake.controllers import design_controller, load_controller
    from edubal_drake.verify import load_spec
    from edubal_drake.verify.checks import spec_params
    from edubal_drake.verify.spec import spec_uncertainty

    spec = load_spec(SPEC)
    params = spec_params(spec)
    box = spec_uncertainty(spec)
    lines = ["| controller | model | keys | upper bound (box scales) | destabilizing robot | "
             "critical mode |", "|---|---|---|---|---|---|"]
    for title, designed in (("paper LQR", spec.designed),
                            ("H-infinity example", design_controller(load_controller(HINF), params))):
        families = {"ideal": IdealFamily(params, [u for u in box if u.key in IDEAL_KEYS], designed),
                    "as_run": AsRunFamily(params, [u for u in box if u.key in AS_RUN_KEYS],
                                          as_run_model(params, designed))}
        for name, family in families.items():
            d = destabilizing_point(family)
            if d is None:
                lines.append(f"| {title} | {name} | {', '.join(family.keys)} | none found | - | - |")
                continue
            robot = ", ".join(f"{k} = {_g(v)}" for k, v in d.values.items())
            w = d.mode["frequency_rad_s"]
            lines.append(f"| {title} | {name} | {', '.join(family.keys)} | {_g(d.scale)} | {robot} | "
                         f"{_w(w)} rad/s ({_g(w / (2 * math.pi), 2)} Hz) |")
    return "\n".join(lines) + "\n"


def hinf_example() -> str:
    """What the H-infinity example's design reaches, and the classic problem's cancellation."""
    from edubal_drake.controllers import Hinf, load_controller
    from edubal_drake.params import Params

    config = load_controller(HINF)
    design = config.outer_design(Params())
    classic = Hinf(Wd=None, pole_shift=1e-3).outer_design(Params())
    met = "its weights are met" if design["gamma"] <= 1 else "its weights are not met"
    removed = design["residualized_modes"]
    return (f"The example reaches gamma = {_g(design['gamma'])} ({met}); its outer "
            f"law has {design['outer'].nstates} states after {removed} far "
            f"mode{' was' if removed == 1 else 's were'} residualized, and the slowest mode of its "
            f"continuous loop decays at "
            f"{_g(design['slowest_decay_rate'])} 1/s. The classic problem (`Wd: null`, "
            f"`pole_shift: 0.001`) reaches gamma = {_g(classic['gamma'])} but leaves a mode "
            f"decaying at {_g(classic['slowest_decay_rate'], 2)} 1/s.\n")


#: docs file -> the blocks in it and the function of each.
BLOCKS = {"docs/verification.md": {"margins-table": margins_table,
                                   "two-percent-pi": two_percent_pi, "roa-box": roa_box,
                                   "roa-sampled": roa_sampled},
          "docs/robustness.md": {"robust-upper": robust_upper},
          "README.md": {"readme-reproduce": readme_reproduce, "readme-summary": readme_summary},
          "docs/modeling.md": {"critical-gain": critical_gain, "pi-design": pi_design,
                               "servo-table": servo_table},
          "docs/controllers.md": {"hinf-example": hinf_example}}


def render(path: str, text: str) -> str:
    """``text`` (the file at ``path``) with every block rewritten."""
    for name, make in BLOCKS[path].items():
        pattern = re.compile(rf"<!-- {name} -->\n.*?<!-- /{name} -->", re.S)
        if not pattern.search(text):
            raise SystemExit(f"{path}: no <!-- {name} --> block")
        body = make()
        text = pattern.sub(lambda _: f"<!-- {name} -->\n{body}<!-- /{name} -->", text)
    return text


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true",
                        help="exit 1 when a block differs from the code's numbers")
    args = parser.parse_args(argv)
    stale = []
    for path in BLOCKS:
        file = REPO / path
        old = file.read_text()
        new = render(path, old)
        if new != old:
            stale.append(path)
            if not args.check:
                file.write_text(new)
    if args.check and stale:
        print(f"docs_numbers: stale numbers in {', '.join(stale)}; run python "
              "tools/docs_numbers.py", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
