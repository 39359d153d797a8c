"""Gearbox backlash in the PI wheel-speed loop: describing-function limit cycles against hybrid simulation.

For the station's encoder (motor side of the gap) and a load-side variant,
predict limit cycles by harmonic balance with the dead-zone describing
function (``analysis.backlash.predict_limit_cycles``), simulate the same loop
in Drake (two-inertia plant with the contact, the firmware's odometry and PI
at 1 kHz), and write ``backlash_limit_cycles.{png,svg}`` and
``backlash_limit_cycles.json`` into ``--out``.

Usage::

    python analysis/backlash_limit_cycles.py [--params FILE] [--out DIR]
"""

from __future__ import annotations

import json
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

if __package__:  # python -m edubal_drake.studies.NAME (an installed package)
    from ._study import study_setup  # noqa: E402
else:  # python analysis/NAME.py
    from _study import study_setup  # noqa: E402

from edubal_drake.analysis.backlash import (  # noqa: E402
    gear_loop,
    loop_eigenvalues,
    predict_limit_cycles,
    simulate_gear_loop,
)
from edubal_drake.jsonout import strict_json


def main(argv: list[str] | None = None) -> int:
    _, params, out = study_setup("backlash_limit_cycles", __doc__, argv)
    fig, axes = plt.subplots(2, 2, figsize=(12, 7))
    report = {}
    for row, encoder in zip(axes, ("motor", "load")):
        loop = gear_loop(params, encoder=encoder)
        cycles = predict_limit_cycles(loop)
        run = simulate_gear_loop(loop, duration=3.0)
        report[encoder] = {
            "predicted": [c.__dict__ for c in cycles],
            "simulated": {"twist_amplitude_rad": run.twist_amplitude,
                          "frequency_hz": run.frequency_hz},
            "half_gap_rad": loop.half_gap}
        ks = loop.contact_stiffness * np.geomspace(1e-5, 1.0, 300)
        radius = [np.max(np.abs(loop_eigenvalues(loop, k))) for k in ks]
        row[0].semilogx(ks / loop.contact_stiffness, radius)
        row[0].axhline(1.0, color="k", lw=0.8)
        for c in cycles:
            row[0].axvline(c.gain, color="r", ls="--",
                           label=f"N(A) = {c.gain:.3g}: {c.frequency_hz:.1f} Hz, "
                                 f"A = {c.twist_amplitude * 1e3:.2f} mrad, "
                                 f"{'stable' if c.stable else 'unstable'}")
        row[0].set_xlabel("equivalent contact gain N(A) = k_eff / k_contact")
        row[0].set_ylabel("spectral radius")
        row[0].set_title(f"encoder on the {encoder} side: equivalent linear loop", fontsize=9)
        if cycles:
            row[0].legend(fontsize=7)
        row[1].plot(run.t, run.twist * 1e3, lw=0.6, label="twist (simulated)")
        row[1].axhline(loop.half_gap * 1e3, color="k", ls=":", lw=0.8, label="half gap")
        row[1].axhline(-loop.half_gap * 1e3, color="k", ls=":", lw=0.8)
        for c in cycles:
            row[1].axhline(c.twist_amplitude * 1e3, color="r", ls="--", lw=0.8,
                           label="DF amplitude")
        row[1].set_xlim(2.8, 3.0)
        row[1].set_xlabel("t [s]")
        row[1].set_ylabel("twist theta_m - theta_L [mrad]")
        oscillating = run.twist_amplitude > loop.half_gap
        measured = (f"{run.frequency_hz:.1f} Hz, half peak-to-peak {run.twist_amplitude * 1e3:.2f} mrad"
                    if oscillating else "no contact oscillation (the twist stays in the gap)")
        row[1].set_title(f"hybrid simulation: {measured}", fontsize=9)
        row[1].legend(fontsize=7, loc="upper right")
        print(f"{encoder}-side encoder: predicted "
              + (", ".join(f"{c.frequency_hz:.1f} Hz / {c.twist_amplitude * 1e3:.2f} mrad "
                           f"({'stable' if c.stable else 'unstable'})" for c in cycles) or "no cycle")
              + f"; simulated: {measured}")
    fig.tight_layout()
    for ext in ("png", "svg"):
        fig.savefig(out / f"backlash_limit_cycles.{ext}", dpi=110)
    (out / "backlash_limit_cycles.json").write_text(
        json.dumps(strict_json(report), indent=2, allow_nan=False))
    print(f"wrote {out / 'backlash_limit_cycles.png'}, .svg and .json")
    return 0


if __name__ == "__main__":
    sys.exit(main())
