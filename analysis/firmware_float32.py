"""What float32 costs: the C firmware in float32 beside the same source in double, side by side.

For the example controllers the C firmware can run: the as-run margins (each loop-breaking
point's worst value over the points) linearized from the firmware's own code, and the paper
scenarios' verdicts and peak tilt, once with ``edubal_real`` = float (what a robot computes)
and once = double. Writes ``OUT/firmware_float32.{md,json}``; ``docs/firmware.md`` carries the
Markdown table (a test checks it is this script's output).

    python analysis/firmware_float32.py --out out
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

CONTROLLERS = ("paper_lqr4.yaml", "dlqr4_delay.yaml", "pid.yaml", "lqi_state_space.yaml",
               "lead_transfer_function.yaml")
SCENARIOS = ("paper-fig7", "push", "siso-step", "backlash")
CODES = ("c-double", "c")


def _margins(code: str, config) -> dict:
    from edubal_drake.analysis.margins import analyse_as_run_margins
    from edubal_drake.analysis.models.as_run import as_run_model
    from edubal_drake.controllers import design_controller
    from edubal_drake.params import Params

    params = Params()
    params.firmware.code = code
    designed = design_controller(config, params)
    report = analyse_as_run_margins(as_run_model(params, designed), designed)
    return {"gain_margin_upper_db": report.worst("gain_margin_upper_db"),
            "phase_margin_deg": report.worst("phase_margin_deg"),
            "delay_margin_ms": 1e3 * report.worst("delay_margin_s"),
            "disk_margin": report.worst("disk_margin")}


def _scenario(code: str, name: str) -> dict:
    from edubal_drake.params import Params
    from edubal_drake.scenarios import run_scenario

    params = Params()
    params.firmware.code = code
    run = run_scenario(name, params)
    theta = run.result.get("theta") - params.robot.equilibrium_tilt
    return {"passed": bool(run.passed), "peak_tilt_deg": math.degrees(float(np.max(np.abs(theta))))}


def compute(examples: Path) -> dict:
    """The comparison as data: margins by controller, scenarios by name, each by code."""
    from edubal_drake.controllers import load_controller

    margins = {name: {code: _margins(code, load_controller(examples / name)) for code in CODES}
               for name in CONTROLLERS}
    scenarios = {name: {code: _scenario(code, name) for code in CODES} for name in SCENARIOS}
    return {"margins": margins, "scenarios": scenarios}


def markdown(data: dict) -> str:
    """The two tables of docs/firmware.md."""
    lines = ["| controller | worst upper gain margin [dB] | phase margin [deg] | "
             "delay margin [ms] | disk margin |", "|---|---|---|---|---|"]
    for name, by_code in data["margins"].items():
        d, f = by_code["c-double"], by_code["c"]
        lines.append(f"| {Path(name).stem} | {d['gain_margin_upper_db']:.3f} / "
                     f"{f['gain_margin_upper_db']:.3f} | {d['phase_margin_deg']:.2f} / "
                     f"{f['phase_margin_deg']:.2f} | {d['delay_margin_ms']:.2f} / "
                     f"{f['delay_margin_ms']:.2f} | {d['disk_margin']:.4f} / "
                     f"{f['disk_margin']:.4f} |")
    lines += ["", "| scenario | verdict double / float32 | peak tilt from upright [deg] |",
              "|---|---|---|"]
    for name, by_code in data["scenarios"].items():
        d, f = by_code["c-double"], by_code["c"]
        verdict = "/".join("pass" if x["passed"] else "FAIL" for x in (d, f))
        lines.append(f"| {name} | {verdict} | {d['peak_tilt_deg']:.3f} / {f['peak_tilt_deg']:.3f} |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    try:  # installed: edubal_drake.studies; from the checkout: a script in analysis/
        from ._study import example_controllers, study_setup, write_study
    except ImportError:
        from _study import example_controllers, study_setup, write_study

    _, _, out = study_setup("firmware_float32", __doc__, argv, with_params=False)  # the paper's robot
    data = compute(example_controllers())
    write_study(out, "firmware_float32", data, markdown(data))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
