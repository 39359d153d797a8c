"""Time-series plots of a simulation: states, references, motor voltages, supervisor status."""

from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["plot_run"]


def plot_run(result, params, title: str, path: str | Path):
    """Plot a :class:`~edubal_drake.closed_loop.SimulationResult` to ``path`` (PNG or SVG by suffix).

    Panels: body tilt (true and estimated), position and wheel angle, motor
    voltages with the wheel-speed command, supervisor status and battery.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = result.time
    eq = params.robot.equilibrium_tilt
    fig, axes = plt.subplots(4, 1, figsize=(8, 9), sharex=True)
    ax = axes[0]
    ax.plot(t, np.degrees(result.get("theta") - eq), label="theta (true)")
    # The estimate exists from the firmware's first sample on.
    ax.plot(t[1:], np.degrees(result.get("theta_hat")[1:] - eq), "--", label="theta (estimated)")
    ax.plot(t, np.degrees(result.get("theta_ref")), ":", label="theta_ref")
    ax.set_ylabel("tilt from\nequilibrium [deg]")
    ax.legend(loc="upper right", fontsize=8)

    ax = axes[1]
    ax.plot(t, result.get("x") - result.get("x")[0], label="position x [m]")
    ax.plot(t, result.get("position_ref"), ":", label="position_ref [m]")
    ax2 = ax.twinx()
    ax2.plot(t, np.degrees(result.get("phi_left")), color="tab:green", alpha=0.7, label="phi [deg]")
    ax2.set_ylabel("wheel angle phi [deg]", color="tab:green")
    ax.set_ylabel("position [m]")
    ax.legend(loc="upper left", fontsize=8)

    ax = axes[2]
    ax.plot(t, result.get("voltage_left"), lw=0.8, label="voltage left")
    ax.plot(t, result.get("voltage_right"), lw=0.8, alpha=0.7, label="voltage right")
    ax.set_ylabel("motor voltage [V]")
    ax.legend(loc="upper left", fontsize=8)
    speed_ax = ax.twinx()  # one unit per axis: the speed command on its own
    speed_ax.plot(t, result.get("phi_dot_ref"), color="k", lw=1.0, label="phi_dot_ref")
    speed_ax.set_ylabel("wheel speed ref [rad/s]")
    speed_ax.legend(loc="upper right", fontsize=8)

    ax = axes[3]
    rows = (("enabled", "motors enabled", "tab:green"), ("fault_angle", "angle fault", "tab:red"),
            ("fault_slip", "slip fault", "tab:red"), ("fault_battery", "battery fault", "tab:red"),
            ("fault_sensor", "sensor fault", "tab:red"), ("battery_warning", "battery warning", "tab:orange"))
    for row, (name, label, color) in enumerate(rows):
        on = result.get(name) > 0.5
        ax.fill_between(t, row + 0.1, row + 0.9, where=on, step="post", color=color, alpha=0.8, lw=0)
        ax.axhline(row, color="0.85", lw=0.5)
    ax.set_yticks([row + 0.5 for row in range(len(rows))])
    ax.set_yticklabels([label for _, label, _ in rows], fontsize=8)
    ax.set_ylim(0, len(rows))
    ax3 = ax.twinx()
    ax3.plot(t, result.signals["battery_cell_voltage"].min(axis=1), color="k", lw=0.8)
    ax3.set_ylabel("lowest cell [V]")
    ax.set_xlabel("time [s]")
    fig.suptitle(title)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    from ..files import atomic_output

    with atomic_output(path, None) as tmp:  # whole or not at all
        fig.savefig(tmp, dpi=110, format=Path(path).suffix.lstrip(".").lower() or "png")
    plt.close(fig)
    return path
