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
    from edubal_drake.linearize import closed_form_model, linearize_servo_plant
    from edubal_drake.params import Params

    params = Params()
    t_drake = _best_of(lambda: linearize_servo_plant(params), repeat=5)
    t_closed = _best_of(lambda: closed_form_model(params), repeat=5, number=200)
    print(f"linearize (build diagram + AutoDiff Linearize): {t_drake * 1e3:8.2f} ms; "
          f"closed form {t_closed * 1e6:7.1f} us; ratio {t_drake / t_closed:8.0f}x")


def bench_reproduction() -> None:
    """The whole paper reproduction (with rounding corners) vs one linearization."""
    from edubal_drake.analysis.reproduce import reproduce
    from edubal_drake.linearize import linearize_servo_plant
    from edubal_drake.params import Params

    t_lin = _best_of(lambda: linearize_servo_plant(Params()), repeat=3)
    t_rep = _best_of(lambda: reproduce(Params()), repeat=2)
    print(f"paper reproduction (9 parameter sets): {t_rep:8.3f} s; "
          f"{t_rep / t_lin:6.1f} linearizations")


def bench_full_loop(duration: float = 10.0) -> None:
    """The full closed loop (station + firmware: 1 kHz PI, 200 Hz LQR, estimator, supervisor).

    Issue 11's targets: the rolling plant at least 25x real time and within 2.5x the cost per
    simulated second of a plain numpy RK4 of the reduced model (the reference, measured here
    in the same run); the contact plant at least 10x. Measured for the modular diagrams (the
    reference the fused ones reproduce bit for bit, tests/test_fused.py) and the fused ones.
    """
    import math

    from edubal_drake.closed_loop import build_closed_loop, simulate
    from edubal_drake.controllers import ControllerConfig
    from edubal_drake.design import design_lqr4
    from edubal_drake.linearize import linearize_servo_plant
    from edubal_drake.params import Params
    from edubal_drake.station import StationOptions

    params = Params()
    params.supervisor.start_armed = True
    K = design_lqr4(linearize_servo_plant(params)).ravel()
    x0 = np.radians([-55.0, 0.0, 5.0, 0.0])
    t_numpy = _best_of(lambda: _numpy_reduced_loop(params, K, x0, duration), repeat=3)
    print(f"reference: numpy RK4 reduced loop, {duration:.0f} s simulated: {t_numpy:6.2f} s wall, "
          f"{duration / t_numpy:5.1f}x real time")
    for plant, target in (("rolling", 25.0), ("contact", 10.0)):
        for fused in (False, True):
            options = StationOptions(plant=plant, initial_theta=params.robot.equilibrium_tilt
                                     + math.radians(3))
            loop = build_closed_loop(params, ControllerConfig(type="lqr4"), options, fused=fused)
            simulate(loop, 0.05)  # compile and warm up outside the timing
            wall = _best_of(lambda loop=loop: simulate(loop, duration), repeat=2)
            factor = duration / wall
            label = "fused " + "+".join(loop.fused) if loop.fused else "modular"
            verdict = "met" if factor >= target and (plant != "rolling" or wall <= 2.5 * t_numpy) \
                else "NOT met"
            print(f"full closed loop, {plant} plant, {label:22s}: {wall:6.2f} s wall, "
                  f"real-time factor {factor:5.1f}x (target {target:.0f}x), "
                  f"{wall / t_numpy:5.2f}x the numpy reference (target 2.5x): {verdict}")


def _numpy_reduced_loop(params, K, x0, duration, h=1e-3, control_period=5e-3):
    """Plain numpy: RK4 at h on the paper's nonlinear model, u = -K x held for control_period."""
    from edubal_drake.analysis.models.nonlinear import paper_dynamics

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


def _reduced_loop(params, K, x0, log_period=None):
    """Simulator of the paper's nonlinear model (C++ SymbolicVectorSystem) with u = -K x held
    at 200 Hz (ZeroOrderHold, MatrixGain), from x0; and the state logger (or None)."""
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import LogVectorOutput, MatrixGain, ZeroOrderHold

    from edubal_drake.analysis.models.nonlinear import paper_symbolic_system

    builder = DiagramBuilder()
    plant = builder.AddSystem(paper_symbolic_system(params))
    gain = builder.AddSystem(MatrixGain(-np.asarray(K).reshape(1, 4)))
    hold = builder.AddSystem(ZeroOrderHold(5e-3, 1))
    builder.Connect(plant.get_output_port(), gain.get_input_port())
    builder.Connect(gain.get_output_port(), hold.get_input_port())
    builder.Connect(hold.get_output_port(), plant.get_input_port())
    log = LogVectorOutput(plant.get_output_port(), builder, log_period) if log_period else None
    simulator = Simulator(builder.Build())
    simulator.get_mutable_context().SetContinuousState(x0)
    return simulator, log


def bench_reduced_loop(duration: float = 10.0) -> None:
    """Drake (SymbolicVectorSystem + ZeroOrderHold + MatrixGain, all C++) against numpy RK4."""

    from edubal_drake.design import design_lqr4
    from edubal_drake.linearize import linearize_servo_plant
    from edubal_drake.params import Params

    params = Params()
    K = design_lqr4(linearize_servo_plant(params)).ravel()
    x0 = np.radians([-55.0, 0.0, 5.0, 0.0])

    def drake_run():
        simulator, log = _reduced_loop(params, K, x0, log_period=5e-3)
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


def bench_robustness() -> None:
    """Batched linear stability checks per second (continuous and 200 Hz with a 1-sample delay)."""
    from edubal_drake.analysis.robust.sampled import Uncertain, monte_carlo
    from edubal_drake.controllers import ControllerConfig, design_controller
    from edubal_drake.design import design_lqr4
    from edubal_drake.linearize import linearize_servo_plant
    from edubal_drake.params import Params

    params = Params()
    model = linearize_servo_plant(params)
    box = [Uncertain("robot.l", 0.06, 0.11), Uncertain("servo.t_em", 0.07, 0.13),
           Uncertain("robot.m", 0.8, 1.1)]
    n = 100_000
    for label, K, rate, delay in (
            ("continuous", design_lqr4(model).ravel(), None, 0),
            ("sampled 200 Hz, delay 1",
             design_controller(ControllerConfig(delay_samples=1), params).state_feedback, 200.0, 1)):
        t = _best_of(lambda: monte_carlo(params, box, K, n=n, rate_hz=rate, delay_samples=delay,
                                         chunk_size=20_000), repeat=2)
        print(f"linear robustness checks, {label}: {n / t:10.0f} per second (target 50000)")


def bench_nonlinear_monte_carlo(samples: int = 40, duration: float = 5.0) -> None:
    """Nonlinear simulations (paper model, sampled LQR, C++ systems) per minute."""

    from edubal_drake.design import design_lqr4
    from edubal_drake.linearize import linearize_servo_plant
    from edubal_drake.params import Params, replace

    nominal = Params()
    K = design_lqr4(linearize_servo_plant(nominal)).ravel()
    rng = np.random.default_rng(0)
    start = time.perf_counter()
    diverged = 0
    for _ in range(samples):
        p = replace(nominal, **{"robot.l": rng.uniform(0.07, 0.1), "servo.t_em": rng.uniform(0.08, 0.12)})
        x0 = np.radians([rng.uniform(-60, 60), 0.0, rng.uniform(-15, 15), 0.0])
        simulator, _ = _reduced_loop(p, K, x0)
        simulator.AdvanceTo(duration)
        diverged += int(abs(simulator.get_context().get_continuous_state_vector().GetAtIndex(2)) > 1)
    wall = time.perf_counter() - start
    print(f"nonlinear Monte Carlo ({duration:.0f} s each): {samples / wall * 60:8.0f} simulations "
          f"per minute ({diverged} of {samples} fell)")


def bench_margins() -> None:
    """One margin analysis (every loop-breaking point of one model, plus the multi-loop disk
    margin) against python-control's ``stability_margins`` of one loop of the same model
    (target: 0.2 s per model)."""
    import control

    from edubal_drake.analysis.margins import IDEAL_POINTS, analyse_model_margins
    from edubal_drake.analysis.models.as_run import as_run_model, ideal_model
    from edubal_drake.controllers import ControllerConfig, design_controller
    from edubal_drake.params import Params

    params = Params()
    controller = design_controller(ControllerConfig(type="lqr4", delay_samples=1), params)
    analyse_model_margins(ideal_model(params, controller), points=IDEAL_POINTS)  # warm up
    for name, model, points in (("ideal", ideal_model(params, controller), IDEAL_POINTS),
                                ("as_run", as_run_model(params, controller), None)):
        t_ours = _best_of(lambda: analyse_model_margins(model, points=points), repeat=3)
        loop = model.broken("controller output" if name == "as_run" else "plant input").to_control()
        t_ctrl = _best_of(lambda: control.stability_margins(loop), repeat=3, number=5)
        n = len(points or model.points)
        verdict = "met" if t_ours <= 0.2 else "NOT met"
        print(f"margin analysis, {name} model ({loop.nstates} states, {n} points + multi-loop): "
              f"{t_ours * 1e3:7.1f} ms (target 200 ms): {verdict}; python-control stability_margins "
              f"of one point {t_ctrl * 1e3:6.1f} ms; ours per point {t_ours / (n + 1) / t_ctrl:5.2f}x it")


def bench_scenario_monte_carlo(runs: int = 1000, scenario: str = "siso-step") -> None:
    """Monte Carlo of the full firmware loop: ``runs`` runs of a 10 s scenario on a process pool
    (issue 11's target: 1,000 within 5 minutes on 2 cores). Reference in the same run: the
    numpy RK4 reduced loop for the same simulated time, on one core."""
    import os

    from edubal_drake.analysis.robust.sampled import Uncertain
    from edubal_drake.analysis.robust.scenario_monte_carlo import process_pool, scenario_monte_carlo
    from edubal_drake.controllers import Lqr
    from edubal_drake.design import design_lqr4
    from edubal_drake.linearize import linearize_servo_plant
    from edubal_drake.params import Params
    from edubal_drake.scenarios import get_scenario

    params = Params()
    duration = get_scenario(scenario).duration
    K = design_lqr4(linearize_servo_plant(params)).ravel()
    t_numpy = _best_of(lambda: _numpy_reduced_loop(params, K, np.radians([5, 0, 5, 0]), duration),
                       repeat=2)
    box = [Uncertain("robot.m", 0.85, 1.05), Uncertain("robot.l", 0.075, 0.095)]
    workers = os.cpu_count() or 1
    start = time.perf_counter()
    with process_pool(workers) as pool:
        result = scenario_monte_carlo(params, Lqr(type="lqr3_siso"), scenario, box, n=runs,
                                      executor=pool)
    wall = time.perf_counter() - start
    per_run = wall * workers / runs
    print(f"full-loop Monte Carlo, {runs} runs of {scenario} ({duration:.0f} s each), {workers} "
          f"worker processes: {wall:6.1f} s wall (target 300 s): "
          f"{'met' if wall <= 300 else 'NOT met'}; {per_run:5.3f} core-s a run = "
          f"{per_run / t_numpy:5.2f}x the numpy reduced loop; {int(result.passed.sum())} passed")


def bench_verify() -> None:
    """Wall time of `edubal verify` on the default spec against `edubal paper` in the same run
    (issue 23.4's target: 5x)."""
    import subprocess
    import sys
    import tempfile

    paper = _edubal_paper_seconds()
    with tempfile.TemporaryDirectory() as out:
        start = time.perf_counter()
        # The default spec holds the paper's LQR to its margins as it runs: it fails (exit 1).
        result = subprocess.run([sys.executable, "-m", "edubal_drake", "verify", "--out", out],
                                capture_output=True)
        if result.returncode not in (0, 1):
            raise RuntimeError(f"edubal verify failed: {result.stderr.decode()[-500:]}")
        seconds = time.perf_counter() - start
        ratio = seconds / paper
        print(f"edubal verify (default spec, both models): {seconds:6.1f} s wall, "
              f"{ratio:.1f}x edubal paper ({paper:.2f} s; target 5x): "
              f"{'met' if ratio <= 5 else 'NOT met'}")


def bench_robust_bounds() -> None:
    """Issue 24.3's target: on the paper spec's 4-parameter box, the robust stability margin's
    bounds (both models) and the worst plant-input disk margin's (ideal) within 5 % of each
    other in at most 10x `edubal paper` (the budget each is given here)."""
    from edubal_drake.analysis.models.as_run import as_run_model
    from edubal_drake.analysis.robust import robust_stability_margin, worst_case_disk_margin
    from edubal_drake.analysis.robust.families import IDEAL_KEYS, AsRunFamily, IdealFamily
    from edubal_drake.analysis.robust.sampled import AS_RUN_KEYS
    from edubal_drake.controllers import design_controller
    from edubal_drake.shipped import examples_path
    from edubal_drake.verify.spec import load_spec, spec_params, spec_uncertainty

    paper = _edubal_paper_seconds()
    budget = 10 * paper
    spec = load_spec(examples_path() / "specs" / "paper_lqr4.yaml")
    params = spec_params(spec)
    designed = design_controller(spec.controller, params)
    box = spec_uncertainty(spec)
    ideal = IdealFamily(params, [u for u in box if u.key in IDEAL_KEYS], designed)
    as_run = AsRunFamily(params, [u for u in box if u.key in AS_RUN_KEYS],
                         as_run_model(params, designed))
    rows = []
    for label, run in (
            ("robust stability margin, ideal", lambda: robust_stability_margin(ideal, seconds=budget)),
            ("robust stability margin, as run", lambda: robust_stability_margin(as_run, seconds=budget)),
            ("worst-case disk margin, ideal", lambda: worst_case_disk_margin(ideal, seconds=budget))):
        start = time.perf_counter()
        r = run()
        seconds = time.perf_counter() - start
        gap = (r.upper - r.lower) / r.upper if r.upper > 0 else float("inf")
        rows.append(gap <= 0.05 and seconds <= budget * 1.05)
        print(f"{label}: [{r.lower:.3g}, {r.upper:.3g}], gap {gap:.0%} in {seconds:5.1f} s = "
              f"{seconds / paper:.1f}x edubal paper (target: gap <= 5 % within 10x): "
              f"{'met' if rows[-1] else 'NOT met'}")


def bench_batch(workers: int = 2) -> None:
    """A course's batch (examples/course: 15 specs) on ``workers`` processes against the same
    specs verified one by one, each by its own `edubal verify SPEC` (issue 25's target: 1.7x
    on 2 cores)."""
    import os
    import subprocess
    import sys
    import tempfile
    from pathlib import Path

    course = Path(__file__).resolve().parents[1] / "examples" / "course"
    specs = sorted((course / "students").glob("*/spec.yaml"))
    env = {**os.environ, "EDUBAL_PROGRESS": "0", "MPLBACKEND": "Agg"}
    with tempfile.TemporaryDirectory() as out:
        start = time.perf_counter()
        for spec in specs:
            result = subprocess.run([sys.executable, "-m", "edubal_drake", "verify", str(spec),
                                     "--base", "course.yaml", "--out", f"{out}/one"],
                                    cwd=course, env=env, capture_output=True)
            if result.returncode not in (0, 1, 2):
                raise RuntimeError(f"edubal verify {spec}: {result.stderr.decode()[-500:]}")
        single = time.perf_counter() - start
        start = time.perf_counter()
        result = subprocess.run([sys.executable, "-m", "edubal_drake", "verify", "students",
                                 "--base", "course.yaml", "--out", f"{out}/batch",
                                 "--workers", str(workers)], cwd=course, env=env,
                                capture_output=True)
        if result.returncode not in (0, 1, 2):
            raise RuntimeError(f"edubal verify students: {result.stderr.decode()[-500:]}")
        batch = time.perf_counter() - start
    ratio = single / batch
    print(f"edubal verify of a course ({len(specs)} specs): one by one {single:6.1f} s, batch on "
          f"{workers} workers {batch:6.1f} s: {ratio:.2f}x (target 1.7x): "
          f"{'met' if ratio >= 1.7 else 'NOT met'}")


def _drake_roa_taylor(params, K, P):
    """Drake's RegionOfAttraction on the Taylor-3 closed loop (no saturation), same quadratic V."""
    import math

    from pydrake.symbolic import TaylorExpand, Variable, cos, sin
    from pydrake.systems.analysis import RegionOfAttraction, RegionOfAttractionOptions
    from pydrake.systems.primitives import SymbolicVectorSystem

    from edubal_drake.analysis.models.nonlinear import paper_dynamics

    x = [Variable(n) for n in ("phi", "phi_d", "theta", "theta_d")]
    u = -sum(K[i] * x[i] for i in range(4))
    f = paper_dynamics(params, x, u, sin=sin, cos=cos)
    env = {xi: 0.0 for xi in x}
    f3 = [TaylorExpand(fi, env, 3) for fi in f]
    system = SymbolicVectorSystem(state=x, dynamics=f3)
    options = RegionOfAttractionOptions()
    options.lyapunov_candidate = sum(P[i, j] * x[i] * x[j] for i in range(4) for j in range(4))
    options.state_variables = x
    V = RegionOfAttraction(system, system.CreateDefaultContext(), options)
    # V is normalized to a level of 1: the certified tilt is 1/sqrt of its theta coefficient
    return 1.0 / math.sqrt(V.Substitute({x[0]: 0, x[1]: 0, x[3]: 0, x[2]: 1}).Evaluate())


def _edubal_paper_seconds() -> float:
    """Wall time of an `edubal paper` process (the reference of the ROA time target)."""
    import subprocess
    import sys
    import tempfile

    with tempfile.TemporaryDirectory() as out:
        start = time.perf_counter()
        result = subprocess.run([sys.executable, "-m", "edubal_drake", "paper", "--out", out],
                                capture_output=True)
        if result.returncode != 0:
            raise RuntimeError(f"edubal paper failed: {result.stderr.decode()[-500:]}")
        return time.perf_counter() - start


def bench_roa() -> None:
    """Region-of-attraction certificates: time against 2x an `edubal paper` process measured in
    this run (issue 14's target), certified / simulated tilt (targets 0.6 saturated, 0.5
    unsaturated), volume and falsification; the polytopic LMI (what verify uses), the SOS
    certificate of the same claim, the sampled-data certificate of the firmware's 200 Hz loop,
    and Drake's RegionOfAttraction on the Taylor-3 polynomial loop (no saturation, same V)."""
    import math

    from edubal_drake.analysis.roa.continuous import (
        ClosedLoopSimulator,
        certify_roa,
        simulated_volume_fraction,
    )
    from edubal_drake.analysis.roa.falsification import (
        falsify_certificate,
        falsify_sampled_certificate,
    )
    from edubal_drake.analysis.roa.polytopic import certify_roa_polytopic
    from edubal_drake.analysis.roa.sampled import (
        certify_sampled_roa,
        sampled_loop,
        sampled_recoverable_tilt,
        sampled_volume_fraction,
    )
    from edubal_drake.controllers import ControllerConfig, design_controller
    from edubal_drake.params import Params

    reference = _edubal_paper_seconds()
    print(f"ROA reference: one `edubal paper` process {reference:5.2f} s; time target 2x = "
          f"{2 * reference:5.2f} s")
    params = Params()
    K = design_controller(ControllerConfig(type="lqr4", design="continuous"), params).state_feedback
    unsaturated = None
    for saturation in (True, False):
        label = "saturated" if saturation else "unsaturated"
        target = 0.6 if saturation else 0.5
        simulated = None
        for method, certify in (("polytopic LMI", certify_roa_polytopic), ("SOS", certify_roa)):
            start = time.perf_counter()
            cert = certify(params, K, saturation=saturation)
            seconds = time.perf_counter() - start
            if simulated is None:
                sim = ClosedLoopSimulator(params, K, cert.u_max)
                simulated = sim.boundary_along([0, 0, 1, 0], limit=math.pi / 2 - 1e-3)
            ratio = cert.certified_tilt / simulated
            print(f"ROA {method} ({label}): {seconds:5.2f} s = {seconds / reference:4.2f}x "
                  f"`edubal paper` (target 2x: {'met' if seconds <= 2 * reference else 'NOT met'}"
                  f"), {cert.solves} SDPs; certified {math.degrees(cert.certified_tilt):5.1f} deg "
                  f"/ simulated {math.degrees(simulated):5.1f} deg = {ratio:4.2f} (target "
                  f"{target}: {'met' if ratio >= target else 'NOT met'})")
            if method == "polytopic LMI":
                if not saturation:
                    unsaturated = (cert, seconds)
                volume = simulated_volume_fraction(params, cert, samples=512)
                box = ", ".join(f"{b:.3g}" for b in volume.box)
                print(f"  volume: {volume.fraction:.3f} of the simulated region of attraction in "
                      f"the box +-({box}) (phi rad, phi_d rad/s, theta rad, theta_d rad/s) is "
                      f"certified ({volume.samples} Sobol samples, {volume.converging} converge;"
                      f" half of them: {volume.fraction_half:.3f}; {volume.seconds:.1f} s)")
                found = falsify_certificate(params, cert)
                print(f"  falsification: "
                      f"{'COUNTEREXAMPLE' if found.counterexample else 'none found'} (max "
                      f"V_dot/V {found.worst_vdot_ratio:.3g} 1/s, max growth of V "
                      f"{found.worst_growth:.6f}, {found.evaluations} evaluations, "
                      f"{found.seconds:.1f} s)")
        loop = sampled_loop(params, K=K, period=0.005, delay=1, saturation=saturation)
        start = time.perf_counter()
        cert = certify_sampled_roa(params, loop)
        seconds = time.perf_counter() - start
        tilt = sampled_recoverable_tilt(params, loop)
        found = falsify_sampled_certificate(params, cert)
        volume = sampled_volume_fraction(params, cert, samples=512)
        print(f"ROA sampled-data, 200 Hz + 1 sample of delay ({label}): {seconds:5.2f} s = "
              f"{seconds / reference:4.2f}x `edubal paper`, {cert.solves} SDPs; certified "
              f"{math.degrees(cert.certified_tilt):5.1f} deg / simulated (sampled loop) "
              f"{math.degrees(tilt):5.1f} deg = {cert.certified_tilt / tilt:4.2f}; volume "
              f"{volume.fraction:.3f} of the sampled loop's simulated region ({volume.converging}"
              f" of {volume.samples} Sobol samples converge; half: {volume.fraction_half:.3f}); "
              f"falsification: {'COUNTEREXAMPLE' if found.counterexample else 'none found'}")
    cert, seconds = unsaturated
    start = time.perf_counter()
    tilt = _drake_roa_taylor(params, K, cert.P)
    t_drake = time.perf_counter() - start
    print(f"  reference: Drake RegionOfAttraction (Taylor-3 truncation, no saturation, the "
          f"polytopic V's shape): {t_drake:5.1f} s, tilt {math.degrees(tilt):5.1f} deg; the "
          f"unsaturated polytopic certificate (true model) {math.degrees(cert.certified_tilt):5.1f}"
          f" deg in {seconds / t_drake:5.3f}x its time")


def bench_link(seconds: float = 3.0) -> None:
    """Loopback link: round trip through the emulator against a raw UDP echo, telemetry rate.

    Targets: 1 kHz sustained telemetry, under 1 ms median added latency. The
    reference is a bare UDP echo process measured in the same run; the
    protocol round trip (a heartbeat echoed by the emulator's robot link)
    includes waiting for the robot's next 1 ms tick.
    """
    import re
    import subprocess
    import sys

    from edubal_drake.hardware import protocol as P
    from edubal_drake.hardware.transport import UdpTransport

    echo_code = ("import socket;s=socket.socket(socket.AF_INET,socket.SOCK_DGRAM);"
                 "s.bind(('127.0.0.1',0));print(s.getsockname()[1],flush=True)\n"
                 "while True:\n d,a=s.recvfrom(4096);s.sendto(d,a)")
    echo = subprocess.Popen([sys.executable, "-c", echo_code], stdout=subprocess.PIPE, text=True)
    port = int(echo.stdout.readline())
    sock = UdpTransport(("127.0.0.1", 0), ("127.0.0.1", port))

    def round_trips(transport, make, is_reply, n=2000):
        out = []
        for _ in range(n):
            t0 = time.perf_counter()
            transport.send(make(t0))
            got = False
            while not got and time.perf_counter() - t0 < 0.1:
                got = any(is_reply(d) for d, _ in transport.receive())
            if got:
                out.append(time.perf_counter() - t0)
            time.sleep(0.0005)
        return np.array(out)

    frame = P.encode_frame(P.Heartbeat(0), 1, 1, 1, 0)
    raw = round_trips(sock, lambda t: frame, lambda d: d == frame)
    echo.kill()
    sock.close()

    from edubal_drake.hardware.host_link import HostLink

    emu = subprocess.Popen([sys.executable, "-m", "edubal_drake", "emulate", "--bind", "127.0.0.1:0",
                            "--loop", "host", "--duration", str(seconds + 6), "--wait", "30"],
                           stdout=subprocess.PIPE, text=True)
    port = int(re.search(r":(\d+) ", emu.stdout.readline()).group(1))
    link = UdpTransport(("127.0.0.1", 0), ("127.0.0.1", port))
    host = HostLink(link, 1, None, P.LOOP_HOST, P.MsgType.TELEMETRY)
    host.connect(30.0)
    stamp = [0]

    def heartbeat(t):
        stamp[0] += 1
        return host.endpoint.frame(P.Heartbeat(stamp[0]), 0)

    def is_echo(d):
        f = host.endpoint.accept(d, ("127.0.0.1", port), 0)
        return f is not None and f.type == P.MsgType.HEARTBEAT and f.message().time_us == stamp[0]

    proto = round_trips(link, heartbeat, is_echo)
    # sustained telemetry while commanding at 1 kHz
    count, start = 0, time.perf_counter()
    next_send = start
    while time.perf_counter() - start < seconds:
        now = time.perf_counter()
        if now >= next_send:
            host.send(P.MotorCommand((0.0, 0.0)), now)
            next_send += 0.001
        count += sum(1 for f in host.receive(now) if f.type == P.MsgType.TELEMETRY)
        time.sleep(0.0001)
    rate = count / seconds
    emu.kill()
    link.close()
    added = (np.median(proto) - np.median(raw)) * 1e3
    print(f"link round trip: raw UDP echo median {np.median(raw) * 1e3:6.3f} ms; through the "
          f"emulator {np.median(proto) * 1e3:6.3f} ms (p95 {np.percentile(proto, 95) * 1e3:.3f}); "
          f"added {added:6.3f} ms (target < 1 ms), {np.median(proto) / np.median(raw):5.1f}x raw")
    print(f"telemetry: {rate:7.1f} frames/s sustained over {seconds:g} s (target 1000)")
    bench_flood()
    bench_recorded_hellos()


def bench_firmware_cost() -> None:
    """The C firmware on a Cortex-M4F in QEMU (processor in the loop, issue 21): instructions
    a 1 kHz tick for every example controller the C firmware runs, as a share of the
    F28069M's 90000 cycles a tick (the reference); bit-exactness against the host build; the
    core's size. Controllers whose worst tick would not fit are named."""
    import sys
    from pathlib import Path

    repo = Path(__file__).resolve().parents[1]
    sys.path.insert(0, str(repo / "analysis"))
    import firmware_cost

    data = firmware_cost.measure(repo / "examples" / "controllers")
    print("firmware on a Cortex-M4F (QEMU -icount, push scenario):")
    print(firmware_cost.markdown(data), end="")
    bad = [name for name, row in data["controllers"].items() if not row["fits"]]
    inexact = [name for name, row in data["controllers"].items() if row["differences"]]
    print("  every controller fits" if not bad else f"  DO NOT FIT: {', '.join(bad)}")
    if inexact:
        print(f"  NOT BIT-EXACT against the host build: {', '.join(inexact)}")


def bench_flood(quiet: float = 2.0) -> None:
    """The robot's loop and the host's telemetry gaps, quiet and during a burst of 20 000
    foreign datagrams in 0.1 s (half random, half well-formed frames of the live session)."""
    import re
    import subprocess
    import sys

    from edubal_drake.hardware import protocol as P
    from edubal_drake.hardware.host_link import HostLink
    from edubal_drake.hardware.transport import UdpTransport

    emu = subprocess.Popen([sys.executable, "-m", "edubal_drake", "emulate", "--bind", "127.0.0.1:0",
                            "--duration", str(2 * quiet + 2), "--wait", "30",
                            "--key", "bench-key-0123456789"],
                           stdout=subprocess.PIPE, text=True)
    port = int(re.search(r":(\d+) ", emu.stdout.readline()).group(1))
    link = UdpTransport(("127.0.0.1", 0), ("127.0.0.1", port))
    host = HostLink(link, 1, b"bench-key-0123456789", P.LOOP_ROBOT, P.MsgType.STATE)
    host.connect(30.0)
    flood = ("import random, socket, struct, sys, time, zlib\n"
             "rng = random.Random(1); s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)\n"
             "session = int(sys.argv[2]); t0 = time.monotonic()\n"
             "for i in range(20000):\n"
             "    if i % 2: d = rng.randbytes(rng.randint(1, 120))\n"
             "    else:\n"
             f"        b = struct.pack('<HBBBHIIQH', 0xBAED, {P.VERSION}, 8, 1, 1, session, "
             "10**6 + i, 0, 1)"
             " + b'\\x01' + rng.randbytes(8)\n"
             "        d = b + struct.pack('<I', zlib.crc32(b))\n"
             "    s.sendto(d, ('127.0.0.1', int(sys.argv[1])))\n"
             "    if i % 2000 == 1999: time.sleep(max(0, t0 + 0.01 * (i + 1) / 2000 - time.monotonic()))\n")
    gaps = {"quiet": 0.0, "flood": 0.0}
    start = last = time.monotonic()
    attacker = None
    while time.monotonic() - start < 2 * quiet:
        now = time.monotonic()
        if attacker is None and now - start > quiet:
            attacker = subprocess.Popen([sys.executable, "-c", flood, str(port),
                                         str(host.endpoint.session.id)])
        if any(f.type == P.MsgType.STATE for f in host.receive(now)):
            phase = "flood" if attacker is not None else "quiet"
            gaps[phase] = max(gaps[phase], now - last)
            last = now
        host.send(P.Setpoint(), now)
        time.sleep(0.001)
    attacker.wait()
    out = emu.communicate(timeout=60)[0]
    link.close()
    period = re.search(r"loop period (.*?); work", out)
    print(f"flood (20 000 datagrams in 0.1 s): longest telemetry gap at the host quiet "
          f"{gaps['quiet'] * 1e3:.1f} ms, with the flood {gaps['flood'] * 1e3:.1f} ms; robot "
          f"{period.group(1) if period else '?'}")


def bench_recorded_hellos(flood_seconds: float = 3.0, reconnects: int = 5) -> None:
    """Issue 22's target: a host connects within 1 s while recorded HELLOs (valid tags, never
    seen) arrive at 20 000 a second. A new host's connect time (HELLO to its first STATE),
    quiet (the reference) and during the replay, while another host holds the session and
    sends setpoints; the robot's loop period and the connected host's longest telemetry gap."""
    import re
    import subprocess
    import sys

    from edubal_drake.hardware import protocol as P
    from edubal_drake.hardware.host_link import HostLink
    from edubal_drake.hardware.transport import UdpTransport

    key = b"bench-key-0123456789"
    recorded = " ".join(P.HostEndpoint(1, key).hello(0).hex() for _ in range(300))
    emu = subprocess.Popen([sys.executable, "-m", "edubal_drake", "emulate", "--bind", "127.0.0.1:0",
                            "--duration", str(4 * flood_seconds + 10), "--wait", "30",
                            "--key", key.decode()], stdout=subprocess.PIPE,
                           stderr=subprocess.DEVNULL, text=True)
    port = int(re.search(r":(\d+) ", emu.stdout.readline()).group(1))

    def new_host():
        return HostLink(UdpTransport(("127.0.0.1", 0), ("127.0.0.1", port)), 1, key,
                        P.LOOP_ROBOT, P.MsgType.STATE)

    def connect_time(host) -> float:
        start = time.monotonic()
        host.connect(10.0)
        return time.monotonic() - start

    quiet = [connect_time(new_host()) for _ in range(reconnects)]
    holder = new_host()
    holder.connect(10.0)
    replay = ("import socket, sys, time\n"
              "frames = [bytes.fromhex(h) for h in sys.argv[2].split()]\n"
              "s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM); t0 = time.monotonic(); i = 0\n"
              "while time.monotonic() < t0 + float(sys.argv[3]):\n"
              "    for _ in range(200): s.sendto(frames[i % 300], ('127.0.0.1', int(sys.argv[1]))); i += 1\n"
              "    time.sleep(max(0, t0 + 0.01 * i / 200 - time.monotonic()))\n"
              "print(i / (time.monotonic() - t0))\n")
    attacker = subprocess.Popen([sys.executable, "-c", replay, str(port), recorded,
                                 str(flood_seconds)], stdout=subprocess.PIPE, text=True)
    time.sleep(0.3)
    flooded, gap, last = [], 0.0, time.monotonic()
    while attacker.poll() is None and len(flooded) < reconnects:
        host = new_host()  # takes the session over from the holder: then it holds it
        flooded.append(connect_time(host))
        holder, last = host, time.monotonic()
        for _ in range(100):  # 0.1 s of External mode for the holder between connects
            now = time.monotonic()
            if any(f.type == P.MsgType.STATE for f in holder.receive(now)):
                gap, last = max(gap, now - last), now
            holder.send(P.Setpoint(), now)
            time.sleep(0.001)
    rate = float(attacker.communicate(timeout=60)[0] or "nan")
    emu.terminate()  # SIGTERM: the emulator prints its summary
    out = emu.communicate(timeout=60)[0]
    period = re.search(r"loop period (.*?); work", out)
    print(f"recorded HELLOs at {rate:,.0f}/s: a new host's connect time median "
          f"{np.median(flooded) * 1e3:.0f} ms, max {np.max(flooded) * 1e3:.0f} ms over "
          f"{len(flooded)} (target < 1 s), quiet {np.median(quiet) * 1e3:.0f} ms "
          f"({np.median(flooded) / np.median(quiet):.1f}x); the holder's longest telemetry gap "
          f"{gap * 1e3:.0f} ms; robot {period.group(1) if period else '?'}")


def main() -> None:
    print("edubal-drake benchmarks (ratios are against a reference in this run)")
    bench_linearization()
    bench_reproduction()
    bench_reduced_loop()
    bench_full_loop()
    bench_margins()
    bench_robustness()
    bench_nonlinear_monte_carlo()
    bench_roa()
    bench_link()
    bench_verify()
    bench_robust_bounds()
    bench_batch()
    bench_firmware_cost()
    bench_scenario_monte_carlo()


if __name__ == "__main__":
    main()
