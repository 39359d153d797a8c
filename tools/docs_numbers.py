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
    """docs/modeling.md: the PI speed loop's pole placement (the dominant pole against the
    paper's `t_EM`, beside it the time constant a 2 % reading of "settled" would give)."""
    from edubal_drake.design import motor_pi_for
    from edubal_drake.params import Params

    params = Params()
    pi, spec, t_em = motor_pi_for(params), params.pi_design, params.servo.t_em
    off = abs(pi.dominant_time_constant - t_em) / t_em
    # (indented as the list item it stands in, its closing marker too)
    constants = -math.log(spec.settling_band)
    words = {3: "three", 4: "four", 5: "five", 6: "six"}
    return (f"   We read \"settled\" as {words.get(round(constants), f'{constants:.3g}')} time "
            f"constants\n   (band `e^-{constants:.3g}`, `pi_design.settling_band`): the dominant "
            f"pole is then\n"
            f"   `{-constants:.3g} / {spec.settling_time:g} = {pi.poles[0]:.3g} "
            f"1/s`, i.e. the paper's `t_EM` to {off * 100:.1f} % (`1/{t_em:g} = {1 / t_em:.2f}`);\n"
            f"   a 2 % band would give {spec.settling_time / -math.log(0.02):.3f} s. The second "
            f"pole follows from\n   `sqrt(p1 p2) = {spec.natural_frequency_max:g} rad/s` "
            f"(`{pi.poles[1]:.0f} 1/s`): `Kp = {pi.kp:.3f} V s/rad`, `Ki = {pi.ki:.2f} V/rad`,\n"
            f"   zero at `{pi.zero:.1f} 1/s`, static gain {pi.dc_gain:.0f}.\n   ")


@functools.lru_cache(maxsize=None)
def _servo_step():
    """The firmware's PI answering a 5 rad/s wheel-speed step in Drake (two blocks read it)."""
    from edubal_drake.analysis.servo_response import wheel_servo_step
    from edubal_drake.params import Params

    return wheel_servo_step(Params(), step=5.0)


def readme_servo() -> str:
    """README's sentence on the paper's servo: its `t_EM` the dominant pole of its own PI
    design, and how much faster than `t_EM` that PI loop answers a speed step."""
    from edubal_drake.analysis.servo_response import rise_time
    from edubal_drake.design import motor_pi_for
    from edubal_drake.params import Params

    params = Params()
    t_em, pi, run = params.servo.t_em, motor_pi_for(params), _servo_step()
    rise = rise_time(run.t, run.speed, 5.0)
    return (f"The paper's servo time constant `t_EM = {t_em:g} s` is the dominant pole of its "
            f"own PI design (to\n{abs(pi.dominant_time_constant - t_em) / t_em * 100:.1f} %), but that "
            f"PI loop answers a speed step {t_em / rise:.0f} times faster than `t_EM` says "
            f"(63 % in\n{rise * 1e3:.0f} ms against {t_em * 1e3:.1f} ms): the robot runs the PI "
            f"loop, the first-order servo is the paper's\napproximation of it\n")


def servo_table() -> str:
    """docs/modeling.md: 63 % of a 5 rad/s wheel-speed step, the firmware's PI in Drake, the
    continuous PI on G_EM and the paper's first-order servo (analysis/servo_step.py's runs)."""
    from edubal_drake.analysis.servo_response import (
        continuous_pi_step,
        first_order_step,
        rise_time,
    )
    from edubal_drake.params import Params

    params = Params()
    run = _servo_step()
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


#: The loop gains at the voltage at which the full diagram's growth rates of docs/verification.md
#: were measured (the simulation's side is a measurement there, this is the model's side).
MEASURED_VOLTAGE_GAINS = (1.40, 1.52)


def _mode(loop, c: float, near_hz: float | None = None) -> tuple[float, float]:
    """(growth rate [1/s], frequency [Hz]) of the loop's least damped oscillating mode with the
    gain ``c`` at the cut; only modes within 20 % of ``near_hz`` when given."""
    import numpy as np

    from edubal_drake.analysis.margins import _closed  # the margins' own closed loop

    eig = np.linalg.eigvals(_closed(loop, c))
    hz = np.abs(np.angle(eig)) / (2 * math.pi * loop.dt)
    keep = np.abs(np.angle(eig)) > 1e-4
    if near_hz is not None:
        keep &= np.abs(hz - near_hz) < 0.2 * near_hz
    i = np.flatnonzero(keep)[np.argmax(np.abs(eig[keep]))]
    return math.log(abs(eig[i])) / loop.dt, float(hz[i])


def as_run_validation() -> str:
    """docs/verification.md: the as-run model's side of its validation by simulation (the
    paper's continuous LQR with a sample of delay, as tests/test_as_run.py simulates it): the
    upper gain edges and their critical mode, that mode's rate at the gains the simulation was
    measured at, the lower edge's slow mode and its rate at 0.95x and 1.05x of the edge. (The
    linear model is the same with the noise, backlash and voltage limit the simulation turns
    off.)"""
    from edubal_drake.analysis.margins import broken_loop_margins
    from edubal_drake.analysis.models.as_run import as_run_model
    from edubal_drake.controllers import ControllerConfig, design_controller
    from edubal_drake.params import Params

    params = Params()
    config = ControllerConfig(type="lqr4", design="continuous", delay_samples=1)
    model = as_run_model(params, design_controller(config, params))
    output, voltage = model.broken("controller output"), model.broken("plant input")
    m_out, m_volt = broken_loop_margins(output), broken_loop_margins(voltage)
    _, f_out = _mode(output, m_out.gain_margin_upper)
    _, f_volt = _mode(voltage, m_volt.gain_margin_upper)
    rates = [_mode(voltage, c, f_volt)[0] for c in MEASURED_VOLTAGE_GAINS]
    low = m_out.gain_margin_lower
    _, f_slow = _mode(output, low)
    slow = [_mode(output, s * low)[0] for s in (0.95, 1.05)]
    # (indented as the list item it stands in, its closing marker too)
    return (f"  For the paper's continuous gains the model's upper edges are "
            f"{m_out.gain_margin_upper:.2f} at the controller output and "
            f"{m_volt.gain_margin_upper:.2f} at the voltage, the critical mode at "
            f"{f_out:.0f} Hz and {f_volt:.0f} Hz; at {MEASURED_VOLTAGE_GAINS[0]:.2f}x and "
            f"{MEASURED_VOLTAGE_GAINS[1]:.2f}x of the nominal gain at the voltage that mode's "
            f"rate is {rates[0]:+.1f} and {rates[1]:+.1f} 1/s in the model. The lower gain "
            f"margin at the controller output ({low:.3f}) is a slow mode "
            f"({2 * math.pi * f_slow:.1f} rad/s): the model's rate is {slow[0]:+.3f} 1/s at "
            f"0.95x of it, {slow[1]:+.3f} 1/s at 1.05x.\n  ")


def plant_side_memory() -> str:
    """docs/verification.md: the paper's discrete LQR (paper_lqr4.yaml) cut at its input with
    the delay memory on the plant side (the delay-augmented design model) against the cut
    after the memory (the ideal model's plant input, what the margins table shows)."""
    import numpy as np

    from edubal_drake.analysis.margins import loop_margins
    from edubal_drake.design import delay_augment, zoh_discretize
    from edubal_drake.linearize import linearize_servo_plant
    from edubal_drake.verify import load_spec
    from edubal_drake.verify.checks import spec_params

    spec = load_spec(SPEC)
    designed = spec.designed
    model = linearize_servo_plant(spec_params(spec))
    A, B = zoh_discretize(np.asarray(model.A), np.asarray(model.B), designed.period)
    for _ in range(designed.delay_samples):
        A, B = delay_augment(A, B)
    augmented = loop_margins("plant input", A, B, designed.state_feedback, designed.period)
    after = _reports()["ideal"].loop("plant input")
    return (f"With the memory on the plant side, as in the augmented design model, the paper's "
            f"discrete LQR would show an upper gain margin of {augmented.gain_margin_upper:.0f}x "
            f"instead of {after.gain_margin_upper:.0f}x.\n")


#: Where the simulated boundary along theta stops: the robot has fallen.
FALL_LIMIT = math.pi / 2 - 1e-3
#: Issue 14's targets of the certified / simulated tilt (benchmarks/run.py's bench_roa).
ROA_TARGETS = {True: 0.6, False: 0.5}


@functools.lru_cache(maxsize=None)
def _roa_continuous(saturation: bool):
    """The paper's continuous LQR (parameters, K), its box optimum and alternation and the
    simulated tilt along theta (roa-box and roa-bench read them)."""
    from edubal_drake.analysis.roa.continuous import ClosedLoopSimulator
    from edubal_drake.analysis.roa.polytopic import certify_roa_box, certify_roa_polytopic
    from edubal_drake.controllers import ControllerConfig, design_controller
    from edubal_drake.params import Params

    params = Params()
    K = design_controller(ControllerConfig(type="lqr4", design="continuous"),
                          params).state_feedback
    box = certify_roa_box(params, K, saturation=saturation)
    old = certify_roa_polytopic(params, K, saturation=saturation)
    sim = ClosedLoopSimulator(params, box.K, box.u_max).boundary_along(
        [0, 0, 1, 0], limit=FALL_LIMIT)
    return params, K, box, old, sim


def roa_bench() -> str:
    """docs/verification.md: the deterministic columns of the continuous certificate's bench
    (the alternation, what `make bench` and `make roa` run): certified against simulated tilt,
    the share of the simulated region of attraction it covers (512 Sobol samples), its SDPs."""
    from edubal_drake.analysis.roa.continuous import simulated_volume_fraction

    lines = ["| polytopic alternation | certified tilt | simulated tilt | ratio (target) | "
             "volume share | converging samples | SDPs |", "|---|---|---|---|---|---|---|"]
    for saturation in (True, False):
        params, _, _, old, sim = _roa_continuous(saturation)
        volume = simulated_volume_fraction(params, old, samples=512)
        what = f"saturated at {old.u_max:.3g} rad/s" if saturation else "no saturation"
        fell = (f" (the {math.degrees(FALL_LIMIT):.0f} deg fall limit)"
                if sim >= FALL_LIMIT - 1e-6 else "")
        lines.append(f"| {what} | {math.degrees(old.certified_tilt):.1f} deg | "
                     f"{math.degrees(sim):.1f} deg{fell} | {old.certified_tilt / sim:.2f} "
                     f"({ROA_TARGETS[saturation]:g}) | {volume.fraction:.2f} | {volume.converging} of "
                     f"{volume.samples} | {old.solves} |")
    return "\n".join(lines) + "\n"


def backlash_table() -> str:
    """docs/verification.md: the gear loop's limit cycles predicted by harmonic balance, motor-
    and load-side encoder (the simulation beside it is a measurement there)."""
    from edubal_drake.analysis.backlash import gear_loop, predict_limit_cycles
    from edubal_drake.params import Params

    lines = ["| encoder | predicted (harmonic balance) |", "|---|---|"]
    for encoder, what in (("motor", "motor side (the station's)"),
                          ("load", "load side (non-collocated variant)")):
        loop = gear_loop(Params(), encoder=encoder)
        cycles = predict_limit_cycles(loop)
        text = "; ".join(f"{c.frequency_hz:.1f} Hz, twist amplitude {c.twist_amplitude * 1e3:.2f} "
                         f"mrad (half gap {loop.half_gap * 1e3:.2f}), "
                         f"{'stable' if c.stable else 'unstable'}" for c in cycles)
        text = text or "no cycle: the equivalent loop is stable for every contact gain"
        lines.append(f"| {what} | {text} |")
    return "\n".join(lines) + "\n"


def roa_box() -> str:
    """The continuous certificate of the paper's continuous LQR: the box optimum (what
    verify runs) beside the alternation, against the simulated recoverable tilt."""
    import numpy as np

    from edubal_drake.analysis.roa.polytopic import certify_roa_box, certify_roa_polytopic

    lines = ["| | box optimum (verify) | alternation | simulated tilt | ratio | SDPs | "
             "under a 1e-9 change of K |", "|---|---|---|---|---|---|---|"]
    for saturation in (True, False):
        params, K, box, old, sim = _roa_continuous(saturation)
        moved = [certify_roa_box(params, np.asarray(K) * (1 + d), saturation=saturation)
                 for d in (1e-9, -1e-9)]
        alt = [certify_roa_polytopic(params, np.asarray(K) * (1 + d), saturation=saturation)
               for d in (1e-9, -1e-9)]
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
BLOCKS = {"docs/verification.md": {"as-run-validation": as_run_validation,
                                   "plant-side-memory": plant_side_memory,
                                   "margins-table": margins_table,
                                   "two-percent-pi": two_percent_pi, "roa-box": roa_box,
                                   "roa-bench": roa_bench, "roa-sampled": roa_sampled,
                                   "backlash-table": backlash_table},
          "docs/robustness.md": {"robust-upper": robust_upper},
          "README.md": {"readme-reproduce": readme_reproduce, "readme-servo": readme_servo,
                        "readme-summary": readme_summary},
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


def stale_blocks(names=None) -> list[str]:
    """The blocks (all, or those named) whose text in their docs file differs from what the
    code computes now, as "path: name"."""
    stale = []
    for path, blocks in BLOCKS.items():
        text = (REPO / path).read_text()
        for name, make in blocks.items():
            if names is not None and name not in names:
                continue
            found = re.search(rf"<!-- {name} -->\n(.*?)<!-- /{name} -->", text, re.S)
            if found is None or found.group(1) != make():
                stale.append(f"{path}: {name}")
    return stale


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
