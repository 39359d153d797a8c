"""Region of attraction of the sampled-data loop, as the firmware runs it: a one-sample certificate.

The loop: the paper's continuous nonlinear plant (Eqs. 3-4 with the first-order servo, Eq. 6,
``analysis.models.nonlinear``), its input held over each controller period T (zero-order hold), the
command computed from the state sampled at t_k and applied ``delay`` periods later, saturated
at ``u_max`` where it reaches the plant. With z_k = (x(t_k), c_k), c the controller chain's
state (:class:`SampledLoop`: for static state feedback the last ``delay`` commands oldest
first, the firmware's delay line, unsaturated; for a dynamic law its states and the delay
line),

    a_k = sat(H z_k)                     applied over [t_k, t_k + T)
    x(t_k+1) = Phi_T(x(t_k), a_k)        the nonlinear flow with a_k held
    c_k+1 = F c_k + G x(t_k)             the law and the delay line

**What is proved.** A quadratic V(z) = z' P z and a level rho such that, for every z_k != 0
with V(z_k) <= rho,

    V(z_k+1) <= V(z_k) - eps |z_k / scale|^2,

for the true flow Phi_T of the nonlinear plant (not a Taylor model, not the continuous
equivalent). So {V <= rho} is invariant at the samples and every sampled trajectory that
starts in it converges to the upright equilibrium; between samples the state stays in the
reach box of the bound below and converges with the samples.

**How.** Write the flow as its linearization plus an exact remainder (variation of constants,
A, B the Jacobian of the model at the equilibrium, g the rest of the tilt acceleration,
which alone is nonlinear):

    Phi_T(x, a) = A_d x + B_d a + b q + R',   q = g(x, a),   b = int_0^T e^(A s) e_4 ds,
    R' = int_0^T e^(A (T-s)) e_4 (g(xi(s)) - g(xi(0))) ds.

Over a box Y that contains every state reached within one period from the set (checked by a
componentwise Gronwall bound |xi(s)| <= e^(L s) |xi(0)|, L >= the model's Jacobian over Y),
interval arithmetic with outward rounding over a grid of sub-boxes bounds the Jacobians of
the model and of g, so |R'| <= Gamma |xi0| (an upper sum of the integral with the matrix
exponential's variation inside each step bounded by e^(|A| h)); q is the exact combination
c_theta theta + c_p phi_dd (:mod:`.lmi`) with the coefficients in a rectangle enclosed over
the set's box, so the step is the linear map of one corner of it. With |xi0| <= C |z|,
Cauchy-Schwarz gives R'_i^2 <= z' W_i z, the saturation a generalized sector condition
(psi = H z - sat(H z) satisfies psi (psi - G z) <= 0 where |(H - G) z| <= u_max, for a free
row G), and the decrease is one linear matrix inequality a corner in
the multipliers (S-procedure), checked again after the solve by its eigenvalues in floating
point.

**Which set.** For a fixed box of xi0 the bounds are fixed, and in W = P^-1 every condition
is linear (:class:`_BoxProgram`): one SDP gives the largest certified tilt of a set inside
that box (then checked in P-form, the level shrunk where rounding put the set outside). The
boxes are searched on a fixed grid and refined by Nelder-Mead with fixed tolerances
(:func:`certify_sampled_roa`): each box's optimum moves continuously with the loop, and small
changes of the loop move the result by little (under 1 % for 1e-9 changes of the paper
LQR's gains, tested); the search it replaced (:func:`certify_sampled_roa_alternation`: the
level by bisection, then V's shape, alternately) followed a path that a 1e-9 change of the
gains could send elsewhere.

Left out (stated with every result): the 1 kHz PI loop (the first-order servo stands for it),
the estimators and sensors (the state is measured exactly), the PI's own voltage limit (the
reference saturation stands for it), backlash.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from ...params import Params
from .continuous import DEFAULT_SCALE, LinearTail, wheel_speed_limit
from .lmi import (
    MULTIPLIER_BOUND,
    Interval,
    largest_level,
    linearization,
    negative_definite,
    q_coefficients,
    sector_inclusion,
    sector_multipliers,
    sector_solution,
    solve,
    symmetric,
    tilt_acceleration_jacobian,
)

__all__ = ["SampledLoop", "SampledRoaCertificate", "sampled_loop", "certify_sampled_roa",
           "certify_sampled_roa_alternation",
           "remainder_bounds", "model_jacobian_bounds", "one_period_map", "SampledLoopSimulator",
           "sampled_recoverable_tilt", "sampled_volume_fraction", "WHAT_IS_PROVED"]

#: One line for reports: what a sampled-data certificate proves, and about which model.
WHAT_IS_PROVED = ("V(z) = z'Pz decreases over every controller period from every sampled state "
                  "z = (x, the controller's states and delayed commands) in {V <= rho}: the "
                  "paper's continuous nonlinear "
                  "plant with the input held, the compute delay and the saturation of the "
                  "firmware's sampling, its nonlinearity enclosed by interval arithmetic "
                  "(outward rounding; the matrix exponentials and the final eigenvalue checks in "
                  "floating point); the PI loop as the first-order servo, the state measured "
                  "exactly, no backlash")


def model_jacobian_bounds(params: Params, box: np.ndarray, A: np.ndarray, B: np.ndarray,
                          cells=(24, 12, 6, 6)) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Over the box |xi_k| <= box_k, xi = (phi, phi_d, theta, theta_d, a): (Lf, dg_lo, dg_hi).

    Lf (5, 5) >= |d F / d xi| elementwise for F = (x_dot, 0) (the input held); dg_lo, dg_hi
    (5,) enclose d g / d xi for g = theta_dd - A[3] x - B[3] a; from interval arithmetic over
    a grid of ``cells`` sub-boxes along (theta, theta_d, phi_d, a) (the hull over them).
    """
    sp = params.servo
    box = np.asarray(box, dtype=float)

    def edges(half, n):
        e = np.linspace(-half, half, n + 1)
        return e[:-1], e[1:]

    (t0, t1), (w0, w1), (p0, p1), (a0, a1) = (edges(box[i], n) for i, n in
                                              zip((2, 3, 1, 4), cells))
    T0, W0, P0, A0 = np.meshgrid(t0, w0, p0, a0, indexing="ij")
    T1, W1, P1, A1 = np.meshgrid(t1, w1, p1, a1, indexing="ij")
    jac = tilt_acceleration_jacobian(params, Interval(P0.ravel(), P1.ravel()),
                                      Interval(T0.ravel(), T1.ravel()), Interval(W0.ravel(), W1.ravel()),
                                      Interval(A0.ravel(), A1.ravel()))
    lin = np.concatenate([A[3], B[3]])
    row = np.array([d.magnitude().max() for d in jac])
    dg = [d - lin[k] for k, d in enumerate(jac)]
    dg_lo = np.array([d.lo.min() for d in dg])
    dg_hi = np.array([d.hi.max() for d in dg])
    Lf = np.zeros((5, 5))
    Lf[0, 1] = 1.0
    Lf[1, 1] = 1.0 / sp.t_em
    Lf[1, 4] = abs(sp.K) / sp.t_em
    Lf[2, 3] = 1.0
    Lf[3] = row
    return Lf, dg_lo, dg_hi


@dataclass
class RemainderBounds:
    """Bounds of the one-period remainder over a box (see the module docstring).

    Attributes
    ----------
    reach : ndarray (5,)
        Half-widths of the box of (phi, phi_d, theta, theta_d, a) reached within one period.
    corners : ndarray (k, 5)
        q = delta . xi0 for some delta in the convex hull of these rows (q = c_theta theta +
        c_p phi_dd, phi_dd = (K a - phi_d) / t_em, the corners of the box of (c_theta, c_p)).
    gamma : ndarray (4, 5)
        |R'| <= gamma |xi0| componentwise.
    """

    reach: np.ndarray
    corners: np.ndarray
    gamma: np.ndarray

def remainder_bounds(params: Params, start_box: np.ndarray, A: np.ndarray, B: np.ndarray,
                     period: float, steps: int = 64) -> RemainderBounds | None:
    """Bounds of q and R' for initial states in ``start_box`` (half-widths of xi0); None when
    one period can leave every box tried (or the tilt box passes 90 deg)."""
    from scipy.linalg import expm

    b0 = np.asarray(start_box, dtype=float)
    reach = b0 * 1.02 + 1e-12
    for _ in range(12):
        if reach[2] >= math.pi / 2:
            return None
        try:
            Lf, dg_lo, dg_hi = model_jacobian_bounds(params, reach, A, B)
        except ArithmeticError:
            return None
        grown = expm(Lf * period) @ b0
        if np.all(grown <= reach):
            break
        reach = np.maximum(reach, grown) * 1.05
    else:
        return None
    h = period / steps
    spread = expm(np.abs(A) * h)  # e^(A t) varies by at most this factor within a step
    step_A, step_L = expm(A * h), expm(Lf * h)
    e4 = np.zeros(4)
    e4[3] = 1.0
    lg = np.maximum(np.abs(dg_lo), np.abs(dg_hi))
    gamma = np.zeros((4, 5))
    left_powers = [np.eye(4)]  # e^(A (T - s_(j+1))) = (e^(A h))^(steps - 1 - j)
    for _ in range(steps - 1):
        left_powers.append(left_powers[-1] @ step_A)
    right_power = np.eye(5)
    for j in range(steps):
        right_power = right_power @ step_L  # e^(L s_(j+1))
        left = np.abs(left_powers[steps - 1 - j]) @ spread @ e4  # >= |e^(A (T - s)) e4|
        right = lg @ (right_power - np.eye(5))  # >= lg (e^(L s) - I), monotone in s
        gamma += h * np.outer(left, right)
    # q's coefficients over the start box (q is evaluated at the sample)
    nt, nw = 48, 16
    t_edges = np.linspace(-b0[2], b0[2], nt + 1)
    w_edges = np.linspace(-b0[3], b0[3], nw + 1)
    T0, W0 = np.meshgrid(t_edges[:-1], w_edges[:-1], indexing="ij")
    T1, W1 = np.meshgrid(t_edges[1:], w_edges[1:], indexing="ij")
    c_theta, c_p = q_coefficients(params, A, Interval(T0.ravel(), T1.ravel()),
                                   Interval(W0.ravel(), W1.ravel()))
    sp = params.servo
    corners = []
    for ct in (c_theta.lo.min(), c_theta.hi.max()):
        for cp in (c_p.lo.min(), c_p.hi.max()):
            # delta . (phi, phi_d, theta, theta_d, a) = ct theta + cp (K a - phi_d) / t_em
            corners.append([0.0, -cp / sp.t_em, ct, 0.0, cp * sp.K / sp.t_em])
    return RemainderBounds(reach, np.array(corners), gamma * (1 + 1e-9))


# ------------------------------------------------------------------ the loop and its certificate
@dataclass
class SampledLoop:
    """The sampled-data loop's linear part: z = (x, c), c the controller chain's state.

    The chain (the firmware's law and its delay line) as one discrete linear map at the
    period: c+ = F c + G x, and the input applied over the coming period (before the
    saturation) a = Hc . c + Hx . x. Static state feedback u = -K (x, mu) with ``delay``
    samples: c = mu, the last commands oldest first (a = mu_1; -K x without delay). A dynamic
    law (Ac, Bc, Cc, Dc) with ``delay`` samples: c = (the law's states, the delay line's
    pending commands oldest first), a = the oldest pending one (Cc xc + Dc x without delay).

    Attributes
    ----------
    A, B : continuous linearization (4, 4), (4, 1).
    F, G, Hc, Hx : the chain (m, m), (m, 4), (m,), (4,).
    period : float
        Controller period T [s].
    delay : int
        Periods between computing a command and applying it.
    u_max : float or None
        Saturation of the applied input [rad/s].
    commands : ndarray of bool (m,)
        Which entries of c are commands (held within the input's bound by the shape search).
    kind : str
        "state feedback" or the law's type.
    """

    A: np.ndarray
    B: np.ndarray
    F: np.ndarray
    G: np.ndarray
    Hc: np.ndarray
    Hx: np.ndarray
    period: float
    delay: int
    u_max: float | None
    commands: np.ndarray
    kind: str = "state feedback"

    @classmethod
    def from_row(cls, A, B, K, period, delay, u_max) -> "SampledLoop":
        """Static state feedback u = -K (x, mu), K with 4 + delay entries."""
        K = np.asarray(K, dtype=float).ravel()
        d = int(delay)
        F, G = np.zeros((d, d)), np.zeros((d, 4))
        Hc, Hx = np.zeros(d), np.zeros(4)
        if d:
            for i in range(d - 1):
                F[i, i + 1] = 1.0
            F[d - 1], G[d - 1] = -K[4:], -K[:4]
            Hc[0] = 1.0
        else:
            Hx = -K[:4]
        return cls(A, B, F, G, Hc, Hx, float(period), d, u_max, np.ones(d, dtype=bool))

    @classmethod
    def from_law(cls, A, B, law, period, delay, u_max, kind="law") -> "SampledLoop":
        """A discrete law (Ac, Bc, Cc, Dc) on x, u = Cc xc + Dc x, then ``delay`` samples of the
        delay line."""
        Ac, Bc, Cc, Dc = (np.atleast_2d(np.asarray(m, dtype=float)) for m in law)
        k, d = Ac.shape[0], int(delay)
        m = k + d
        F, G = np.zeros((m, m)), np.zeros((m, 4))
        Hc, Hx = np.zeros(m), np.zeros(4)
        F[:k, :k], G[:k] = Ac, Bc
        if d:
            for i in range(d - 1):
                F[k + i, k + i + 1] = 1.0
            F[m - 1, :k], G[m - 1] = Cc.ravel()[:k], Dc.ravel()[:4]
            Hc[k] = 1.0
        else:
            Hc[:k], Hx = Cc.ravel()[:k], Dc.ravel()[:4]
        commands = np.concatenate([np.zeros(k, dtype=bool), np.ones(d, dtype=bool)])
        return cls(A, B, F, G, Hc, Hx, float(period), d, u_max, commands, kind)

    @property
    def n(self) -> int:
        return 4 + self.F.shape[0]

    def matrices(self):
        """(M, N_psi, b, H, Ad, Bd): z+ = M z + N_psi psi + [b q + R'; 0]; a = H z - psi."""
        from scipy.linalg import expm

        n, T = self.n, self.period
        big = np.zeros((5, 5))
        big[:4, :4], big[:4, 4:] = self.A, self.B
        Phi = expm(big * T)
        Ad, Bd = Phi[:4, :4], Phi[:4, 4:]
        big4 = np.zeros((8, 8))  # b = int_0^T e^(A s) e_4 ds
        big4[:4, :4], big4[:4, 4:] = self.A, np.eye(4)
        b = expm(big4 * T)[:4, 4:][:, 3]
        H = self.H
        M = np.zeros((n, n))
        M[:4, :4] = Ad
        M[:4, :] += Bd @ H.reshape(1, -1)
        M[4:, :4], M[4:, 4:] = self.G, self.F
        N_psi = np.zeros(n)
        N_psi[:4] = -Bd[:, 0]
        return M, N_psi, b, H, Ad, Bd

    @property
    def H(self) -> np.ndarray:
        """The applied input (before the saturation) as a row on z: a = H z."""
        return np.concatenate([self.Hx, self.Hc])

    def command(self, Z: np.ndarray) -> np.ndarray:
        """The applied input before the saturation for sampled states Z (N, n)."""
        return Z[:, :4] @ self.Hx + Z[:, 4:] @ self.Hc

    def chain_step(self, Z: np.ndarray) -> np.ndarray:
        """c+ for sampled states Z (N, n)."""
        return Z[:, 4:] @ self.F.T + Z[:, :4] @ self.G.T


@dataclass
class SampledRoaCertificate:
    """A certified region of attraction {z : z' P z <= rho} of the sampled-data loop.

    Attributes
    ----------
    P : ndarray (n, n)
        In physical units, z = (phi, phi_d, theta, theta_d, mu_1..mu_delay).
    rho : float
    loop : SampledLoop
    certified_tilt : float
        Largest |theta_0| [rad] with (0, 0, theta_0, 0, 0...) in the set (from rest, no
        command pending).
    reach : ndarray (5,)
        The box of (phi, phi_d, theta, theta_d, a) one period reaches from the set.
    margin : float
        eps of the decrease, V(z+) - V(z) <= -eps |z / scale|^2.
    tilt_history : list of float
    solves : int
    seconds : float
    statement : str
        What is proved (:data:`WHAT_IS_PROVED`).
    method : str
        How the set was found (the box search, or the alternation where no box program was
        solved).
    """

    P: np.ndarray
    rho: float
    loop: SampledLoop
    certified_tilt: float
    reach: np.ndarray
    margin: float
    tilt_history: list = field(default_factory=list)
    solves: int = 0
    seconds: float = 0.0
    statement: str = WHAT_IS_PROVED
    method: str = "the optimum over boxes of the sampled state"

    @property
    def states(self) -> int:
        return self.P.shape[0]

    def value(self, z: np.ndarray) -> np.ndarray:
        z = np.atleast_2d(z)
        return np.einsum("ni,ij,nj->n", z, self.P, z)

    def contains(self, z: np.ndarray) -> np.ndarray:
        return self.value(z) <= self.rho

    def sample(self, n: int, rng: np.random.Generator, surface: bool = False) -> np.ndarray:
        """n states uniformly in the set (or on its boundary), shape (n, states)."""
        d = rng.standard_normal((n, self.states))
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        radius = np.ones(n) if surface else rng.random(n) ** (1.0 / self.states)
        L = np.linalg.cholesky(self.P / self.rho)
        return np.linalg.solve(L.T, (d * radius[:, None]).T).T

    def to_dict(self) -> dict:
        return {"certified_tilt_deg": math.degrees(self.certified_tilt), "rho": self.rho,
                "P": self.P.tolist(), "period_s": self.loop.period, "delay_samples": self.loop.delay,
                "controller": self.loop.kind, "controller_states": self.loop.n - 4,
                "saturation_rad_s": self.loop.u_max, "reach_box": self.reach.tolist(),
                "sdp_solves": self.solves, "certificate_seconds": self.seconds,
                "decrease_margin": self.margin, "method": self.method,
                "tilt_history_deg": [math.degrees(t) for t in self.tilt_history],
                "statement": self.statement}


class _Lmi:
    """The decrease inequality of one level, in scaled coordinates z~ = z / scale.

    One quadratic form a corner of the box of delta (q = delta . xi0, the form is convex in
    delta, so its largest value over the box is at a corner), in w = (z~, psi (saturated loops
    only), R'_1..R'_4).
    """

    def __init__(self, loop: SampledLoop, scale: np.ndarray):
        self.loop, self.scale = loop, scale
        M, N_psi, b, H, _, _ = loop.matrices()
        n = loop.n
        self._S, self._Si = np.diag(scale), np.diag(1 / scale)
        self._M, self._N_psi, self._H = M, N_psi, H
        self._b = np.concatenate([b, np.zeros(n - 4)])
        self.M = self._Si @ M @ self._S  # the linear loop (delta = 0, no saturation)
        self.H = H @ self._S
        self.H_abs = np.abs(H)
        E = np.zeros((n, 4))
        E[:4, :4] = np.eye(4)
        self._E = self._Si @ E
        self.psi = n if loop.u_max is not None else None
        self.m = n + (1 if self.psi is not None else 0) + 4
        self.first_bound = self.m - 4

    def phi(self, delta: np.ndarray, r: np.ndarray) -> np.ndarray:
        """[M_delta, N_psi_delta, E diag(r)] (scaled): z~+ as a linear map of w at the corner
        delta, R' = diag(r) R~ (r: :meth:`quadratic_bounds`)."""
        n = self.loop.n
        row = np.zeros(n)
        row[:4] = delta[:4]
        row = row + delta[4] * self._H  # q = delta_x . x + delta_a (H z - psi)
        Md = self._Si @ (self._M + np.outer(self._b, row)) @ self._S
        columns = [Md]
        if self.psi is not None:
            columns.append((self._Si @ (self._N_psi - self._b * delta[4]))[:, None])
        columns.append(self._E * r)
        return np.hstack(columns)

    def quadratic_bounds(self, bounds: RemainderBounds) -> tuple[list[np.ndarray], np.ndarray]:
        """(W, r): R~_i^2 <= z~' W_i z~ for R' = diag(r) R~ (Cauchy-Schwarz on
        |R'| <= Gamma C |z|; r makes W_i of unit trace, so the multipliers stay moderate)."""
        n = self.loop.n
        C = np.zeros((5, n))  # |xi0| <= C |z|
        C[:4, :4] = np.eye(4)
        C[4] = self.H_abs
        C = C @ self._S  # in scaled coordinates
        rows = [bounds.gamma[i] @ C for i in range(4)]
        W = [float(np.sum(c)) * np.diag(c) for c in rows]
        r = np.array([math.sqrt(np.trace(w)) for w in W])  # 0: that component of R' is 0
        return [w / ri**2 if ri > 0 else np.zeros_like(w) for w, ri in zip(W, r)], r

    def block(self, Phi, P, t, G, taus, W, eps):
        """The matrix that must be negative definite (numpy or symbolic entries)."""
        n, m = self.loop.n, self.m
        Q = Phi.T @ P @ Phi - _embed(P, m) + eps * _embed(np.eye(n), m)
        extra = np.zeros((m, m), dtype=object)
        if self.psi is not None:
            for k in range(n):
                extra[self.psi, k] = extra[k, self.psi] = 0.5 * G[k]
            extra[self.psi, self.psi] = -t
        for j, (tau, Wj) in enumerate(zip(taus, W)):
            extra[:n, :n] = extra[:n, :n] + tau * Wj
            extra[self.first_bound + j, self.first_bound + j] = -tau
        return Q + extra


def _embed(X, m: int):
    """X in the top-left corner of an m x m matrix."""
    n = X.shape[0]
    out = np.zeros((m, m), dtype=X.dtype if X.dtype == object else float)
    out[:n, :n] = X
    return out


def _start_box(loop: SampledLoop, P: np.ndarray, rho: float, scale: np.ndarray):
    """Half-widths of xi0 = (x, a) over {z~' P z~ <= rho} (P scaled), physical units."""
    Pi = np.linalg.inv(P)
    x_box = np.sqrt(rho * np.diag(Pi))[:4] * scale[:4]
    Hs = loop.H * scale  # H in scaled coordinates
    with np.errstate(invalid="ignore"):  # (nan where rounding left Pi indefinite)
        a = float(np.sqrt(rho * float(Hs @ Pi @ Hs)))
    if loop.u_max is not None:
        a = min(a, loop.u_max) if math.isfinite(a) else a
    return np.concatenate([x_box, [a]])


def _set_extents(loop: SampledLoop, P: np.ndarray, scale: np.ndarray) -> np.ndarray | None:
    """Half-widths of (phi, phi_d, theta, theta_d, H z) over {z~' P z~ <= 1} (P scaled),
    physical units, the input's not clipped at the saturation; None unless all are finite
    and positive (an inverse that rounding left indefinite)."""
    Pi = np.linalg.inv(P)
    Hs = loop.H * scale
    squares = np.concatenate([np.diag(Pi)[:4] * scale[:4] ** 2, [float(Hs @ Pi @ Hs)]])
    if not (np.all(np.isfinite(squares)) and np.all(squares > 0)):
        return None
    return np.sqrt(squares)


def _decrease_constraints(prog, lmi: _Lmi, P, t, G, bounds: RemainderBounds, eps):
    """One decrease inequality a corner, each with its own R' multipliers; returns them."""
    W, r = lmi.quadratic_bounds(bounds)
    if not (np.all(np.isfinite(r)) and all(np.all(np.isfinite(w)) for w in W)
            and np.all(np.isfinite(bounds.corners))):
        raise ArithmeticError("non-finite remainder bounds")  # (Clarabel aborts on them)
    out = []
    for delta in bounds.corners:
        # a component of R' that is 0 (phi, phi_d: theta_dd does not reach them within a
        # period) gets a fixed multiplier: a free one would be unbounded
        taus = np.array([2 * eps] * len(W), dtype=object)
        free = [i for i in range(len(W)) if r[i] > 0]
        if free:
            v = prog.NewContinuousVariables(len(free), "tau")
            prog.AddBoundingBoxConstraint(0, MULTIPLIER_BOUND, v)
            taus[free] = v
        with np.errstate(invalid="ignore"):  # slack eps in every direction: for the check
            prog.AddPositiveSemidefiniteConstraint(
                -lmi.block(lmi.phi(delta, r), P, t, G, taus, W, eps) - eps * np.eye(lmi.m))
        out.append((delta, taus))
    return (W, r), out


def _level_feasible(lmi: _Lmi, params: Params, P: np.ndarray, rho: float, eps: float):
    """Multipliers (t, G, bounds) certifying level rho of V = z~' P z~, or None."""
    from pydrake.solvers import MathematicalProgram

    loop = lmi.loop
    with np.errstate(invalid="ignore"):
        start = _start_box(loop, P, rho, lmi.scale)
    if not np.all(np.isfinite(start)):
        return None
    bounds = remainder_bounds(params, start, loop.A, loop.B, loop.period)
    if bounds is None:
        return None
    if not np.all(np.isfinite(P)):
        return None
    prog = MathematicalProgram()
    t, G = sector_multipliers(prog, lmi.H, loop.u_max, P, rho)
    try:
        (W, r), corners = _decrease_constraints(prog, lmi, P, t, G, bounds, eps)
    except ArithmeticError:
        return None
    res = solve(prog)
    if not res.is_success():
        return None
    # a posteriori, in floating point: the sector's set inclusion positive semidefinite,
    # every corner's decrease matrix negative definite (else the solver's tolerance proved it)
    solved = sector_solution(res, t, G, lmi.H, loop.u_max, P, rho)
    if solved is None:
        return None
    tv, Gv = solved
    for delta, taus in corners:
        tau_v = np.array([max(float(res.GetSolution(tau)), 0.0) if not isinstance(tau, float)
                          else tau for tau in taus])
        if not negative_definite(lmi.block(lmi.phi(delta, r), P, tv, Gv, tau_v, W, eps)):
            return None
    return tv, Gv, bounds


def _initial_lyapunov(lmi: _Lmi, beta: float) -> np.ndarray:
    """min cond(P): I <= P <= t I, M' P M <= beta P (scaled, the linear loop), P_33 = 1."""
    from pydrake.solvers import MathematicalProgram

    n = lmi.loop.n
    prog = MathematicalProgram()
    P = prog.NewSymmetricContinuousVariables(n, "P")
    t = prog.NewContinuousVariables(1, "t")[0]
    prog.AddBoundingBoxConstraint(0, MULTIPLIER_BOUND, t)
    M = lmi.M
    with np.errstate(invalid="ignore"):
        prog.AddPositiveSemidefiniteConstraint(P - np.eye(n))
        prog.AddPositiveSemidefiniteConstraint(t * np.eye(n) - P)
        prog.AddPositiveSemidefiniteConstraint(beta * P - M.T @ P @ M)
    prog.AddLinearCost(t)
    res = solve(prog)
    if res.is_success():
        P = res.GetSolution(P)
    else:  # (a badly conditioned loop) the discrete Lyapunov equation M' P M - P = -I
        from scipy.linalg import solve_discrete_lyapunov

        P = symmetric(solve_discrete_lyapunov(M.T, np.eye(n)))
        if not (np.all(np.isfinite(P)) and np.min(np.linalg.eigvalsh(P)) > 0):
            raise RuntimeError("no quadratic Lyapunov function for the sampled linear loop: "
                               "is the controller stabilizing at its rate and delay?")
    return P / P[2, 2]


def _shape_in_box(lmi, params, P_now, rho, t_fixed, eps, box):
    """With the saturation multiplier t fixed: the P minimizing V at a unit tilt whose set
    {V <= rho} lies in ``box`` (half-widths of xi0) and decreases with the remainder bounds
    of that box; None if there is none."""
    from pydrake.solvers import MathematicalProgram

    loop, n = lmi.loop, lmi.loop.n
    bounds = remainder_bounds(params, box, loop.A, loop.B, loop.period)
    if bounds is None:
        return None
    prog = MathematicalProgram()
    P = prog.NewSymmetricContinuousVariables(n, "P")
    G = prog.NewContinuousVariables(n, "G") if loop.u_max is not None else np.zeros(n)
    if loop.u_max is not None:
        prog.AddBoundingBoxConstraint(-MULTIPLIER_BOUND, MULTIPLIER_BOUND, G)
    with np.errstate(invalid="ignore"):
        prog.AddPositiveSemidefiniteConstraint(P - 1e-3 * np.min(np.linalg.eigvalsh(P_now))
                                               * np.eye(n))
        # the set inside the box its bounds hold for: |x_k|, |mu_k| and |H z| <= box
        # (keeping the delayed commands inside the applied input's bound as well: freeing
        # them let the shapes leave the boxes of their own levels, 12.6 -> 2.2 deg)
        limits = [(np.eye(n)[k], box[k] / lmi.scale[k]) for k in range(4)]
        limits += [(np.eye(n)[k], box[4] / lmi.scale[k]) for k in range(4, n)
                   if loop.commands[k - 4]]
        if loop.u_max is None or loop.delay == 0:
            limits.append((lmi.H, box[4]))
        for row, limit in limits:
            prog.AddPositiveSemidefiniteConstraint(np.block(
                [[np.array([[limit**2 / rho]]), row.reshape(1, -1)], [row.reshape(-1, 1), P]]))
        if loop.u_max is not None:
            prog.AddPositiveSemidefiniteConstraint(
                sector_inclusion(lmi.H, loop.u_max, P, t_fixed, G, rho))
    try:
        _decrease_constraints(prog, lmi, P, t_fixed, G, bounds, eps)
    except ArithmeticError:
        return None
    prog.AddLinearCost(P[2, 2])
    res = solve(prog)
    if not res.is_success():
        return None
    return symmetric(res.GetSolution(P))


def _improve_shape(lmi, params, P_now, rho, multipliers, eps, steps: int = 4,
                   largest: float = 3.0):
    """The largest box (the current one scaled by s in [1, ``largest``], bisection) in which
    some V shape decreases at level rho; that shape (:func:`_shape_in_box`), or None.
    Returns (P, solves)."""
    box = _start_box(lmi.loop, P_now, rho, lmi.scale)
    u_max = lmi.loop.u_max

    def scaled(s):
        b = box * s
        if u_max is not None:
            b[4] = min(b[4], u_max)
        return b

    solves, best = 0, None
    lo, hi = 1.0, largest
    P = _shape_in_box(lmi, params, P_now, rho, multipliers[0], eps, scaled(hi))
    solves += 1
    if P is not None:
        return P, solves
    for _ in range(steps):
        mid = math.sqrt(lo * hi)
        P = _shape_in_box(lmi, params, P_now, rho, multipliers[0], eps, scaled(mid))
        solves += 1
        if P is None:
            hi = mid
        else:
            lo, best = mid, P
    if best is None:
        best = _shape_in_box(lmi, params, P_now, rho, multipliers[0], eps, scaled(1.0))
        solves += 1
    return best, solves


def sampled_loop(params: Params, designed=None, K=None, period: float | None = None,
                 delay: int | None = None, saturation: bool = True) -> SampledLoop:
    """The loop of a designed controller (its static row, or its discrete linear law, at its
    rate and delay), or of a given row ``K`` (4 + delay entries, or 4) at ``period``."""
    A, B = linearization(params)
    u_max = wheel_speed_limit(params) if saturation else None
    if designed is not None:
        period, delay = designed.period, designed.delay_samples
        if designed.state_feedback is None:
            law = designed.linear_law().on_y()
            if not law.dt or abs(law.dt - period) > 1e-12:
                raise ValueError(f"a {designed.kind} law that is not discrete at its rate is "
                                 "not checked by the sampled-data certificate")
            if not period or period <= 0:
                raise ValueError("the sampled-data certificate needs the controller's period")
            return SampledLoop.from_law(A, B, (law.A, law.B, law.C, law.D), period, delay,
                                        u_max, designed.kind)
        K = designed.state_feedback
    K = np.asarray(K, dtype=float).ravel()
    delay = int(delay or 0)
    if K.size == 4 and delay:  # no feedback of the delayed commands
        K = np.concatenate([K, np.zeros(delay)])
    if K.size != 4 + delay:
        raise ValueError(f"state-feedback row: {K.size} entries for 4 states and {delay} "
                         "delayed commands")
    if not period or period <= 0:
        raise ValueError("the sampled-data certificate needs the controller's period")
    return SampledLoop.from_row(A, B, K, period, delay, u_max)


def _chain_scale(loop: SampledLoop, sc4: np.ndarray) -> np.ndarray:
    """Scales of the chain's states: what each settles at when the plant states sit at their
    scales (|(I - F)^-1 G| sc4; an integrator's by |G| sc4 over its distance from 1), at
    least 1e-3; a command as the largest input the plant scale asks for."""
    m = loop.F.shape[0]
    if not m:
        return np.zeros(0)
    u_scale = max(float(np.abs(loop.Hx) @ sc4), float(np.abs(loop.G).max(axis=0) @ sc4
                                                        if loop.G.size else 0.0), 1e-3)
    try:
        gain = np.abs(np.linalg.solve(np.eye(m) - loop.F, loop.G)) @ sc4
    except np.linalg.LinAlgError:
        gain = np.full(m, np.inf)
    fallback = (np.abs(loop.G) @ sc4) / np.maximum(np.abs(1 - np.diag(loop.F)), 1e-2)
    out = np.where(np.isfinite(gain) & (gain < 1e6), gain, fallback)
    out = np.where(loop.commands, np.maximum(out, u_scale), out)
    return np.maximum(out, 1e-3)


#: Loops with more states are certified by the alternation (a 15-state observer law's box
#: search took 250 s, the alternation 16 s).
BOX_SEARCH_MAX_STATES = 8

#: How many times the box search quarters its smallest tilt when no box is certified,
#: before it falls back to the alternation.
SMALLER_TILTS = 2

#: The box search's first wheel-speed half-width, as a share of the speed K a its input
#: box drives the wheel to (Nelder-Mead then varies it).
WHEEL_SPEED_SHARE = 1.0

#: The largest extent of a box program's set along the wheel angle and the controller's
#: states, in their scales.
SHAPE_LIMIT = 100.0


def _sampled_lmi(loop: SampledLoop, scale) -> tuple[_Lmi, np.ndarray]:
    """The decrease inequality in the scaled coordinates of ``scale`` (plant states; the
    controller chain's from :func:`_chain_scale`), and the linear loop's poles."""
    sc4 = np.asarray(scale, dtype=float)[:4]
    lmi = _Lmi(loop, np.concatenate([sc4, _chain_scale(loop, sc4)]))
    poles = np.linalg.eigvals(lmi.M)
    if np.max(np.abs(poles)) >= 1:
        raise ValueError("the sampled linear loop is unstable (a pole on or outside the unit "
                         "circle): no region of attraction")
    return lmi, poles


def _affine_lmi(prog, x, build, size: int):
    """build(v) >= 0 for a symmetric matrix affine in the decision vector v: its coefficient
    matrices (build at 0 and at each unit vector) as one linear matrix inequality, which
    Drake gives Clarabel as a cone of its own (no slack matrix and equality rows)."""
    F0 = build(np.zeros(size))
    F = [F0] + [build(e) - F0 for e in np.eye(size)]
    prog.AddLinearMatrixInequalityConstraint(F, x)


class _BoxProgram:
    """The largest certified tilt whose set lies in a box of the sampled state, one SDP.

    For a fixed box of xi0 = (phi, phi_d, theta, theta_d, a) the remainder bounds, the corners
    of q's coefficients and the quadratic bounds W_j of R' are fixed. In W = P^-1 (level 1),
    Z = g W (the sector row g), s = 1/t and sigma_j = 1/tau_j (a corner's multiplier of
    R'_j), the congruence diag(W, s, sigma) of the decrease matrix and a Schur complement
    for tau_j W W_j W make every condition linear: the set inside the box, the sector's set
    inclusion, and at each corner

        [[X, Psi', D'], [Psi, -W, 0], [D, 0, -diag(sigma)]] <= 0,
        X = [[-(1 - nu) W, Z'/2, 0], [Z/2, -s, 0], [0, 0, -diag(sigma)]],
        Psi = [M_delta W, N_delta s, E_j r_j sigma_j],  D = [sqrt(W_j) W sigma-rows].

    minimizing e_theta' W^-1 e_theta (a Schur complement). nu is the decrease rate, V+ <=
    (1 - nu) V. The solve is a search heuristic: its P = W^-1 is then checked in P-form in
    floating point (:meth:`certify`), so Clarabel's stalled ("almost solved") answers are
    accepted here.
    """

    def __init__(self, lmi: _Lmi, params: Params, nu: float, slack: float = 1e-7):
        from scipy.linalg import solve_discrete_lyapunov

        self.lmi, self.params, self.nu, self.slack = lmi, params, nu, slack
        n = lmi.loop.n
        self.iu = np.triu_indices(n)
        self.sat = lmi.loop.u_max is not None
        # the programs' coordinates y = T^-1 z~, in which the linear loop's own Lyapunov
        # function (M' P0 M - P0 = -I) is |y|^2: balanced, so the solver's matrices are of
        # one size (with the diagonal scale alone every solve of the 10-state H-infinity
        # example's loop failed, and the paper loop's at some boxes)
        P0 = symmetric(solve_discrete_lyapunov(lmi.M.T, np.eye(n)))
        try:
            self.T = np.linalg.inv(np.linalg.cholesky(P0).T)
        except np.linalg.LinAlgError:
            self.T = np.eye(n)
        if not np.all(np.isfinite(self.T)):
            self.T = np.eye(n)
        self.Ti = np.linalg.inv(self.T)

    def _parts(self, v, n_free: int, corners: int):
        n, k = self.lmi.loop.n, len(self.iu[0])
        W = np.zeros((n, n))
        W[self.iu] = v[:k]
        W = W + W.T - np.diag(np.diag(W))
        Z, s = (v[k:k + n], v[k + n]) if self.sat else (np.zeros(n), 0.0)
        k += n + 1 if self.sat else 0
        sigma = v[k:k + corners * n_free].reshape(corners, n_free)
        return W, Z, s, sigma, v[k + corners * n_free]

    def solve(self, box: np.ndarray):
        """(P, t, G, taus per corner, bounds, (W_j, r)) for the box's optimum (P scaled, in
        z~; the box in physical units: half-widths of (phi, phi_d, theta, theta_d, a); W_j, r
        :meth:`_Lmi.quadratic_bounds` of the bounds), or None."""
        from pydrake.solvers import MathematicalProgram

        lmi, loop = self.lmi, self.lmi.loop
        n, sc, sat, T, Ti = loop.n, lmi.scale, self.sat, self.T, self.Ti
        bounds = remainder_bounds(self.params, box, loop.A, loop.B, loop.period)
        if bounds is None:
            return None
        Wj, r = lmi.quadratic_bounds(bounds)
        if not (np.all(np.isfinite(r)) and all(np.all(np.isfinite(w)) for w in Wj)
                and np.all(np.isfinite(bounds.corners))):
            return None
        free = [j for j in range(4) if r[j] > 0]
        roots = []  # z~' W_j z~ = |D_j y|^2
        for j in free:
            d = np.sqrt(np.diag(Wj[j]))
            roots.append((np.diag(d) @ T)[d > 0])
        corners = len(bounds.corners)
        size = len(self.iu[0]) + (n + 1 if sat else 0) + corners * len(free) + 1
        prog = MathematicalProgram()
        x = prog.NewContinuousVariables(size, "x")
        lo, hi = np.full(size, -np.inf), np.full(size, np.inf)
        k = len(self.iu[0])
        if sat:
            lo[k:k + n], hi[k:k + n] = -MULTIPLIER_BOUND, MULTIPLIER_BOUND
            lo[k + n], hi[k + n] = 1.0 / MULTIPLIER_BOUND, MULTIPLIER_BOUND
            k += n + 1
        lo[k:size - 1], hi[k:size - 1] = 1.0 / MULTIPLIER_BOUND, MULTIPLIER_BOUND
        prog.AddBoundingBoxConstraint(lo, hi, x)
        parts = lambda v: self._parts(v, len(free), corners)  # noqa: E731
        e = np.eye(n)
        H = lmi.H @ T
        # the set inside the box: |phi_d|, |theta|, |theta_d| and the applied input's |H z|
        limits = [(e[k] @ T, box[k] / sc[k]) for k in (1, 2, 3)]
        if not sat or box[4] < loop.u_max:
            limits.append((H, box[4]))
        # the wheel angle and the controller's states: within 100x their scales (else W may
        # grow without bound along them, and the solver with it)
        limits += [(e[k] @ T, SHAPE_LIMIT) for k in [0] + list(range(4, n))]
        for row, limit in limits:
            coefficients = np.array([row @ parts(u)[0] @ row for u in np.eye(size)])
            prog.AddLinearConstraint(coefficients.reshape(1, -1), [-np.inf], [limit**2], x)
        _affine_lmi(prog, x, lambda v: parts(v)[0] - 1e-9 * e, size)
        tilt = Ti[:, 2]  # e_theta' W~^-1 e_theta in y: (T^-1 e_theta)' W^-1 (T^-1 e_theta)
        def objective(v):
            W, *_, bound = parts(v)
            return np.block([[np.array([[bound]]), tilt[None, :]], [tilt[:, None], W]])
        _affine_lmi(prog, x, objective, size)
        if sat:
            def sector(v):
                W, Z = parts(v)[:2]
                a = H @ W - Z
                return np.block([[np.array([[loop.u_max**2]]), a[None, :]], [a[:, None], W]])
            _affine_lmi(prog, x, sector, size)
        columns = lmi.first_bound + np.array(free, dtype=int)
        for c, delta in enumerate(bounds.corners):
            Phi = lmi.phi(delta, r)
            Phi = Ti @ np.hstack([Phi[:, :n] @ T, Phi[:, n:]])  # y+ from (y, psi, R~)

            def decrease(v, Phi=Phi, c=c):
                W, Z, s, sigma, _ = parts(v)
                sg = sigma[c]
                blocks = [Phi[:, :n] @ W] + ([(Phi[:, n] * s)[:, None]] if sat else [])
                Psi = np.hstack(blocks + [Phi[:, columns] * sg[None, :]])
                m = Psi.shape[1]
                X = np.zeros((m, m))
                X[:n, :n] = -(1 - self.nu) * W
                if sat:
                    X[n, :n] = X[:n, n] = 0.5 * Z
                    X[n, n] = -s
                X[m - len(free):, m - len(free):] = -np.diag(sg)
                D = np.vstack([np.zeros((0, m))] + [np.hstack(
                    [R @ W, np.zeros((len(R), m - n))]) for R in roots])
                tails = np.concatenate([[sg[j]] * len(R) for j, R in enumerate(roots)]
                                       + [np.zeros(0)])
                q = len(tails)
                big = np.block([[X, Psi.T, D.T], [Psi, -W, np.zeros((n, q))],
                                [D, np.zeros((q, n)), -np.diag(tails)]])
                return -big - self.slack * np.eye(big.shape[0])
            _affine_lmi(prog, x, decrease, size)
        prog.AddLinearCost(np.eye(size)[-1], 0.0, x)
        res = solve(prog, checked_afterwards=True)
        if not res.is_success():
            return None
        W, Z, s, sigma, _ = parts(res.GetSolution(x))
        W = symmetric(T @ W @ T.T)  # back in z~: W~ = T W T', Z~ = Z T'
        Z = Z @ T.T
        if not np.all(np.isfinite(W)) or np.min(np.linalg.eigvalsh(W)) <= 0:
            return None
        P = symmetric(np.linalg.inv(W))
        t = 1.0 / s if sat else 0.0
        G = t * (Z @ P) if sat else np.zeros(n)  # t times the sector row g = Z W^-1
        taus = []
        for c in range(corners):
            tau = np.full(4, 0.0)
            tau[free] = 1.0 / sigma[c]
            taus.append(tau)
        return P, t, G, taus, bounds, (Wj, r)

    def certify(self, box: np.ndarray):
        """((tilt [rad], P, rho, t, G, bounds, eps), SDPs) for the box's optimum, checked in
        P-form in floating point; else (None, SDPs)."""
        got = self.solve(box)
        if got is None:
            return None, 1
        lmi, loop = self.lmi, self.lmi.loop
        P, t, G, taus, bounds, (Wj, r) = got
        # the level: 1, or less where rounding put the set a hair outside the box (the
        # extent of the P certified, its own inverse, not the solver's W; the input's |H z|
        # unclipped, as the box bounds it when it is below the saturation)
        own = _set_extents(loop, P, lmi.scale)
        if own is None:
            return None, 1
        checked = [1, 2, 3] + ([4] if (not self.sat or box[4] < loop.u_max) else [])
        rho = min(1.0, float(np.min((box[checked] / own[checked]) ** 2))) * (1 - 1e-9)
        eps = 0.5 * self.nu * float(np.min(np.linalg.eigvalsh(P)))
        ok = True
        if self.sat:  # positive semidefinite beyond the eigensolver's rounding
            inclusion = symmetric(sector_inclusion(lmi.H, loop.u_max, P, t, G, rho))
            ok = bool(np.min(np.linalg.eigvalsh(inclusion))
                      >= 1e-13 * max(1.0, float(np.max(np.abs(inclusion)))))
        for delta, tau in zip(bounds.corners, taus):
            if not ok:
                break
            tau = np.where(r > 0, tau, 2 * eps)  # a component of R' that is 0: any tau > 0
            ok = negative_definite(lmi.block(lmi.phi(delta, r), P, t, G, tau, Wj, eps))
        solves = 1
        if not ok:  # the solver's multipliers a hair off: solve them for this P, its own box
            again = _level_feasible(lmi, self.params, P, rho, eps)
            solves += 1
            if again is None:
                return None, solves
            t, G, bounds = again
        tilt = lmi.scale[2] * math.sqrt(rho / P[2, 2])
        return (tilt, P, rho, t, G, bounds, eps), solves


def _input_reference(loop: SampledLoop, theta: float, theta_d: float) -> float:
    """The command the linear law asks for at a tilt and tilt rate (its largest entry of the
    direct rows; the chain's rows for a delay line), the unit of the input's box."""
    b4 = np.array([0.0, 0.0, theta, theta_d])
    rows = [float(np.abs(loop.Hx) @ b4)]
    if loop.G.size:
        rows.append(float(np.abs(loop.G).max(axis=0) @ b4))
    return max(max(rows), 1e-6)


def _by_alternation(params, loop, scale, start: float, solves: int, why: str):
    """:func:`certify_sampled_roa_alternation`'s certificate, its method saying why."""
    cert = certify_sampled_roa_alternation(params, loop, scale)
    cert.solves += solves
    cert.seconds = time.perf_counter() - start
    cert.method = f"the alternation of a level bisection and a shape improvement ({why})"
    return cert


def certify_sampled_roa(params: Params, loop: SampledLoop, scale=DEFAULT_SCALE,
                        grid: tuple = (6, 3), refine: int = 20,
                        rate: float | None = None) -> SampledRoaCertificate:
    """Certify a region of attraction of the sampled-data loop (see the module docstring) as
    the optimum over boxes of a convex program.

    For each box of the sampled state xi0 = (phi, phi_d, theta, theta_d, a) the largest
    certified tilt is one SDP (:class:`_BoxProgram`) whose answer is checked in P-form in
    floating point. The boxes: tilt theta_m, tilt rate ratio * theta_m, input
    a = f a_ref(theta_m, ratio theta_m) (the linear law's command there; at most the
    saturation), wheel speed g K a (K a the speed a held input drives the wheel to, K the
    servo's gain). They are searched on a fixed grid (``grid``: tilts from 8 to 70 deg x ratios
    2 to 16 1/s, f = g = 1; where the smallest is not certified, tilts of 2 deg and 0.5 deg at
    the same ratios; where none of these is, or for loops of more than
    :data:`BOX_SEARCH_MAX_STATES` states, :func:`certify_sampled_roa_alternation`, and the
    certificate's ``method`` says so) and refined by Nelder-Mead over (theta_m, ratio, f, g)
    (``refine`` evaluations, fixed tolerances). The result is the loop's, not a search
    path's: each box's optimum moves continuously with the loop, and the search over them
    is fixed (a grid argmax or a Nelder-Mead comparison can still flip between near-equal
    boxes; :func:`certify_sampled_roa_alternation`'s result moved by up to half under a
    1e-9 change of the gains). The programs are solved in the coordinates in which the
    linear loop's own Lyapunov function is |y|^2.

    Parameters
    ----------
    params : Params
    loop : SampledLoop
        From :func:`sampled_loop`.
    scale : sequence of 4 float
        Scale of the plant states in the programs; the controller chain's states are scaled
        as what they settle at (:func:`_chain_scale`).
    grid : (int, int)
        Tilts x ratios of the first search.
    refine : int
        Nelder-Mead's evaluations (0: the grid alone).
    rate : float, optional
        nu of the programs, V+ <= (1 - nu) V; default a fiftieth of the linear loop's own
        decrease per period, 1 - max |pole|^2. The certificate's margin eps (its decrease
        below -eps |z / scale|^2) is half of nu lambda_min(P).

    Returns
    -------
    SampledRoaCertificate
    """
    from scipy.optimize import minimize

    start = time.perf_counter()
    lmi, poles = _sampled_lmi(loop, scale)
    if loop.n > BOX_SEARCH_MAX_STATES:
        return _by_alternation(params, loop, scale, start, 0,
                               f"{loop.n} states: the box programs' SDPs grow as n^2 variables")
    nu = 0.02 * (1 - float(np.max(np.abs(poles))) ** 2) if rate is None else float(rate)
    if not 0 < nu < 1:
        raise ValueError(f"rate {nu!r}: the decrease per period must lie in (0, 1)")
    program = _BoxProgram(lmi, params, nu)
    servo_gain = abs(params.servo.K)
    solves, best, history = 0, None, []

    def evaluate(theta_m: float, ratio: float, f: float, g: float = WHEEL_SPEED_SHARE) -> float:
        nonlocal solves, best
        theta_m = min(theta_m, math.radians(85.0))
        a = f * _input_reference(loop, theta_m, ratio * theta_m)
        if loop.u_max is not None:
            a = min(a, loop.u_max)
        box = np.array([1.0, g * servo_gain * a, theta_m, ratio * theta_m, a])
        got, k = program.certify(box)
        solves += k
        if got is not None and (best is None or got[0] > best[0]):
            best = got
            history.append(got[0])
        return got[0] if got is not None else 0.0

    tilts = np.radians(np.geomspace(8.0, 70.0, grid[0]))
    ratios = np.geomspace(2.0, 16.0, grid[1])
    values = np.array([[evaluate(tilts[0], q, 1.0) for q in ratios]])
    if best is not None:
        values = np.vstack([values] + [[evaluate(th, q, 1.0) for q in ratios]
                                       for th in tilts[1:]])
    for _ in range(SMALLER_TILTS):  # a loop whose set is smaller: tilts a quarter as large
        if best is not None:
            break
        tilts = tilts[:1] / 4
        values = np.array([[evaluate(tilts[0], q, 1.0) for q in ratios]])
    if best is None:  # no box program solved (a loop its solver fails on): the alternation
        return _by_alternation(params, loop, scale, start, solves,
                               "no box program was solved for this loop")
    if refine > 0:
        i, j = np.unravel_index(np.argmax(values), values.shape)
        x0 = np.array([math.log(tilts[i]), math.log(ratios[j]), 0.0, math.log(WHEEL_SPEED_SHARE)])
        simplex = np.array([x0, x0 + [0.15, 0, 0, 0], x0 + [0, 0.3, 0, 0], x0 + [0, 0, -0.4, 0],
                            x0 + [0, 0, 0, -0.5]])
        minimize(lambda v: -evaluate(*np.exp(v)), x0, method="Nelder-Mead",
                 options={"initial_simplex": simplex, "maxfev": refine, "xatol": 1e-3,
                          "fatol": 1e-5})
    _, P, rho, _, _, bounds, eps = best
    # the reach box with the set's own wheel angle (the box programs' remainder bounds and
    # the other components' reach do not depend on it, so their boxes give it a nominal width)
    own = _start_box(loop, P, rho, lmi.scale)
    again = remainder_bounds(params, own, loop.A, loop.B, loop.period)
    reach = bounds.reach.copy() if again is None else np.maximum(again.reach, bounds.reach)
    # |phi(s)| <= |phi(0)| + s max |phi_d| within the period, in any case
    reach[0] = max(reach[0], own[0] + loop.period * reach[1])
    Si = np.diag(1 / lmi.scale)
    P_phys = Si @ P @ Si
    return SampledRoaCertificate(P=P_phys, rho=rho, loop=loop,
                                 certified_tilt=math.sqrt(rho / P_phys[2, 2]),
                                 reach=reach, margin=eps, tilt_history=history,
                                 solves=solves, seconds=time.perf_counter() - start)


def certify_sampled_roa_alternation(params: Params, loop: SampledLoop,
                                    scale=DEFAULT_SCALE, iterations: int = 8, bisection_steps: int = 6,
                                    patience: int = 2) -> SampledRoaCertificate:
    """The sampled-data certificate by the alternation of a level bisection and a shape
    improvement (the method :func:`certify_sampled_roa` replaced; kept as its reference).

    Its result follows the search's path: the paper LQR's 17.3 deg moves to 9-14 deg when its
    gains change by 1e-9 (relative), since the bisection meets solver failures at different
    levels and the alternation then takes another course.

    Parameters
    ----------
    params : Params
    loop : SampledLoop
        From :func:`sampled_loop`.
    scale : sequence of 4 float
        Scale of the plant states in the programs; a delayed command is scaled as the
        largest input the plant scale asks for.
    iterations : int
        Largest number of alternations of the level bisection and the shape improvement
        (fewer when the best tilt grew by under 1 % over the last ``patience`` ones).
    bisection_steps : int

    Returns
    -------
    SampledRoaCertificate
    """
    start = time.perf_counter()
    lmi, poles = _sampled_lmi(loop, scale)
    sc = lmi.scale
    beta = max(float(np.max(np.abs(poles))) ** 2, 1e-6) ** 0.2  # a slower decay than the loop's
    beta = min(max(beta, float(np.max(np.abs(poles))) ** 2 * 1.0001), 1 - 1e-9)
    P = _initial_lyapunov(lmi, beta)
    # the decrease margin: a hundredth of the linear loop's own decrease per period
    eps = 1e-2 * (1 - beta) * float(np.min(np.linalg.eigvalsh(P)))
    solves = 1
    history: list[float] = []
    best = None
    hi, known = 1.0, None
    for _ in range(iterations):
        rho, mult, k = largest_level(lambda r: _level_feasible(lmi, params, P, r, eps), hi,
                                     bisection_steps, known, first_growth=8.0)
        solves += k
        if mult is None:
            break
        tilt = sc[2] * math.sqrt(rho / P[2, 2])
        history.append(tilt)
        if best is None or tilt > best[2]:
            best = (P.copy(), rho, tilt, mult[2].reach)
        if len(history) > patience and max(history[-patience:]) < max(history[:-patience]) * 1.01:
            break  # no gain over the last ``patience`` alternations
        P_new, k = _improve_shape(lmi, params, P, rho, mult, eps)
        solves += k
        if P_new is None:
            break
        # the new shape at the old level, checked on its own box (and in floating point)
        again = _level_feasible(lmi, params, P_new, rho, eps)
        solves += 1
        if again is None:
            break
        P, hi, known = P_new, rho * 4, (rho, again)
    if best is None:
        raise RuntimeError("no certified level of the sampled-data loop, even near the origin")
    P, rho, _, reach = best
    Si = np.diag(1 / sc)
    P_phys = Si @ P @ Si
    return SampledRoaCertificate(P=P_phys, rho=rho, loop=loop,
                                 certified_tilt=math.sqrt(rho / P_phys[2, 2]), reach=reach,
                                 margin=eps, tilt_history=history, solves=solves,
                                 seconds=time.perf_counter() - start)


# ------------------------------------------------------------------ simulation (Drake)
class SampledLoopSimulator:
    """The sampled-data loop in Drake, independent of the certificate's algebra: the paper's
    plant (``SymbolicVectorSystem``, continuous), the controller chain a discrete
    ``LinearSystem`` at the period (state: the applied input, then the chain's state; it
    samples the plant state at each tick), a ``Saturation`` between them.

    ``step(z)`` is the one-period map z_k -> z_k+1; ``converges(z0)`` simulates from a sampled
    state until the robot falls, every scaled plant state is within ``tolerance``, or what is
    left is the linear loop's: from the sampled state now, the linearized loop (unsaturated)
    keeps the tilt under ``linear_tilt`` and the input under half the saturation all the way
    to the equilibrium (the wheel angle's slow return, tens of seconds at the paper's gains,
    is then not simulated out); ``horizon`` bounds the rest.
    """

    def __init__(self, params: Params, loop: SampledLoop, horizon: float = 600.0,
                 tolerance: float = 1e-2, fall_angle: float = math.pi / 2, scale=DEFAULT_SCALE,
                 linear_tilt: float = math.radians(2.0)):
        from pydrake.systems.analysis import Simulator
        from pydrake.systems.framework import DiagramBuilder
        from pydrake.systems.primitives import LinearSystem, Saturation

        from ..models.nonlinear import paper_symbolic_system

        T, m = loop.period, loop.F.shape[0]
        # controller state (a, c): a+ = Hc c + Hx x (the input applied over the coming
        # period), c+ = F c + G x (the law's states and the delay line)
        Ac = np.zeros((1 + m, 1 + m))
        Bc = np.zeros((1 + m, 4))
        Ac[0, 1:], Bc[0] = loop.Hc, loop.Hx
        Ac[1:, 1:], Bc[1:] = loop.F, loop.G
        Cc = np.zeros((1, 1 + m))
        Cc[0, 0] = 1.0
        builder = DiagramBuilder()
        plant = builder.AddSystem(paper_symbolic_system(params))
        ctrl = builder.AddSystem(LinearSystem(Ac, Bc, Cc, np.zeros((1, 4)), T))
        builder.Connect(plant.get_output_port(0), ctrl.get_input_port(0))
        if loop.u_max is None:
            builder.Connect(ctrl.get_output_port(0), plant.get_input_port(0))
        else:
            sat = builder.AddSystem(Saturation([-loop.u_max], [loop.u_max]))
            builder.Connect(ctrl.get_output_port(0), sat.get_input_port(0))
            builder.Connect(sat.get_output_port(0), plant.get_input_port(0))
        self._diagram = builder.Build()
        self._sim = Simulator(self._diagram)
        self._sim.get_mutable_integrator().set_target_accuracy(1e-9)
        self._context = self._sim.get_mutable_context()
        self._ctrl_context = ctrl.GetMyMutableContextFromRoot(self._context)
        self._plant_context = plant.GetMyMutableContextFromRoot(self._context)
        self.loop, self.horizon, self.tolerance = loop, horizon, tolerance
        self.fall_angle = fall_angle
        self._scale = np.asarray(scale, dtype=float)[:4]
        self._tail = LinearTail(loop.matrices()[0], loop.H, loop.u_max, linear_tilt)

    def _start(self, z):
        z = np.asarray(z, dtype=float)
        self._context.SetTime(0.0)
        self._plant_context.SetContinuousState(z[:4])
        # before the tick at t = 0: the applied slot is overwritten by it
        self._ctrl_context.SetDiscreteState(np.concatenate([[0.0], z[4:]]))
        self._sim.Initialize()

    def _state(self) -> np.ndarray:
        x = self._plant_context.get_continuous_state_vector().CopyToVector()
        c = self._ctrl_context.get_discrete_state_vector().CopyToVector()
        return np.concatenate([x, c[1:]])

    def step(self, z, periods: int = 1) -> np.ndarray:
        """The sampled state ``periods`` periods after z (before that tick's update)."""
        self._start(z)
        self._sim.AdvanceTo(periods * self.loop.period)
        return self._state()

    def converges(self, z0) -> bool:
        """Whether the loop from the sampled state z0 reaches the equilibrium."""
        self._start(z0)
        T, t = self.loop.period, 0.0
        chunk = 50 * T
        while t < self.horizon:
            t += chunk
            try:
                self._sim.AdvanceTo(t)
            except RuntimeError:
                return False
            x = self._plant_context.get_continuous_state_vector().CopyToVector()
            if abs(x[2]) > self.fall_angle or not np.all(np.isfinite(x)):
                return False
            if np.max(np.abs(x / self._scale)) < self.tolerance:
                return True
            if abs(x[2]) < self._tail.linear_tilt and self._tail.safe(self._state())[0]:
                return True
        return False


def sampled_recoverable_tilt(params: Params, loop: SampledLoop, steps: int = 12,
                             limit: float = math.pi / 2 - 1e-3) -> float:
    """The largest tilt from rest (no command pending) the sampled loop recovers from in
    simulation (bisection; assumes one crossing) [rad]."""
    sim = SampledLoopSimulator(params, loop)
    z = np.zeros(loop.n)

    def ok(theta):
        z[2] = theta
        return sim.converges(z)

    if ok(limit):
        return limit
    lo, hi = 0.0, limit
    for _ in range(steps):
        mid = 0.5 * (lo + hi)
        if ok(mid):
            lo = mid
        else:
            hi = mid
    return lo


def one_period_map(params: Params, loop: SampledLoop, Z: np.ndarray,
                   substeps: int = 40) -> np.ndarray:
    """z_k -> z_k+1 for a batch of sampled states Z (N, n): the true model integrated over the
    period by classical Runge-Kutta (``substeps`` steps, numpy, batched) with the saturated
    input held; the delay line shifted. Independent of the certificate's algebra and of
    Drake's integrator (:class:`SampledLoopSimulator`)."""
    from ..models.nonlinear import paper_dynamics

    Z = np.atleast_2d(np.asarray(Z, dtype=float))
    a = loop.command(Z)
    if loop.u_max is not None:
        a = np.clip(a, -loop.u_max, loop.u_max)
    x = Z[:, :4].T.copy()
    h = loop.period / substeps

    def f(x):
        return np.array(paper_dynamics(params, x, a))

    for _ in range(substeps):
        k1 = f(x)
        k2 = f(x + 0.5 * h * k1)
        k3 = f(x + 0.5 * h * k2)
        k4 = f(x + h * k3)
        x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    out = np.empty_like(Z)
    out[:, :4] = x.T
    out[:, 4:] = loop.chain_step(Z)
    return out


def sampled_volume_fraction(params: Params, certificate: SampledRoaCertificate,
                            samples: int = 512, box=None, seed: int = 0,
                            horizon: float = 60.0, tolerance: float = 1e-3,
                            scale=DEFAULT_SCALE):
    """The share of the sampled loop's simulated region of attraction in ``box`` (plant
    states, the controller chain at rest) that ``certificate`` covers: a scrambled Sobol
    sample (``samples``, rounded up to a power of two) iterated with the batched one-period
    map (:func:`one_period_map`) until it has converged (phi_d, theta, theta_d within
    ``tolerance`` of their scales and |phi| within the box, or, looked at every 50 periods,
    what is left is the linear loop's: :class:`LinearTail`), the tilt passes 90 deg
    (fallen) or ``horizon`` seconds pass (not converged). Returns a
    :class:`.continuous.VolumeFraction`."""
    from scipy.stats import qmc

    from .continuous import VOLUME_BOX, VolumeFraction

    start = time.perf_counter()
    loop = certificate.loop
    box = tuple(float(b) for b in (VOLUME_BOX if box is None else box))
    m = max(2, math.ceil(math.log2(max(samples, 4))))
    X = (2 * qmc.Sobol(4, scramble=True, seed=seed).random_base2(m) - 1) * np.array(box)
    Z = np.hstack([X, np.zeros((len(X), loop.n - 4))])
    sc = np.asarray(scale, dtype=float)[:4]
    state = np.zeros(len(Z), dtype=int)  # 0 running, 1 converged, -1 fallen or not finite
    current = Z.copy()
    tail = LinearTail(loop.matrices()[0], loop.H, loop.u_max)
    with np.errstate(all="ignore"):
        for k in range(int(round(horizon / loop.period))):
            running = state == 0
            if not running.any():
                break
            current[running] = one_period_map(params, loop, current[running], substeps=10)
            x = current[:, :4]
            fallen = running & ((np.abs(x[:, 2]) > math.pi / 2) | ~np.all(np.isfinite(x), axis=1))
            done = running & ~fallen & (np.max(np.abs(x[:, 1:] / sc[1:]), axis=1) < tolerance) \
                & (np.abs(x[:, 0]) <= box[0])
            state[fallen], state[done] = -1, 1
            if k % 50 == 49:
                left = np.flatnonzero(state == 0)
                state[left[tail.safe(current[left])]] = 1
    return VolumeFraction.of(state == 1, certificate.contains(Z), box,
                             time.perf_counter() - start)
