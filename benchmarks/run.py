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


def bench_full_loop(duration: float = 10.0) -> None:
    """Real-time factor of station + firmware (1 kHz PI, 200 Hz LQR, estimator, supervisor)."""
    import math

    from edubal_drake.closed_loop import build_closed_loop, simulate
    from edubal_drake.params import ControllerConfig, Params
    from edubal_drake.station import StationOptions

    params = Params()
    params.supervisor.start_armed = True
    for plant in ("rolling", "contact"):
        loop = build_closed_loop(params, ControllerConfig(type="lqr4"), StationOptions(
            plant=plant, initial_theta=params.robot.equilibrium_tilt + math.radians(3)))
        start = time.perf_counter()
        simulate(loop, duration)
        wall = time.perf_counter() - start
        print(f"full closed loop, {plant} plant, {duration:.0f} s simulated: {wall:6.2f} s wall, "
              f"real-time factor {duration / wall:5.1f}x (target 50x)")


def _numpy_reduced_loop(params, K, x0, duration, h=1e-3, control_period=5e-3):
    """Plain numpy: RK4 at h on the paper's nonlinear model, u = -K x held for control_period."""
    from edubal_drake.analysis.nonlinear import paper_dynamics

    n = int(round(duration / h))
    every = int(round(control_period / h))
    x = np.array(x0, dtype=float)
    out = np.empty((n + 1, 4))
    out[0] = x
    u = 0.0
    f = lambda x, u: np.array(paper_dynamics(params, x, u), dtype=float)  # noqa: E731
    for k in range(n):
        if k % every == 0:
            u = -float(K @ x)
        k1 = f(x, u)
        k2 = f(x + 0.5 * h * k1, u)
        k3 = f(x + 0.5 * h * k2, u)
        k4 = f(x + h * k3, u)
        x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        out[k + 1] = x
    return out


def bench_reduced_loop(duration: float = 10.0) -> None:
    """Drake (SymbolicVectorSystem + ZeroOrderHold + MatrixGain, all C++) against numpy RK4."""
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import LogVectorOutput, MatrixGain, ZeroOrderHold

    from edubal_drake.analysis.design import design_lqr4
    from edubal_drake.analysis.linearize import linearize_servo_plant
    from edubal_drake.analysis.nonlinear import paper_symbolic_system
    from edubal_drake.params import Params

    params = Params()
    K = design_lqr4(linearize_servo_plant(params)).ravel()
    x0 = np.radians([-55.0, 0.0, 5.0, 0.0])

    def drake_run():
        builder = DiagramBuilder()
        plant = builder.AddSystem(paper_symbolic_system(params))
        gain = builder.AddSystem(MatrixGain(-K.reshape(1, 4)))
        hold = builder.AddSystem(ZeroOrderHold(5e-3, 1))
        builder.Connect(plant.get_output_port(), gain.get_input_port())
        builder.Connect(gain.get_output_port(), hold.get_input_port())
        builder.Connect(hold.get_output_port(), plant.get_input_port())
        log = LogVectorOutput(plant.get_output_port(), builder, 5e-3)
        diagram = builder.Build()
        simulator = Simulator(diagram)
        simulator.get_mutable_context().SetContinuousState(x0)
        simulator.AdvanceTo(duration)
        return log.FindLog(simulator.get_context())

    t_drake = _best_of(drake_run, repeat=3)
    t_numpy = _best_of(lambda: _numpy_reduced_loop(params, K, x0, duration), repeat=3)
    log = drake_run()
    ref = _numpy_reduced_loop(params, K, x0, duration)
    idx = np.round(log.sample_times() / 1e-3).astype(int)
    diff = np.max(np.abs(log.data().T - ref[idx]))
    print(f"reduced loop (paper servo + sampled LQR), {duration:.0f} s: Drake {t_drake * 1e3:7.1f} ms, "
          f"numpy RK4 {t_numpy * 1e3:7.1f} ms, Drake/numpy = {t_drake / t_numpy:5.2f} (target <= 2); "
          f"max state difference {diff:.1e}")


def main() -> None:
    print("edubal-drake benchmarks (ratios are against a reference in this run)")
    bench_linearization()
    bench_reproduction()
    bench_reduced_loop()
    bench_full_loop()


if __name__ == "__main__":
    main()
