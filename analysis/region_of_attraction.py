"""Region of attraction of the paper's LQR: three certificates, saturated or not, against simulation.

For the paper's continuous LQR (Sec. 3.2) on the nonlinear model, certify the region of
attraction with the input saturated at the no-load wheel speed and without saturation, by the
polytopic LMI (``analysis.roa.polytopic``, the one ``edubal verify`` uses) and by sums of squares
(``roa``, an independent proof of the same claim); confirm each with Drake simulations of
samples of the certified set, estimate the true boundary along rays, measure the share of the
simulated region of attraction each covers (Sobol samples of a box), search for
counterexamples (``analysis.roa.falsification``). Then the same gains as the firmware runs them (200 Hz,
one sample of compute delay, the input held): the sampled-data certificate (``analysis.roa.sampled``)
against the sampled loop's simulated boundary. Writes ``roa_slices.{png,svg}`` (the
(theta, theta_d) slices) and ``roa.json`` into ``--out``.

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

from edubal_drake.analysis.roa.continuous import (  # noqa: E402
    certify_roa,
    check_roa,
    plot_roa_slice,
    simulated_volume_fraction,
)
from edubal_drake.analysis.roa.falsification import (  # noqa: E402
    falsify_certificate,
    falsify_sampled_certificate,
)
from edubal_drake.analysis.roa.polytopic import certify_roa_polytopic  # noqa: E402
from edubal_drake.analysis.roa.sampled import (  # noqa: E402
    certify_sampled_roa,
    sampled_loop,
    sampled_recoverable_tilt,
    sampled_volume_fraction,
)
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


def _outline(ax, P, rho, color, label) -> None:
    """The set's slice at phi = phi_d = 0 (and any further state 0), in degrees."""
    import numpy as np

    t = np.linspace(0, 2 * np.pi, 400)
    L = np.linalg.cholesky(P[2:4, 2:4] / rho)
    ell = np.linalg.solve(L.T, np.vstack([np.cos(t), np.sin(t)]))
    ax.plot(np.degrees(ell[0]), np.degrees(ell[1]), color=color, lw=1.2, label=label)


def main(argv: list[str] | None = None) -> int:
    args, params, out = study_setup("region_of_attraction", __doc__, argv, _arguments)
    K = design_controller(ControllerConfig(type="lqr4", design="continuous"), params).state_feedback
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.8))
    report = {}
    for ax, saturation in zip(axes, (True, False)):
        key = "saturated" if saturation else "unsaturated"
        report[key] = {}
        for method, certify in (("polytopic", certify_roa_polytopic), ("sos", certify_roa)):
            cert = certify(params, K, saturation=saturation)
            check = check_roa(params, cert, samples=args.samples, rays=args.rays)
            volume = simulated_volume_fraction(params, cert, samples=args.volume_samples)
            found = falsify_certificate(params, cert)
            report[key][method] = {**check.to_dict(), "volume": volume.to_dict(),
                                   "falsification": found.to_dict()}
            if method == "polytopic":
                plot_roa_slice(check, ax)
                simulated = check.simulated_tilt
            else:
                _outline(ax, cert.P, cert.rho, "tab:purple", f"certified by SOS, tilt "
                         f"{math.degrees(cert.certified_tilt):.1f} deg")
            print(f"{key}, {method}: certified tilt {math.degrees(cert.certified_tilt):.2f} deg "
                  f"in {cert.seconds:.2f} s ({cert.solves} SDPs); simulated "
                  f"{math.degrees(check.simulated_tilt):.2f} deg; ratio {check.ratio:.2f}; "
                  f"{int(check.converged.sum())}/{len(check.converged)} samples converge")
            print(f"  volume: {volume.fraction:.3f} of the simulated region of attraction in the "
                  f"box +-({', '.join(f'{b:.3g}' for b in volume.box)}) is certified "
                  f"({volume.samples} Sobol samples; from half of them "
                  f"{volume.fraction_half:.3f}); falsification: "
                  f"{'COUNTEREXAMPLE' if found.counterexample else 'no counterexample'} "
                  f"({found.evaluations} evaluations)")
        # the same gains as the firmware samples them: 200 Hz, one sample of compute delay
        loop = sampled_loop(params, K=K, period=0.005, delay=1, saturation=saturation)
        cert = certify_sampled_roa(params, loop)
        tilt = sampled_recoverable_tilt(params, loop)
        found = falsify_sampled_certificate(params, cert)
        volume = sampled_volume_fraction(params, cert, samples=args.volume_samples)
        report[key]["sampled_data"] = {**cert.to_dict(), "simulated_tilt_deg": math.degrees(tilt),
                                       "ratio": cert.certified_tilt / tilt,
                                       "volume": volume.to_dict(),
                                       "falsification": found.to_dict()}
        _outline(ax, cert.P, cert.rho, "tab:orange", f"certified, sampled at 200 Hz with a "
                 f"sample of delay, tilt {math.degrees(cert.certified_tilt):.1f} deg "
                 f"(simulated {math.degrees(tilt):.1f})")
        print(f"{key}, sampled-data (200 Hz, 1 sample of delay): certified tilt "
              f"{math.degrees(cert.certified_tilt):.2f} deg in {cert.seconds:.2f} s "
              f"({cert.solves} SDPs); simulated {math.degrees(tilt):.2f} deg; ratio "
              f"{cert.certified_tilt / tilt:.2f}; volume {volume.fraction:.3f} of the sampled "
              f"loop's simulated region ({volume.converging} of {volume.samples} converge, "
              f"{volume.certified_diverging} certified ones do not); falsification: "
              f"{'COUNTEREXAMPLE' if found.counterexample else 'no counterexample'}")
        ax.legend(fontsize=7, loc="upper right")
        ax.set_title(f"paper LQR, {'|u| <= %.3g rad/s' % loop.u_max if saturation else 'no saturation'}"
                     f": simulated boundary from rest {math.degrees(simulated):.1f} deg",
                     fontsize=9)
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
