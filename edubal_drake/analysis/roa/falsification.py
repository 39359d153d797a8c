"""Falsifying a region-of-attraction certificate: optimizers hunting for a counterexample.

A certificate (:class:`~edubal_drake.analysis.roa.continuous.RoaCertificate`) claims that V(x) = x' P x
decreases along every trajectory of the nonlinear closed loop u = sat(-K x) that starts in
{V <= rho}, so that every such trajectory stays in the set and converges. Sampling checks
that claim where the samples fall; a falsifier *searches* for where it fails:

* **pointwise**: maximize V_dot(x) / V(x) over the set (the true trigonometric model, the
  saturation, numpy), by differential evolution over the set (the unit ball mapped onto the
  ellipsoid) and a local polish of the best point, and again over its boundary V = rho alone
  (where the nonlinearity and the saturation weigh most; over the whole set the maximum is
  often the linear rate near the origin). The claim is that the maximum is negative; a point
  with V_dot >= 0 is a counterexample.
* **trajectories**: maximize the growth max_t V(x(t)) / V(x0) over initial states on the
  boundary V = rho (an adaptive Runge-Kutta integration over ``horizon`` seconds, scipy), then
  simulate the worst initial states to convergence with Drake (the ROA module's own
  simulator). The claim is growth <= 1 and convergence; anything else is a counterexample.

An empty search is evidence, not proof (the certificate is the proof); a search that
finds the counterexamples of a deliberately inflated set shows it can (tests/test_roa.py).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from ...params import Params

__all__ = ["Falsification", "falsify_certificate", "vdot_ratio", "trajectory_growth",
           "SampledFalsification", "falsify_sampled_certificate"]

#: A V_dot / V above this (1/s) is a counterexample (round-off of V_dot is far below).
VDOT_TOLERANCE = 1e-9
#: A growth max_t V(x(t)) / V(x0) above 1 + this is a counterexample (integration error of
#: the relative-tolerance-1e-10 integration is far below).
GROWTH_TOLERANCE = 1e-6


@dataclass
class Falsification:
    """The outcome of :func:`falsify_certificate`.

    Attributes
    ----------
    worst_vdot_ratio : float
        Largest V_dot / V found in the set [1/s] (negative: no counterexample).
    worst_point : ndarray (n,)
        Where it was found (n: the certificate's states).
    worst_boundary_vdot_ratio : float
        Largest V_dot / V found on the boundary V = rho alone (a separate search there).
    worst_growth : float
        Largest max_t V(x(t)) / V(x0) found from the boundary (at most 1: none).
    worst_start : ndarray (n,)
        Its initial state.
    confirmed : list of bool
        Whether each of the worst initial states converged in Drake's simulation.
    evaluations : int
        Model evaluations (pointwise) plus trajectories integrated.
    seconds : float
    counterexample : bool
        True when any of the three claims failed.
    """

    worst_vdot_ratio: float
    worst_point: np.ndarray
    worst_growth: float
    worst_start: np.ndarray
    confirmed: list = field(default_factory=list)
    evaluations: int = 0
    seconds: float = 0.0
    worst_boundary_vdot_ratio: float = float("nan")

    @property
    def counterexample(self) -> bool:
        """A claim failed (a non-finite value, from a failed evaluation, counts as failed)."""
        return (not self.worst_vdot_ratio <= VDOT_TOLERANCE
                or not self.worst_growth <= 1 + GROWTH_TOLERANCE or not all(self.confirmed))

    def to_dict(self) -> dict:
        return {"counterexample": self.counterexample,
                "worst_vdot_over_v_per_s": self.worst_vdot_ratio,
                "worst_point": self.worst_point.tolist(),
                "worst_boundary_vdot_over_v_per_s": (self.worst_boundary_vdot_ratio if
                                                     np.isfinite(self.worst_boundary_vdot_ratio)
                                                     else None),
                "worst_growth": self.worst_growth if np.isfinite(self.worst_growth) else None,
                "worst_start": self.worst_start.tolist(),
                "worst_starts_converged": [bool(c) for c in self.confirmed],
                "evaluations": self.evaluations, "seconds": self.seconds}


def vdot_ratio(params: Params, certificate, X: np.ndarray) -> np.ndarray:
    """V_dot(z) / V(z) [1/s] at states X (N, n) of the true model with the saturation (and a
    dynamic law's states)."""
    from .continuous import closed_loop_field

    X = np.atleast_2d(X)
    f = closed_loop_field(params, certificate, X)
    V = np.einsum("ni,ij,nj->n", X, certificate.P, X)
    return 2 * np.einsum("ni,ij,nj->n", X, certificate.P, f) / np.maximum(V, 1e-300)


def _ellipsoid_map(certificate):
    """w (unit ball, R^n) -> z with V(z) = rho |w|^2."""
    L = np.linalg.cholesky(certificate.P / certificate.rho)
    return lambda W: np.linalg.solve(L.T, np.atleast_2d(W).T).T


def _in_ball(Y: np.ndarray) -> np.ndarray:
    """Points of R^n mapped into the closed unit ball (radially, those outside it)."""
    Y = np.atleast_2d(Y)
    r = np.linalg.norm(Y, axis=1, keepdims=True)
    return np.where(r > 1, Y / np.maximum(r, 1e-300), Y)


def _on_sphere(Y: np.ndarray) -> np.ndarray:
    """Points of R^n mapped onto the unit sphere."""
    Y = np.atleast_2d(Y)
    return Y / np.maximum(np.linalg.norm(Y, axis=1, keepdims=True), 1e-300)


def _search_worst(rate, to_z, where, n: int, budget: int, seed: int, polish: int):
    """Differential evolution and a Nelder-Mead polish (``polish`` evaluations) of
    ``rate(Z)`` (batched) over the states ``to_z(where(y))`` of y in [-1, 1]^n (the set or
    its boundary): the largest found, (state, evaluations). The origin is no candidate; a
    non-finite rate counts as the largest."""
    from scipy.optimize import differential_evolution, minimize

    evaluations = 0

    def objective(y):  # vectorized: y (n, S)
        nonlocal evaluations
        Y = np.atleast_2d(np.asarray(y).T)
        evaluations += len(Y)
        small = np.linalg.norm(Y, axis=1) < 1e-6  # the origin (V = 0)
        r = rate(to_z(where(Y)))
        return np.where(small, 1e3, np.where(np.isfinite(r), -r, -1e3))

    popsize = 20
    maxiter = max(1, budget // (2 * popsize * n) - 1)
    de = differential_evolution(objective, [(-1.0, 1.0)] * n, popsize=popsize, maxiter=maxiter,
                                tol=0.0, seed=np.random.default_rng(seed), vectorized=True,
                                updating="deferred", polish=False)
    best = de.x
    local = minimize(lambda y: float(objective(y[:, None])[0]), best, method="Nelder-Mead",
                     options={"maxfev": polish, "xatol": 1e-9, "fatol": 1e-12})
    if local.fun < de.fun:
        best = local.x
    return to_z(where(best))[0], evaluations


def trajectory_growth(params: Params, certificate, x0, horizon: float = 3.0) -> float:
    """max over t in [0, horizon] of V(x(t)) / V(x0) (601 instants), integrated with scipy's
    DOP853 (relative tolerance 1e-10); infinite when the robot falls past 90 deg or the
    integration fails."""
    from scipy.integrate import solve_ivp

    from .continuous import closed_loop_field

    x0 = np.asarray(x0, dtype=float)
    P = certificate.P

    def fallen(t, x):  # past 90 deg of tilt: the robot is down (and the field grows stiff)
        return np.pi / 2 - abs(x[2])

    fallen.terminal = True
    if fallen(0.0, x0) <= 0:
        return float("inf")
    sol = solve_ivp(lambda t, x: closed_loop_field(params, certificate, x[None])[0],
                    (0.0, horizon), x0, method="DOP853", rtol=1e-10, atol=1e-12,
                    t_eval=np.linspace(0.0, horizon, 601), events=fallen)
    if sol.status != 0:  # failed, or fell over: nothing is shown, count it as the worst
        return float("inf")
    V = np.einsum("in,ij,jn->n", sol.y, P, sol.y)
    return float(V.max() / (x0 @ P @ x0))


def falsify_certificate(params: Params, certificate, budget: int = 4000,
                        trajectories: int = 120, horizon: float = 3.0, confirm: int = 3,
                        seed: int = 0, refine: int = 60) -> Falsification:
    """Search for a counterexample to ``certificate`` (see the module docstring).

    Parameters
    ----------
    budget : int
        Pointwise model evaluations of the differential evolution (about; it stops there).
    trajectories : int
        Trajectories integrated by the boundary search.
    horizon : float
        Length of each integrated trajectory [s] (the growth is measured over it).
    confirm : int
        How many of the worst initial states are simulated to convergence with Drake.
    seed : int
    refine : int
        Trajectories of the local (Nelder-Mead) refinement of each of the two worst starts.
    """
    from scipy.optimize import minimize

    from .continuous import ClosedLoopSimulator

    start = time.perf_counter()
    to_x = _ellipsoid_map(certificate)
    n = certificate.states
    evaluations = 0

    def search(where) -> np.ndarray:
        nonlocal evaluations
        point, count = _search_worst(lambda X: vdot_ratio(params, certificate, X), to_x, where,
                                     n, budget, seed, polish=400)
        evaluations += count
        return point

    # the whole set (the sup is often the linear rate near the origin) and its boundary
    # V = rho, where the nonlinearity and the saturation weigh most
    candidates = [search(_in_ball), search(_on_sphere)]
    ratios = [float(vdot_ratio(params, certificate, x)[0]) for x in candidates]
    worst = int(np.argmax([r if np.isfinite(r) else np.inf for r in ratios]))
    worst_point, worst_ratio = candidates[worst], ratios[worst]
    boundary_ratio = ratios[1]

    # trajectories from the boundary: a random (seeded) search, then local refinement
    rng = np.random.default_rng(seed)
    W = rng.standard_normal((trajectories, n))
    W /= np.linalg.norm(W, axis=1, keepdims=True)
    starts = to_x(W)
    growth = np.array([trajectory_growth(params, certificate, x0, horizon) for x0 in starts])
    growth = np.where(np.isfinite(growth), growth, np.inf)  # a failed integration: the worst
    order = np.argsort(-growth)
    for i in order[:2]:
        def neg_growth(w):
            w = np.asarray(w) / max(np.linalg.norm(w), 1e-12)
            return -trajectory_growth(params, certificate, to_x(w)[0], horizon)

        if not np.isfinite(growth[i]):
            continue
        res = minimize(neg_growth, W[i], method="Nelder-Mead",
                       options={"maxfev": refine, "xatol": 1e-6, "fatol": 1e-9})
        w = res.x / np.linalg.norm(res.x)
        if -res.fun > growth[i]:
            growth[i], W[i], starts[i] = -res.fun, w, to_x(w)[0]
        evaluations += res.nfev
    evaluations += trajectories
    order = np.argsort(-growth)
    sim = ClosedLoopSimulator(params, certificate.K, certificate.u_max, law=certificate.law)
    confirmed = [sim.converges(starts[i]) for i in order[:confirm]]
    return Falsification(worst_ratio, worst_point, float(growth[order[0]]), starts[order[0]],
                         confirmed, evaluations, time.perf_counter() - start, boundary_ratio)


# ---------------------------------------------------------------- the sampled-data certificate
@dataclass
class SampledFalsification:
    """The outcome of :func:`falsify_sampled_certificate`.

    Attributes
    ----------
    worst_decrease : float
        Largest (V(z+) - V(z)) / V(z) over one period found in the set (negative: none).
    worst_point : ndarray (n,)
    worst_boundary_decrease : float
        The same from a separate search on the boundary V = rho.
    worst_growth : float
        Largest max_k V(z_k) / V(z_0) over ``periods`` periods from the boundary.
    worst_start : ndarray (n,)
    confirmed : list of bool
        Whether the worst starts converged in Drake's simulation of the sampled loop.
    evaluations : int
    seconds : float
    """

    worst_decrease: float
    worst_point: np.ndarray
    worst_boundary_decrease: float
    worst_growth: float
    worst_start: np.ndarray
    confirmed: list = field(default_factory=list)
    evaluations: int = 0
    seconds: float = 0.0

    @property
    def counterexample(self) -> bool:
        """A claim failed (non-finite values, from a failed evaluation, count as failed)."""
        return (not self.worst_decrease < 0 or not self.worst_boundary_decrease < 0
                or not self.worst_growth <= 1 + GROWTH_TOLERANCE or not all(self.confirmed))

    def to_dict(self) -> dict:
        def finite(v):
            return float(v) if np.isfinite(v) else None

        return {"counterexample": self.counterexample,
                "worst_relative_change_of_v_per_period": finite(self.worst_decrease),
                "worst_point": self.worst_point.tolist(),
                "worst_boundary_relative_change_of_v_per_period":
                    finite(self.worst_boundary_decrease),
                "worst_growth": finite(self.worst_growth),
                "worst_start": self.worst_start.tolist(),
                "worst_starts_converged": [bool(c) for c in self.confirmed],
                "evaluations": self.evaluations, "seconds": self.seconds}


def falsify_sampled_certificate(params: Params, certificate, budget: int = 3000,
                                trajectories: int = 200, periods: int = 400, confirm: int = 3,
                                seed: int = 0) -> SampledFalsification:
    """Search for a counterexample to a sampled-data certificate
    (:class:`~edubal_drake.analysis.roa.sampled.SampledRoaCertificate`): differential
    evolution of (V(z+) - V(z)) / V(z) over the set and over its boundary, z+ the true
    one-period map (:func:`~edubal_drake.analysis.roa.sampled.one_period_map`, Runge-Kutta,
    batched, 10 steps a period: it agrees with Drake's error-controlled run to 1e-8, tested);
    then ``trajectories`` boundary starts iterated ``periods`` periods for the growth
    of V; the worst ``confirm`` starts simulated to convergence with Drake."""
    from .sampled import SampledLoopSimulator, one_period_map

    start = time.perf_counter()
    loop = certificate.loop
    to_z = _ellipsoid_map(certificate)
    n = certificate.states
    P = certificate.P
    evaluations = 0

    def change(Z):
        V = np.einsum("ni,ij,nj->n", Z, P, Z)
        Z1 = one_period_map(params, loop, Z, substeps=10)
        V1 = np.einsum("ni,ij,nj->n", Z1, P, Z1)
        return (V1 - V) / np.maximum(V, 1e-300)

    def search(where):
        nonlocal evaluations
        point, count = _search_worst(change, to_z, where, n, budget, seed, polish=300)
        evaluations += count
        return point

    inside, boundary = search(_in_ball), search(_on_sphere)
    worst_inside = float(change(inside[None])[0])
    worst_boundary = float(change(boundary[None])[0])
    worst_point = inside if worst_inside >= worst_boundary else boundary

    rng = np.random.default_rng(seed)
    W = rng.standard_normal((trajectories, n))
    W /= np.linalg.norm(W, axis=1, keepdims=True)
    Z0 = to_z(W)
    V0 = np.einsum("ni,ij,nj->n", Z0, P, Z0)
    Z, growth = Z0.copy(), np.ones(trajectories)
    with np.errstate(all="ignore"):
        for _ in range(periods):
            Z = one_period_map(params, loop, Z, substeps=10)
            V = np.einsum("ni,ij,nj->n", Z, P, Z)
            growth = np.maximum(growth, np.where(np.isfinite(V), V / V0, np.inf))
    evaluations += trajectories * periods
    order = np.argsort(-growth)
    sim = SampledLoopSimulator(params, loop)
    confirmed = [sim.converges(Z0[i]) for i in order[:confirm]]
    return SampledFalsification(
        max(worst_inside, worst_boundary) if np.isfinite(worst_inside + worst_boundary)
        else float("inf"), worst_point, worst_boundary, float(growth[order[0]]),
        Z0[order[0]], confirmed, evaluations, time.perf_counter() - start)
