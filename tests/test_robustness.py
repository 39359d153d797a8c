"""Parametric robustness: batched checks against Drake, boundaries against margins."""

from __future__ import annotations

import concurrent.futures

import numpy as np
import pytest

from edubal_drake.analysis.margins import analyse_margins
from edubal_drake.analysis.robust.sampled import (
    Uncertain,
    monte_carlo,
    stability_map,
    stability_measure,
    worst_case,
)
from edubal_drake.controllers import ControllerConfig, design_controller
from edubal_drake.design import design_lqr4
from edubal_drake.linearize import linearize_servo_plant
from edubal_drake.params import Params, replace

P = Params()
MODEL = linearize_servo_plant(P)
K4 = design_lqr4(MODEL).ravel()
BOX = [Uncertain("robot.l", 0.04, 0.2), Uncertain("servo.t_em", 0.03, 0.4),
       Uncertain("robot.r", 0.03, 0.05)]


def test_batched_measure_equals_drake_linearization():
    """Each sample's eigenvalues from the batched closed form against Drake's Linearize."""
    mc = monte_carlo(P, BOX, K4, n=12, seed=5)
    for i in range(12):
        changes = {k: float(v[i]) for k, v in mc.samples.items()}
        model = linearize_servo_plant(replace(P, **changes))
        drake = np.linalg.eigvals(model.A - model.B @ K4.reshape(1, 4)).real.max()
        assert mc.measure[i] == pytest.approx(drake, rel=1e-7, abs=1e-9)


def test_sampled_measure_with_delay_equals_the_firmware_design_model():
    from edubal_drake.design import delay_augment, zoh_discretize

    gains = design_controller(ControllerConfig(delay_samples=1), Params())
    Ad, Bd = delay_augment(*zoh_discretize(MODEL.A, MODEL.B, gains.period))
    expected = np.abs(np.linalg.eigvals(Ad - Bd @ gains.state_feedback.reshape(1, -1))).max() - 1
    got = stability_measure(P, {"robot.l": np.array([P.robot.l])}, gains.state_feedback, 200.0, 1)[0]
    assert got == pytest.approx(expected, rel=1e-9, abs=1e-12)


def test_servo_gain_boundary_is_the_lower_gain_margin():
    """Scaling the servo gain K scales the loop at the plant input: the destabilizing K
    found by the eigenvalue sweep equals the frequency-domain lower gain margin."""
    lower = analyse_margins(MODEL, K4).loops[0].gain_margin_lower
    lo, hi = 0.05, 1.0
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        stable = stability_measure(P, {"servo.K": np.array([mid])}, K4)[0] < 0
        lo, hi = (lo, mid) if stable else (mid, hi)
    assert hi == pytest.approx(lower, rel=1e-3)


def test_worst_case_finds_the_destabilizing_corner():
    box = [Uncertain("servo.K", 0.3, 1.5), Uncertain("robot.l", 0.07, 0.1)]
    result = worst_case(P, box, K4, seed=1)
    assert result.destabilizing
    assert result.values["servo.K"] == pytest.approx(0.3, abs=1e-6)  # weakest actuator
    nominal_box = [Uncertain("servo.K", 0.9, 1.1), Uncertain("robot.l", 0.08, 0.09)]
    assert not worst_case(P, nominal_box, K4, seed=1).destabilizing


def test_monte_carlo_is_seeded_and_executor_agrees():
    serial = monte_carlo(P, BOX, K4, n=3000, seed=11, chunk_size=700)
    again = monte_carlo(P, BOX, K4, n=3000, seed=11, chunk_size=1000)
    with concurrent.futures.ThreadPoolExecutor(2) as pool:
        pooled = monte_carlo(P, BOX, K4, n=3000, seed=11, chunk_size=500, executor=pool)
    assert np.array_equal(serial.measure, again.measure)
    assert np.array_equal(serial.measure, pooled.measure)


def test_confidence_interval_is_scipys_wilson_interval():
    from scipy.stats import binomtest

    mc = monte_carlo(P, BOX, K4, n=3000, seed=11)
    stable = int(mc.stable.sum())
    assert 0 < stable < mc.n  # a box with both outcomes
    ci = binomtest(stable, mc.n).proportion_ci(confidence_level=0.95, method="wilson")
    lo, hi = mc.confidence_interval()
    assert (lo, hi) == pytest.approx((ci.low, ci.high), rel=1e-3)


def test_progress_is_reported():
    calls = []
    monte_carlo(P, BOX, K4, n=1000, chunk_size=300, progress=lambda done, total: calls.append(done))
    assert calls == [300, 600, 900, 1000]


def test_stability_map_against_drake_at_grid_points():
    """Map entries (row: t_em, column: l) against Drake's linearization at those parameters."""
    xs, ys, m = stability_map(P, Uncertain("robot.l", 0.02, 0.3), Uncertain("servo.t_em", 0.02, 0.5),
                              K4, points=21)
    assert m.shape == (21, 21)
    assert (m < 0).any() and (m > 0).any()  # the map crosses the boundary
    for i, j in [(0, 0), (3, 17), (10, 10), (20, 5), (15, 20), (7, 2)]:
        model = linearize_servo_plant(replace(P, **{"robot.l": xs[j], "servo.t_em": ys[i]}))
        drake = np.linalg.eigvals(model.A - model.B @ K4.reshape(1, 4)).real.max()
        assert m[i, j] == pytest.approx(drake, rel=1e-7, abs=1e-9)


@pytest.mark.parametrize("name", ["pid", "lqg_observer", "lqi_state_space"])
def test_dynamic_law_measure_against_the_ideal_model(name):
    """For a dynamic law with its delay: the batched closed form against the spectral radius of
    the ideal model's frame map (built by probing the loop sample by sample, with Drake's
    linearization of the perturbed parameters)."""
    from edubal_drake.analysis.models.as_run import ideal_model
    from edubal_drake.controllers import load_controller

    from .conftest import REPO

    designed = design_controller(load_controller(REPO / "examples" / "controllers" / f"{name}.yaml"), P)
    values = {"robot.l": np.array([0.06, 0.0857, 0.12]), "servo.t_em": np.array([0.15, 0.0994, 0.07])}
    got = stability_measure(P, values, designed)
    for i in range(3):
        params = replace(P, **{k: float(v[i]) for k, v in values.items()})
        F = ideal_model(linearize_servo_plant(params), designed).closed_loop()
        assert got[i] == pytest.approx(np.abs(np.linalg.eigvals(F)).max() - 1, rel=1e-7, abs=1e-10)


@pytest.mark.parametrize("bad", [dict(key="robot.mass", low=0, high=1), dict(key="robot.l", low=2, high=1),
                                 dict(key="robot.l", low=0, high=1, distribution="normal"),
                                 dict(key="robot.m", low=-1, high=1),
                                 dict(key="controller.delay_samples", low=-1, high=2),
                                 dict(key="controller.delay_samples", low=0, high=25),
                                 dict(key="controller.rate_hz", low=0, high=200)])
def test_bad_uncertainty_is_named(bad):
    with pytest.raises(ValueError, match="uncertainty"):
        Uncertain(**bad)


def test_monte_carlo_on_a_local_dask_cluster():
    """The same sweep on a Dask cluster (workers in other processes, over TCP) gives
    bit-identical results."""
    import distributed
    serial = monte_carlo(P, BOX, K4, n=4000, seed=2, chunk_size=1000)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:
        with distributed.Client(cluster) as client:
            assert cluster.scheduler_address.startswith("tcp://127.0.0.1")
            on_dask = monte_carlo(P, BOX, K4, n=4000, seed=2, chunk_size=1000,
                                  executor=client.get_executor())
    assert np.array_equal(serial.measure, on_dask.measure)
