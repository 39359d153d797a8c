"""Run every scenario and write its artefacts: OUT/scenarios/NAME.{html,csv,png} and a summary.

Usage::

    python analysis/run_scenarios.py [--out DIR] [--params FILE] [--no-html]

Exit 0 when every scenario passes, 1 otherwise.
"""

from __future__ import annotations

import json
import sys
import time

if __package__:  # python -m edubal_drake.studies.NAME (an installed package)
    from ._study import study_setup
else:  # python analysis/NAME.py
    from _study import study_setup

from edubal_drake.jsonout import strict_json
from edubal_drake.scenarios import SCENARIOS, run_scenario
from edubal_drake.viz.plots import plot_run
from edubal_drake.viz.recording import make_meshcat, save_html


def _arguments(parser) -> None:
    parser.add_argument("--no-html", action="store_true", help="skip the Meshcat recordings")


def main(argv: list[str] | None = None) -> int:
    args, params, folder = study_setup("run_scenarios", __doc__, argv, _arguments, "scenarios")
    summary, lines = {}, ["# Scenarios", "",
                          "| scenario | result | checks | tilt estimate RMS error | wall time |",
                          "|---|---|---|---|---|"]
    from edubal_drake.progress import bar

    for name, scenario in bar(list(SCENARIOS.items()), desc="scenarios", unit="scenario"):
        meshcat = None if args.no_html else make_meshcat()
        start = time.perf_counter()
        run = run_scenario(name, params, meshcat=meshcat)
        wall = time.perf_counter() - start
        if meshcat is not None:
            save_html(meshcat, folder / f"{name}.html")
        run.result.write_csv(folder / f"{name}.csv")
        plot_run(run.result, run.params, f"{name}: {scenario.description}", folder / f"{name}.png")
        errors = run.estimator_errors()
        summary[name] = {"passed": run.passed, "wall_time_s": wall, "estimator_rms": errors,
                         "checks": [c.__dict__ for c in run.checks]}
        detail = "<br>".join(f"{'pass' if c.passed else 'FAIL'}: {c.name} ({c.detail})"
                             for c in run.checks)
        lines.append(f"| {name} | {'PASS' if run.passed else 'FAIL'} | {detail} | "
                     f"{errors['tilt_deg']:.2f} deg | {wall:.1f} s |")
        print(f"{name:12s} {'PASS' if run.passed else 'FAIL'}  ({wall:.1f} s)")
    (folder / "summary.json").write_text(json.dumps(strict_json(summary), indent=2, allow_nan=False) + "\n")
    (folder / "summary.md").write_text("\n".join(lines) + "\n")
    print(f"wrote {folder}/")
    return 0 if all(s["passed"] for s in summary.values()) else 1


if __name__ == "__main__":
    sys.exit(main())
