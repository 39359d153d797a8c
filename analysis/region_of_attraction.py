"""Region of attraction of the paper's LQR: SOS certificates with and without saturation, against simulation.

For the paper's continuous LQR (Sec. 3.2) on the nonlinear model, certify
the region of attraction with the input saturated at the no-load wheel
speed and without saturation, confirm each with Drake simulations of
samples of the certified set, estimate the true boundary along rays, and
measure the share of the simulated region of attraction each covers (Sobol samples of a box),
search for counterexamples (``roa_falsification``), and write ``roa_slices.{png,svg}`` (the
(theta, theta_d) slices) and ``roa.json`` (certified against simulated) into ``--out``.

Usage::

    python analysis/region_of_attraction.py [--params FILE] [--out DIR] [--samples N] [--rays N]
"""

from __future__ import annotations

import json
import math
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

if __package__:  # python -m edubal_drake.studies.NAME (an installed package)
    from ._study import study_setup  # noqa: E402
else:  # python analysis/NAME.py
    from _study import study_setup  # noqa: E402

from edubal_drake.analysis.roa import (  # noqa: E402
    certify_roa,
    check_roa,
    plot_roa_slice,
    simulated_volume_fraction,
)
from edubal_drake.analysis.roa_falsification import falsify_certificate  # noqa: E402
from edubal_drake.controllers import (
    ControllerConfig,  # noqa: E402
    design_controller,  # noqa: E402
)
from edubal_drake.jsonout import strict_json


def _arguments(parser) -> None:
    parser.add_argument("--samples", type=int, default=300, help="simulated samples per set")
    parser.add_argument("--rays", type=int, default=16, help="rays in the (theta, theta_d) plane")
    parser.add_argument("--volume-samples", type=int, default=512,
                        help="Sobol samples of the volume measure (a power of two)")


def main(argv: list[str] | None = None) -> int:
    args, params, out = study_setup("region_of_attraction", __doc__, argv, _arguments)
    K = design_controller(ControllerConfig(type="lqr4", design="continuous"), params).state_feedback
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.8))
    report = {}
    for ax, saturation in zip(axes, (True, False)):
        cert = certify_roa(params, K, saturation=saturation)
        check = check_roa(params, cert, samples=args.samples, rays=args.rays)
        key = "saturated" if saturation else "unsaturated"
        volume = simulated_volume_fraction(params, cert, samples=args.volume_samples)
        found = falsify_certificate(params, cert)
        report[key] = {**check.to_dict(), "volume": volume.to_dict(),
                       "falsification": found.to_dict()}
        plot_roa_slice(check, ax)
        ax.set_title(f"paper LQR, {'|u| <= %.3g rad/s' % cert.u_max if saturation else 'no saturation'}"
                     f": certified {math.degrees(cert.certified_tilt):.1f} deg vs simulated "
                     f"{math.degrees(check.simulated_tilt):.1f} deg", fontsize=9)
        print(f"{key}: certified tilt {math.degrees(cert.certified_tilt):.2f} deg in "
              f"{cert.seconds:.1f} s ({cert.solves} SDPs); simulated {math.degrees(check.simulated_tilt):.2f}"
              f" deg; ratio {check.ratio:.2f}; {int(check.converged.sum())}/{len(check.converged)} "
              "samples converge")
        print(f"  volume: {volume.fraction:.3f} of the simulated region of attraction in the box "
              f"+-({', '.join(f'{b:.3g}' for b in volume.box)}) is certified ({volume.samples} "
              f"Sobol samples; from half of them {volume.fraction_half:.3f}); falsification: "
              f"{'COUNTEREXAMPLE' if found.counterexample else 'no counterexample'} "
              f"({found.evaluations} evaluations)")
    fig.tight_layout()
    for ext in ("png", "svg"):
        fig.savefig(out / f"roa_slices.{ext}", dpi=110)
    from edubal_drake.files import atomic_output

    with atomic_output(out / "roa.json") as f:
        f.write(json.dumps(strict_json(report), indent=2, allow_nan=False))
    print(f"wrote {out / 'roa_slices.png'}, .svg and {out / 'roa.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
