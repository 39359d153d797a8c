"""Processor in the loop: the firmware on a Cortex-M4F in QEMU, bit for bit and what a tick costs.

For every example controller the C firmware can run: the push scenario simulated with the
host's float build (software in the loop), its recorded sensor readings and commands replayed
on the cross-built firmware in QEMU's mps2-an386 (Cortex-M4F), the two compared word for word
on every tick, and each tick's instructions measured (QEMU -icount); then the same for the
firmware with its signed host link, recorded from the emulated robot serving a host. Writes
``OUT/firmware_cost.{md,json}``; ``docs/firmware.md`` carries the Markdown table (a test checks
it is this script's output) and ``make bench`` prints it.

    python analysis/firmware_cost.py --out out
"""

from __future__ import annotations

from pathlib import Path

SCENARIO = "push"
#: Runs of each tick from the same state: instructions to 2 x 40 / REPEATS (two SysTick reads).
REPEATS = 16
#: A worst tick above this share of the F28069M's 90000 cycles a millisecond is reported as
#: not fitting (an M4 instruction is not a C28x cycle: docs/firmware.md).
FIT_FRACTION = 0.5
#: The link session: simulated seconds, repeats of each tick, ticks between setpoints.
LINK_SECONDS = 1.0
LINK_REPEATS = 4
LINK_SETPOINT_EVERY = 5
#: The row of the law at the firmware's capacity.
CAPACITY = "capacity (16 states, 8 inputs)"


def capacity_controller():
    """A law at the C firmware's capacity (EDUBAL_FW_MAX_LAW_STATES 16 states on 8 inputs, y
    and the command): the paper's LQR row in D, and 16 stable, weakly coupled states that
    barely touch the output, so the robot still balances while every product is computed."""
    import numpy as np

    from edubal_drake.controllers import controller_from_data
    from edubal_drake.design import design_lqr4
    from edubal_drake.linearize import linearize_servo_plant
    from edubal_drake.params import Params

    K = design_lqr4(linearize_servo_plant(Params())).ravel()
    n = 16
    rng = np.random.default_rng(16)
    data = {"type": "state_space", "rate_hz": 200, "delay_samples": 1,
            "A": (0.5 * np.eye(n) + 0.01 * rng.normal(size=(n, n))).tolist(),
            "B": (0.01 * rng.normal(size=(n, 8))).tolist(),
            "C": [(1e-3 * rng.normal(size=n)).tolist()],
            "D": [[*(-K).tolist(), 0.0, 0.0, 0.0, 0.0]]}
    return controller_from_data(data, "capacity")


def exportable_controllers(examples: Path) -> list[str]:
    """The example controllers whose law the C firmware runs (LTI and PID), by file name."""
    from edubal_drake.controllers import design_controller, load_controller
    from edubal_drake.firmware import fusable
    from edubal_drake.params import Params

    names = []
    for path in sorted(examples.glob("*.yaml")):
        if fusable(Params(), design_controller(load_controller(path), Params())) is None:
            names.append(path.name)
    return names


def measure(examples: Path, names=None, progress=None) -> dict:
    """Every controller's replay: bit-exactness, instructions a tick, and the core's size."""
    from edubal_drake.controllers import load_controller
    from edubal_drake.hardware import pil
    from edubal_drake.params import Params

    names = exportable_controllers(examples) if names is None else list(names)
    image = pil.pil_image()
    text, data = pil.image_size(image)
    rows = {}
    for name in [*names, CAPACITY]:
        config = capacity_controller() if name == CAPACITY else load_controller(examples / name)
        recording = pil.record(SCENARIO, Params(), config)
        target = pil.run_qemu(recording, repeats=REPEATS, image=image)
        host = pil.run_host(recording)
        costs = pil.tick_costs(target, recording.control_every)
        states = _law_states(recording.config)
        rows[name] = {
            "ticks": len(recording.inputs), "differences": pil.compare(target, host),
            "law_states": states, "control_every": recording.control_every,
            "controller_tick_mean": costs.controller_mean,
            "controller_tick_max": costs.controller_max,
            "other_tick_mean": costs.other_mean, "other_tick_max": costs.other_max,
            "budget_fraction": costs.worst_cycles_fraction,
            "fits": costs.worst_cycles_fraction <= FIT_FRACTION,
        }
        if progress:
            progress(name)
    return {"scenario": SCENARIO, "repeats": REPEATS,
            "instructions_per_systick_count": costs.instructions_per_count if names else None,
            "core_text_bytes": text, "core_data_bytes": data, "fit_fraction": FIT_FRACTION,
            "controllers": rows, "link": measure_link(image)}


def measure_link(image=None, seconds: float = LINK_SECONDS) -> dict:
    """The paper's LQR with the signed host link (edubal_link.c) as the emulated robot ran it:
    bit-exactness (state, outputs and the serial bytes written) and instructions a tick."""
    import numpy as np

    from edubal_drake.hardware import pil
    from edubal_drake.params import Params

    recording = pil.record_link_session(Params(), seconds=seconds,
                                        setpoint_every=LINK_SETPOINT_EVERY)
    target = pil.run_qemu(recording, repeats=LINK_REPEATS, image=image)
    host = pil.run_host(recording)
    costs = pil.tick_costs(target, recording.control_every)
    ticks = costs.per_tick
    budget = pil.F28069M_CLOCK_HZ / 1000.0
    return {"ticks": len(ticks), "differences": pil.compare(target, host),
            "serial_bytes_written": int(sum(len(b) for b in host.tx)),
            "median": float(np.median(ticks)), "p99": float(np.percentile(ticks, 99)),
            "worst": float(np.max(ticks)),
            "ticks_over_budget": int(np.sum(ticks > FIT_FRACTION * budget))}


def _law_states(config: bytes) -> int:
    """The law's states in a configuration (PID: 3) as the firmware reads them."""
    from edubal_drake.hardware.pil import config_field

    return int(config_field(config, "law_states")[0])


def markdown(data: dict) -> str:
    """The table of docs/firmware.md."""
    lines = ["| controller | law states | ticks bit-exact | controller tick: mean / worst [instructions] | "
             "other ticks: mean / worst | worst / 90000 cycles |", "|---|---|---|---|---|---|"]
    for name, row in data["controllers"].items():
        exact = "yes" if not row["differences"] else f"NO ({len(row['differences'])}+ words)"
        fits = "" if row["fits"] else " **does not fit**"
        label = name if name == CAPACITY else Path(name).stem
        lines.append(f"| {label} | {row['law_states']} | {exact}, {row['ticks']} | "
                     f"{row['controller_tick_mean']:.0f} / {row['controller_tick_max']:.0f} | "
                     f"{row['other_tick_mean']:.0f} / {row['other_tick_max']:.0f} | "
                     f"{100 * row['budget_fraction']:.2f} %{fits} |")
    from edubal_drake.systems.c_firmware import CORE_SOURCES

    lines += ["", f"Core ({', '.join(CORE_SOURCES)}) for the Cortex-M4F: "
              f"{data['core_text_bytes']} bytes of code and constants, "
              f"{data['core_data_bytes']} bytes of data."]
    link = data.get("link")
    if link:
        exact = "yes" if not link["differences"] else f"NO ({len(link['differences'])}+)"
        lines += ["", "With the signed host link (the paper's LQR; edubal_link.c in the tick: "
                  f"STATE asked for every tick over a 921600-baud line, a setpoint every "
                  f"{LINK_SETPOINT_EVERY}, sessions and HMAC by edubal_protocol.h; "
                  f"{LINK_REPEATS} runs a tick):", "",
                  "| ticks | bit-exact (state, outputs, serial bytes) | median | 99th percentile "
                  "| worst [instructions] | ticks over half of 90000 cycles |",
                  "|---|---|---|---|---|---|",
                  f"| {link['ticks']} | {exact}, {link['serial_bytes_written']} bytes | "
                  f"{link['median']:.0f} | {link['p99']:.0f} | {link['worst']:.0f} | "
                  f"{link['ticks_over_budget']} |"]
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    try:  # installed: edubal_drake.studies; from the checkout: a script in analysis/
        from ._study import example_controllers, study_setup, write_study
    except ImportError:
        from _study import example_controllers, study_setup, write_study

    _, _, out = study_setup("firmware_cost", __doc__, argv, with_params=False)  # the paper's robot
    data = measure(example_controllers())
    write_study(out, "firmware_cost", data, markdown(data))
    bad = [n for n, row in data["controllers"].items() if row["differences"] or not row["fits"]]
    # the link's ticks over the budget are a finding about where it runs (docs/firmware.md),
    # not a failure; a replay that differs is
    return 1 if bad or data["link"]["differences"] else 0


if __name__ == "__main__":
    raise SystemExit(main())
