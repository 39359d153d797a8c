"""The wheel-speed servo as the firmware runs it against the paper's first-order servo.

Steps the wheel-speed reference of the firmware's 1 kHz PI loop (with the
odometry's speed filter and the motor model) on a free wheel, beside the same
PI on G_EM in continuous time (python-control) and the paper's first-order
servo 1 / (t_EM s + 1) (Eq. 6); writes ``servo_step.{png,svg}`` and
``servo_step.json`` (63 % rise times) into ``--out``.

Usage::

    python analysis/servo_step.py [--params FILE] [--out DIR]
"""

from __future__ import annotations

import json
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

if __package__:  # python -m edubal_drake.studies.NAME (an installed package)
    from ._study import study_setup  # noqa: E402
else:  # python analysis/NAME.py
    from _study import study_setup  # noqa: E402

from edubal_drake.analysis.servo_response import (  # noqa: E402
    continuous_pi_step,
    first_order_step,
    rise_time,
    wheel_servo_step,
)

STEP = 5.0  # rad/s


def main(argv: list[str] | None = None) -> int:
    _, params, out = study_setup("servo_step", __doc__, argv)
    run = wheel_servo_step(params, step=STEP, duration=0.5)
    curves = {
        "firmware PI at 1 kHz, speed filter, motor model (Drake)": run.speed,
        "PI on G_EM, continuous (python-control)": continuous_pi_step(params, run.t, STEP),
        f"paper's first-order servo, t_EM = {params.servo.t_em:g} s (Eq. 6)":
            first_order_step(params, run.t, STEP),
    }
    fig, ax = plt.subplots(figsize=(7, 4.2))
    report = {}
    for (label, y), style in zip(curves.items(), ("-", "--", ":")):
        t63 = rise_time(run.t, y, STEP)
        report[label] = {"rise_time_63_s": t63}
        ax.plot(run.t * 1e3, y, style, lw=2, label=f"{label}; 63 % at {t63 * 1e3:.0f} ms")
    ax.axhline(STEP, color="0.6", lw=0.8)
    ax.set_xlabel("time [ms]")
    ax.set_ylabel("wheel speed [rad/s]")
    ax.set_title(f"Wheel-speed servo: {STEP:g} rad/s reference step, free wheel", fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="lower right")
    fig.tight_layout()
    for suffix in ("png", "svg"):
        fig.savefig(out / f"servo_step.{suffix}", dpi=120)
    plt.close(fig)
    (out / "servo_step.json").write_text(json.dumps(report, indent=2, allow_nan=False) + "\n")
    for label, values in report.items():
        print(f"{label}: 63 % at {values['rise_time_63_s'] * 1e3:.1f} ms")
    print(f"wrote {out / 'servo_step.png'}, .svg, .json")
    return 0


if __name__ == "__main__":
    sys.exit(main())
