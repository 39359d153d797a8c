"""Draw the paper's Fig. 4 (root locus of G(s)) and Fig. 5 (Nyquist of Kp G(s), Kp = 0.58).

G(s) is computed by Drake from the URDF and the parameters (never retyped).
Writes ``root_locus.{png,svg}`` and ``nyquist.{png,svg}`` into ``--out``.

Usage::

    python analysis/paper_figures.py [--params FILE] [--out DIR]
"""

from __future__ import annotations

import sys

import matplotlib

matplotlib.use("Agg")
import control  # noqa: E402
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

if __package__:  # python -m edubal_drake.studies.NAME (an installed package)
    from ._study import study_setup  # noqa: E402
else:  # python analysis/NAME.py
    from _study import study_setup  # noqa: E402

from edubal_drake.design import critical_gain, design_lqr3, siso_plant  # noqa: E402
from edubal_drake.linearize import linearize_servo_plant  # noqa: E402
from edubal_drake.paper import KP_NYQUIST  # noqa: E402


def root_locus_figure(G, k_crit: float):
    """Root locus of 1 + k G(s) = 0 with the critical gain and Kp = 0.58 marked."""
    fig, ax = plt.subplots(figsize=(6.4, 4.8))
    gains = np.concatenate([np.linspace(0, 3 * k_crit, 1500), np.geomspace(3 * k_crit, 1e4, 500)])
    roots, _ = control.root_locus_map(G, gains=gains).loci, gains
    for branch in roots.T:
        ax.plot(branch.real, branch.imag, color="tab:blue", lw=1.5)
    poles, zeros = control.poles(G), control.zeros(G)
    ax.plot(poles.real, poles.imag, "x", color="k", ms=9, mew=2, label="open-loop poles")
    ax.plot(zeros.real, zeros.imag, "o", mfc="none", color="k", ms=9, mew=2, label="zeros")
    for k, style, name in ((KP_NYQUIST, "s", f"Kp = {KP_NYQUIST}"),
                           (k_crit, "D", f"critical gain {k_crit:.3f}")):
        cl = control.poles(control.feedback(k * G, 1))
        ax.plot(cl.real, cl.imag, style, ms=6, label=name)
    ax.axvline(0, color="grey", lw=0.8)
    ax.axhline(0, color="grey", lw=0.8)
    ax.set_xlim(-25, 12)
    ax.set_ylim(-15, 15)
    ax.set_xlabel("Re(s) [1/s]")
    ax.set_ylabel("Im(s) [1/s]")
    ax.set_title("Root locus of G(s) = P(s)/theta_ref(s) (paper Fig. 4)")
    ax.legend(loc="upper left", fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return fig


def nyquist_figure(G, kp: float):
    """Nyquist diagram of kp G(s) with the critical point (paper Fig. 5)."""
    fig, ax = plt.subplots(figsize=(6.4, 4.8))
    L = kp * G
    omega = np.geomspace(1e-2, 1e3, 4000)
    resp = control.frequency_response(L, omega)
    H = np.squeeze(resp.complex)
    ax.plot(H.real, H.imag, color="tab:blue", label="omega > 0")
    ax.plot(H.real, -H.imag, "--", color="tab:blue", alpha=0.6, label="omega < 0")
    ax.plot([-1], [0], "r+", ms=12, mew=2, label="-1")
    gm, pm, _sm, wpc, wgc, _ = control.stability_margins(L)
    circle = np.exp(1j * np.linspace(0, 2 * np.pi, 361))
    ax.plot(circle.real, circle.imag, ":", color="grey", lw=0.8, label="unit circle")
    ax.plot([-1 / gm], [0], "o", color="tab:orange", ms=5, label=f"crossing -1/GM = {-1 / gm:.3f}")
    ax.set_xlim(-2.5, 1.0)
    ax.set_ylim(-2.0, 2.0)
    ax.set_xlabel("Re L(j omega)")
    ax.set_ylabel("Im L(j omega)")
    ax.set_title(f"Nyquist diagram of Kp G(s), Kp = {kp} (paper Fig. 5)\n"
                 f"gain margin {gm:.3f} at {wpc:.2f} rad/s, phase margin {pm:.1f} deg at {wgc:.2f} rad/s",
                 fontsize=10)
    ax.axhline(0, color="grey", lw=0.8)
    ax.axvline(0, color="grey", lw=0.8)
    ax.legend(loc="lower left", fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return fig


def main(argv: list[str] | None = None) -> int:
    _, params, out = study_setup("paper_figures", __doc__, argv)
    model = linearize_servo_plant(params)
    G = siso_plant(model, design_lqr3(model))
    k_crit = critical_gain(G)
    for name, fig in (("root_locus", root_locus_figure(G, k_crit)),
                      ("nyquist", nyquist_figure(G, KP_NYQUIST))):
        for ext in ("png", "svg"):
            fig.savefig(out / f"{name}.{ext}", dpi=120)
        plt.close(fig)
        print(f"wrote {out / name}.png and .svg")
    return 0


if __name__ == "__main__":
    sys.exit(main())
