"""Benchmarks of edubal-drake: each prints a ratio against a reference measured in the same run.

Run with ``make bench``. Nothing here asserts a time; the numbers are for
people comparing changes on the same machine.
"""

from __future__ import annotations

import time

import numpy as np


def _best_of(fn, repeat: int = 5, number: int = 1) -> float:
    """Best wall time of ``number`` calls of fn [s per call]."""
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(number):
            fn()
        best = min(best, (time.perf_counter() - t0) / number)
    return best


def bench_linearization() -> None:
    """Drake Linearize of the servo + plant diagram vs the closed-form A, B (numpy)."""
    from edubal_drake.analysis.linearize import closed_form_model, linearize_servo_plant
    from edubal_drake.params import Params

    params = Params()
    t_drake = _best_of(lambda: linearize_servo_plant(params), repeat=5)
    t_closed = _best_of(lambda: closed_form_model(params), repeat=5, number=200)
    print(f"linearize (build diagram + AutoDiff Linearize): {t_drake * 1e3:8.2f} ms; "
          f"closed form {t_closed * 1e6:7.1f} us; ratio {t_drake / t_closed:8.0f}x")


def bench_reproduction() -> None:
    """The whole paper reproduction (with rounding corners) vs one linearization."""
    from edubal_drake.analysis.linearize import linearize_servo_plant
    from edubal_drake.analysis.reproduce import reproduce
    from edubal_drake.params import Params

    t_lin = _best_of(lambda: linearize_servo_plant(Params()), repeat=3)
    t_rep = _best_of(lambda: reproduce(Params()), repeat=2)
    print(f"paper reproduction (9 parameter sets): {t_rep:8.3f} s; "
          f"{t_rep / t_lin:6.1f} linearizations")


def main() -> None:
    print("edubal-drake benchmarks (ratios are against a reference in this run)")
    bench_linearization()
    bench_reproduction()


if __name__ == "__main__":
    main()
