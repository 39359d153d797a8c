"""Certified robust stability margins of a spec's controller over its uncertainty box.

For the ideal and the as-run model: the certified lower bound, the attained upper bound
(the destabilizing robot and its critical mode) and the gap, with the effort spent
(:mod:`edubal_drake.analysis.robust`); writes ``robust_margin.json`` into ``--out`` and
prints a Markdown table (docs/robustness.md quotes its lower bounds; its upper bounds are
computed there by tools/docs_numbers.py).

Usage::

    python analysis/robust_margin.py [--spec FILE] [--seconds S] [--out DIR]
"""

from __future__ import annotations

import json
import sys

if __package__:  # python -m edubal_drake.studies.NAME (an installed package)
    from ._study import study_setup, study_spec  # noqa: E402
else:  # python analysis/NAME.py
    from _study import study_setup, study_spec  # noqa: E402


def _arguments(parser) -> None:
    parser.add_argument("--spec", default=None, metavar="FILE",
                        help="the spec whose controller and box are analysed (default: the "
                             "shipped examples/specs/paper_lqr4.yaml)")
    parser.add_argument("--seconds", type=float, default=60.0, metavar="S",
                        help="effort per model, wall time (default 60)")


def main(argv: list[str] | None = None) -> int:
    args, _, out = study_setup("robust_margin", __doc__, argv, _arguments, with_params=False)
    from edubal_drake.analysis.models.as_run import as_run_model
    from edubal_drake.analysis.robust import robust_stability_margin
    from edubal_drake.analysis.robust.families import IDEAL_KEYS, AsRunFamily, IdealFamily
    from edubal_drake.analysis.robust.sampled import AS_RUN_KEYS

    args.spec, spec, params, designed, box = study_spec("robust_margin", args.spec, args.seconds)
    families = {"ideal": IdealFamily(params, [u for u in box if u.key in IDEAL_KEYS], designed),
                "as_run": AsRunFamily(params, [u for u in box if u.key in AS_RUN_KEYS],
                                      as_run_model(params, designed))}
    results = {}
    print("| model | keys | certified lower | upper (destabilizing) | critical mode | sub-boxes | s |")
    print("|---|---|---|---|---|---|---|")
    for name, family in families.items():
        r = robust_stability_margin(family, seconds=args.seconds)
        results[name] = r.to_dict()
        d = r.destabilizing
        upper = f"{r.upper:.4g}" if d is not None else "none found"
        mode = (f"{d.mode['frequency_rad_s']:.3g} rad/s, {d.mode['growth_rate_per_s']:.2g} 1/s"
                if d is not None else "-")
        boxes = r.certificate.boxes if r.certificate is not None else 0
        print(f"| {name} | {', '.join(r.keys)} | {r.lower:.3g} | {upper} | {mode} | {boxes} | "
              f"{r.seconds:.0f} |")
    (out / "robust_margin.json").write_text(json.dumps(
        {"spec": str(args.spec), "seconds_per_model": args.seconds, "models": results},
        indent=2, allow_nan=False) + "\n")
    print(f"wrote {out / 'robust_margin.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
