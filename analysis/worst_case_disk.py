"""Worst-case plant-input disk margins of a spec's controller over its uncertainty box.

On the ideal model, for the box scaled by each ``--scales`` value: the certified lower bound,
the attained upper bound (the worst robot, the peak frequency, the destabilizing gain-phase
factor), the gap and the effort spent (:func:`edubal_drake.analysis.robust.
worst_case_disk_margin`). Writes ``worst_case_disk.json`` and ``worst_case_disk.png`` (the disk
margin against the most important parameter across the box, the others at the worst robot,
with both bounds) into ``--out``, and prints a Markdown table (docs/robustness.md quotes it).

Usage::

    python analysis/worst_case_disk.py [--spec FILE] [--scales 0.05,0.25,1] [--seconds S] [--out DIR]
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
    parser.add_argument("--scales", default="0.05,0.25,1", metavar="K,K,...",
                        help="box scales about the centre (default 0.05,0.25,1)")
    parser.add_argument("--seconds", type=float, default=30.0, metavar="S",
                        help="effort per scale, wall time (default 30)")


def _figure(family, result, path) -> None:
    """The disk margin along the most important parameter, the others at the worst robot."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from edubal_drake.analysis.robust.worst_case import disk_margins_at

    key = next(iter(result.sensitivity)) if result.sensitivity else family.keys[0]
    i = family.keys.index(key)
    worst = np.array([result.point[k] for k in family.keys])
    lo = family.centre[i] - result.scale * family.half_width[i]
    hi = family.centre[i] + result.scale * family.half_width[i]
    xs = np.linspace(lo, hi, 81)
    points = np.repeat(worst[None], len(xs), axis=0)
    points[:, i] = xs
    alphas = disk_margins_at(family, points, result.skew)
    fig, ax = plt.subplots(figsize=(6.4, 4.0), dpi=150)
    ax.plot(xs, alphas, label="disk margin, other parameters at the worst robot")
    ax.axhline(result.upper, color="C3", ls="--", label=f"attained upper bound {result.upper:.3g}")
    ax.axhline(result.lower, color="C2", ls="-.", label=f"certified lower bound {result.lower:.3g}")
    from edubal_drake.params import parameter_ranges

    unit = parameter_ranges().get(key, ("", "Hz" if key == "controller.rate_hz" else "-"))[1]
    ax.set_xlabel(f"{key} [{unit or '-'}] (box scaled by {result.scale:g})")
    ax.set_ylabel(f"plant-input disk margin alpha (skew {result.skew:g}) [-]")
    ax.set_title("Worst-case disk margin over the box, ideal model")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    args, _, out = study_setup("worst_case_disk", __doc__, argv, _arguments, with_params=False)
    from edubal_drake.analysis.robust import worst_case_disk_margin
    from edubal_drake.analysis.robust.families import IDEAL_KEYS, IdealFamily

    try:
        scales = [float(x) for x in args.scales.split(",")]
    except ValueError:
        scales = []
    if not scales or len(scales) > 10 or not all(1e-6 <= k <= 64 for k in scales):
        print(f"worst_case_disk: error: --scales: got {args.scales!r}; use up to 10 numbers "
              "1e-6 .. 64, e.g. 0.05,0.25,1", file=sys.stderr)
        return 2
    args.spec, spec, params, designed, box = study_spec("worst_case_disk", args.spec, args.seconds)
    box = [u for u in box if u.key in IDEAL_KEYS]
    if not box:
        print(f"worst_case_disk: error: {args.spec}: uncertainty: no key of the ideal model "
              f"({', '.join(IDEAL_KEYS)})", file=sys.stderr)
        return 2
    family = IdealFamily(params, box, designed)
    skew = spec.requirements.disk_skew
    results = []
    print("| box scale | certified lower | attained upper | gap | worst robot | peak | sub-boxes | s |")
    print("|---|---|---|---|---|---|---|---|")
    for k in scales:
        r = worst_case_disk_margin(family, scale=min(k, family.max_scale), skew=skew,
                                   seconds=args.seconds)
        results.append(r)
        point = ", ".join(f"{key} = {v:.4g}" for key, v in r.point.items())
        print(f"| {r.scale:g} | {r.lower:.3g} | {r.upper:.3g} | {r.gap:.2g} | {point} | "
              f"{r.frequency_rad_s:.3g} rad/s | {r.sub_boxes} | {r.seconds:.0f} |")
    _figure(family, results[-1], out / "worst_case_disk.png")
    (out / "worst_case_disk.json").write_text(json.dumps(
        {"spec": str(args.spec), "seconds_per_scale": args.seconds,
         "results": [r.to_dict() for r in results]}, indent=2, allow_nan=False) + "\n")
    print(f"wrote {out / 'worst_case_disk.json'} and {out / 'worst_case_disk.png'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
