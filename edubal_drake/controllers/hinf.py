"""``hinf``: an H-infinity mixed-sensitivity position loop around the paper's 3-state LQR.

The structure is the paper's SISO one (Sec. 3.1, Fig. 3): the inner 3-state LQR
u = -K3 (phi_dot, theta - theta_cmd, theta_dot) closed on the linear model is the
SISO plant G(s) = P(s) / theta_ref(s) of the paper's transfer function (p = r (phi + theta)
the position), and the outer law theta_cmd = K(s) (p_ref - p) replaces the paper's
P gain. K is synthesized by SLICOT's SB10AD through slycot, as python-control's ``hinfsyn``
calls it but by bisection alone (bounded work, :func:`bounded_hinfsyn`; a continuous-time
design), on the mixed-sensitivity problem with an input disturbance:

    e = r - y,   y = G (theta_cmd + Wd d),   z = (W1 e, W2 theta_cmd, W3 y),

    gamma = || [ W1 S    -W1 S G Wd ]
               [ W2 K S  -W2 K S G Wd ]
               [ W3 T     W3 S G Wd ] ||_inf,    S = 1 / (1 + G K),  T = G K S.

With ``Wd: null`` it is the classic S / KS / T problem of python-control's ``mixsyn``.
Its optimal law cancels the plant's stable poles with zeros (Sefton and Glover, 1990;
Skogestad and Postlethwaite, *Multivariable Feedback Control*, 2005, Sec. 3.8 and 9.3) and
needs a plant without poles on the imaginary axis, but G integrates the speed: the
synthesis then has to move G's poles left (``pole_shift``), the law cancels the shifted
integrator, and the loop keeps a mode at about -pole_shift (a disturbance on the tilt
command is rejected that slowly). The disturbance channel Wd penalizes that (its default
is 0.1) and needs no shift. gamma <= 1 means every weighted closed-loop transfer function
is below 1 at every frequency (|S| <= 1/|W1| and so on). The law is discretized at
``rate_hz`` (``discretization: tustin`` by default); modes faster than the Nyquist
frequency (SB10AD leaves one far out) are residualized first. The compute delay and the
sampling are not in the synthesis model: ``edubal verify`` judges the loop as it runs.
"""

import dataclasses as dc
import typing

import numpy as np

from ..params import Params, ParamsError
from .base import (
    ControllerBase,
    DesignedController,
    LinearController,
    Matrix,
    as_matrix,
    check_choice,
    register,
)
from .state_space import check_law, discretize, lti_design
from .transfer_function import TfTerm, check_polynomial

__all__ = ["Hinf", "bounded_hinfsyn", "generalized_plant", "mixed_sensitivity_law", "residualize_fast_modes",
           "weight_system"]

#: The magnitudes a weight's nonzero coefficient may have: SB10AD's bisection from gamma = 1e100
#: takes a minute on a weight of 1e-20 (4 s on 1e-12), and a shaping weight needs no more.
WEIGHT_COEFFICIENT_RANGE = (1e-12, 1e12)
#: Largest degree of a weight's denominator.
MAX_WEIGHT_DEGREE = 10
#: The range of a weight's pole magnitudes [rad/s]: slower than 1e-5 rad/s (a day's time
#: constant) is an integrator to SB10AD's rank tests, faster than 1e6 rad/s is beyond any
#: rate the law runs at.
WEIGHT_POLE_RANGE = (1e-5, 1e6)
#: The least damping ratio of a weight's complex poles: 1e-3 is a 54 dB resonance, more than
#: a shaping filter needs; nearer the axis the Hamiltonians' imaginary-axis test is ill-posed.
MIN_WEIGHT_DAMPING = 1e-3
#: How far the measured norm of the synthesized closed loop may exceed the gamma SB10AD
#: reports before its law is refused as numerically unreliable (relative).
SYNTHESIS_GAMMA_TOLERANCE = 1e-3


def _default_w1() -> TfTerm:
    # |S| <= 2 at high frequency, a position bandwidth of about 0.3 rad/s, |S(0)| <= 0.1.
    return TfTerm(num=[0.5, 0.3], den=[1.0, 0.03])


def _default_w2() -> TfTerm:
    # |K S| <= 10 rad of tilt command per metre of position error.
    return TfTerm(num=[0.1], den=[1.0])


def _default_wd() -> TfTerm:
    # A disturbance on the tilt command of a tenth of the reference's size.
    return TfTerm(num=[0.1], den=[1.0])


def _default_w3() -> TfTerm:
    # |T| <= 2 at low frequency, 1/|W3| below 1 above about 4.3 rad/s (the RHP zero is at 6.8).
    return TfTerm(num=[0.2, 0.5], den=[0.002, 1.0])


def weight_system(term: TfTerm, where: str, biproper: bool = False):
    """A weight num(s)/den(s) as a python-control ``StateSpace``; proper, stable, finite.

    ``biproper``: the weight must not vanish at infinite frequency (W2: SB10AD needs the
    control channel's direct term to have full rank).
    """
    import control

    num = check_polynomial(term.num, f"{where}.num", WEIGHT_COEFFICIENT_RANGE)
    den = check_polynomial(term.den, f"{where}.den", WEIGHT_COEFFICIENT_RANGE)
    if den.size == 0:
        raise ParamsError(f"{where}.den: needs a nonzero coefficient")
    if num.size == 0:
        raise ParamsError(f"{where}.num: needs a nonzero coefficient (leave the weight out instead)")
    if den.size > MAX_WEIGHT_DEGREE + 1:
        raise ParamsError(f"{where}.den: at most degree {MAX_WEIGHT_DEGREE}")
    if num.size > den.size:
        raise ParamsError(f"{where}: improper (numerator degree {num.size - 1} > denominator degree "
                          f"{den.size - 1}); add poles")
    if biproper and num.size < den.size:
        raise ParamsError(f"{where}: must have a nonzero gain at high frequency (numerator and "
                          "denominator of the same degree), e.g. num: [0.1], den: [1]")
    poles = np.roots(den)
    if poles.size and np.max(poles.real) >= 0.0:
        raise ParamsError(f"{where}.den: the weight must be stable (poles in the open left half "
                          f"plane), got a pole at {complex(poles[np.argmax(poles.real)]):.4g}")
    low, high = WEIGHT_POLE_RANGE
    for pole in poles:
        if not low <= abs(pole) <= high:
            raise ParamsError(f"{where}.den: a pole at {complex(pole):.4g} rad/s; poles must have "
                              f"magnitudes {low:g} .. {high:g} rad/s")
        if -pole.real < MIN_WEIGHT_DAMPING * abs(pole):
            raise ParamsError(f"{where}.den: a pole at {complex(pole):.4g} rad/s has damping ratio "
                              f"{-pole.real / abs(pole):.2g}; use at least {MIN_WEIGHT_DAMPING:g}")
    return control.ss(control.tf(num, den))


def generalized_plant(plant, W1, W2, W3, Wd):
    """The generalized plant of the mixed-sensitivity problem, inputs (r, d, u), outputs
    (z1, z2, z3, e) (python-control ``interconnect``).

    e = r - y, y = G (u + Wd d), z1 = W1 e, z2 = W2 u, z3 = W3 y; W1, W3, Wd may be None
    (their channel left out).
    """
    import control

    def named(system, inputs, outputs):
        return control.ss(system.A, system.B, system.C, system.D, inputs=inputs, outputs=outputs)

    blocks = [named(plant, ["ug"], ["y"]), named(W2, ["u"], ["z2"]),
              control.summing_junction(inputs=["r", "-y"], output="e")]
    inputs, outputs = ["r"], []
    if Wd is not None:
        blocks += [named(Wd, ["d"], ["dd"]), control.summing_junction(inputs=["u", "dd"], output="ug")]
        inputs.append("d")
    else:
        blocks.append(control.summing_junction(inputs=["u"], output="ug"))
    if W1 is not None:
        blocks.append(named(W1, ["e"], ["z1"]))
        outputs.append("z1")
    outputs.append("z2")
    if W3 is not None:
        blocks.append(named(W3, ["y"], ["z3"]))
        outputs.append("z3")
    return control.interconnect(blocks, inplist=inputs + ["u"], outlist=outputs + ["e"])


def mixed_sensitivity_law(plant, W1, W2, W3, Wd, pole_shift: float = 0.0):
    """(K, gamma): the H-infinity law e -> u of the mixed-sensitivity problem on ``plant``
    (a SISO ``StateSpace``; its poles moved left by ``pole_shift`` rad/s for the synthesis),
    by python-control's ``hinfsyn`` (SLICOT SB10AD)."""
    import control

    shifted = control.ss(plant.A - pole_shift * np.eye(plant.nstates), plant.B, plant.C, plant.D)
    P = generalized_plant(shifted, W1, W2, W3, Wd)
    return bounded_hinfsyn(P, 1, 1)


def bounded_hinfsyn(P, nmeas: int, ncon: int):
    """(K, gamma): python-control ``hinfsyn``'s SB10AD call with bounded work.

    ``hinfsyn`` asks SB10AD for bisection followed by scanning (JOB = 3) from gamma = 1e100:
    where the bisection ends early (weights far from attainable) the scan steps gamma down
    from 1e100 towards 0 in small steps and does not end in any useful time. Bisection alone
    (JOB = 1, the same start and tolerance) takes at most a few hundred Riccati solves and
    gives ``hinfsyn``'s gamma wherever that ends. The closed loop of ``P`` and the returned
    law is formed and its H-infinity norm measured (python-control's ``norm``, SLICOT AB13DD):
    a law that does not stabilize it, or whose largest singular value on a frequency grid
    (:func:`_sampled_hinf_norm`) exceeds gamma by more than ``SYNTHESIS_GAMMA_TOLERANCE``,
    is refused (ValueError): its numbers are rounding noise. (python-control's ``norm``,
    SLICOT AB13DD, is not used: on the example's loop, with a controller pole at 7.5e7
    rad/s, it gives 0.716 where 2e5 frequencies give 0.7122 = gamma.)
    """
    import control
    from slycot import sb10ad

    A, B, C, D = (np.asarray(m, dtype=float) for m in (P.A, P.B, P.C, P.D))
    out = sb10ad(A.shape[0], B.shape[1], C.shape[0], ncon, nmeas, 1e100, A, B, C, D, job=1)
    gamma, K = float(out[0]), control.ss(*out[1:5])
    # SB10AD's own closed loop is not taken on trust: form it and sample its norm.
    closed = control.ss(A, B, C, D).lft(K, nu=ncon, ny=nmeas)
    growth = float(np.max(np.linalg.eigvals(closed.A).real)) if closed.nstates else -np.inf
    norm = _sampled_hinf_norm(closed) if growth < 0.0 else np.inf
    if not norm <= gamma * (1.0 + SYNTHESIS_GAMMA_TOLERANCE):
        raise ValueError(f"numerically unreliable at gamma {gamma:.3g}: the law it returned gives "
                         + (f"a closed-loop norm of {norm:.3g}" if growth < 0.0 else
                            f"an unstable closed loop (growth {growth:.3g} 1/s)"))
    return K, gamma


def _sampled_hinf_norm(system, points: int = 2000) -> float:
    """The largest singular value of a stable continuous ``system``'s frequency response on
    ``points`` log-spaced frequencies from 1e-3 of its slowest to 1e3 of its fastest mode's
    magnitude, and at 0 and infinity (a lower bound of the H-infinity norm, close where the
    peak is not sharp)."""
    A, B, C, D = (np.asarray(m, dtype=float) for m in (system.A, system.B, system.C, system.D))
    peak = float(np.linalg.norm(D, 2)) if D.size else 0.0
    if not A.size:
        return peak
    magnitudes = np.abs(np.linalg.eigvals(A))
    low = max(float(np.min(magnitudes)), 1e-9) * 1e-3
    high = max(float(np.max(magnitudes)), 1.0) * 1e3
    s = np.concatenate([[0.0], 1j * np.logspace(np.log10(low), np.log10(high), points)])
    eye = np.eye(A.shape[0])
    resolvent_B = np.linalg.solve(s[:, None, None] * eye - A, np.broadcast_to(B, (s.size,) + B.shape))
    response = C @ resolvent_B + D
    return max(peak, float(np.max(np.linalg.svd(response, compute_uv=False))))


def residualize_fast_modes(system, limit: float):
    """``system`` with its modes faster than ``limit`` rad/s (|eigenvalue| > limit) residualized.

    The fast block of the ordered real Schur form is decoupled (a Sylvester equation) and
    replaced by its static gain (x_fast = -A_fast^-1 B_fast e), so the response is kept
    exactly at s = 0 and to first order in |s| / |eigenvalue| below. Returns
    (system, number of modes removed). The fast modes must be stable.
    """
    import control
    from scipy.linalg import schur, solve_sylvester

    A, B, C, D = (np.asarray(m, dtype=float) for m in (system.A, system.B, system.C, system.D))
    if not A.size:
        return system, 0
    T, Z, slow = schur(A, output="real", sort=lambda re, im: abs(complex(re, im)) <= limit)
    fast = A.shape[0] - slow
    if not fast:
        return system, 0
    A11, A12, A22 = T[:slow, :slow], T[:slow, slow:], T[slow:, slow:]
    if np.max(np.linalg.eigvals(A22).real) >= 0.0:
        raise ValueError("the law has an unstable mode faster than the limit")
    X = solve_sylvester(A11, -A22, -A12)          # A11 X - X A22 + A12 = 0
    Bz, Cz = Z.T @ B, C @ Z
    B1 = Bz[:slow] - X @ Bz[slow:]
    C1, C2 = Cz[:, :slow], Cz[:, :slow] @ X + Cz[:, slow:]
    D_slow = D - C2 @ np.linalg.solve(A22, Bz[slow:])
    return control.ss(A11, B1, C1, D_slow), fast


@register("hinf")
@dc.dataclass
class Hinf(ControllerBase):
    """An H-infinity mixed-sensitivity position loop (see the module docstring).

    Attributes
    ----------
    W1, W2, W3 : {num, den}
        The weights on S, K S and T of the position loop, coefficients in descending
        powers of s; proper and stable; W2 with a nonzero high-frequency gain. Left out:
        the defaults of this module (a position bandwidth of about 0.3 rad/s).
        ``W1: null`` or ``W3: null`` leaves that channel out.
    Wd : {num, den}
        The input disturbance's weight (on the tilt command), proper and stable; ``null``:
        none, the classic S / KS / T problem (then ``pole_shift`` > 0 is needed).
    Q, R : matrix
        Weights of the inner 3-state LQR on (phi_dot, theta - theta_cmd, theta_dot), a
        continuous design as the paper's; empty: the paper's (Q = diag(0, 1, 0), R = 100).
    pole_shift : float
        How far the synthesis moves the plant's poles left [rad/s], 0 .. 0.1.
    discretization : str
        ``tustin`` or ``zoh``: how the continuous outer law is sampled at rate_hz.
    """

    type: str = "hinf"
    W1: typing.Optional[TfTerm] = dc.field(default_factory=_default_w1)
    W2: TfTerm = dc.field(default_factory=_default_w2)
    W3: typing.Optional[TfTerm] = dc.field(default_factory=_default_w3)
    Wd: typing.Optional[TfTerm] = dc.field(default_factory=_default_wd)
    Q: Matrix = dc.field(default_factory=list)
    R: Matrix = dc.field(default_factory=list)
    pole_shift: float = 0.0
    discretization: str = "tustin"

    def weights(self):
        """(W1, W2, W3, Wd) as python-control systems (None where left out)."""
        def optional(term, name):
            return weight_system(term, f"controller.{name}") if term is not None else None

        return (optional(self.W1, "W1"), weight_system(self.W2, "controller.W2", biproper=True),
                optional(self.W3, "W3"), optional(self.Wd, "Wd"))

    def inner_weights(self):
        """(Q, R) of the inner LQR: the given ones or the paper's."""
        from ..design import LQR3_WEIGHTS

        Q = as_matrix(self.Q, 3, 3, "controller.Q") if self.Q != [] else LQR3_WEIGHTS[0]
        R = as_matrix(self.R, 1, 1, "controller.R") if self.R != [] else LQR3_WEIGHTS[1]
        return Q, R

    def _validate(self):
        check_choice(self, "discretization", ("tustin", "zoh"))
        if not 0.0 <= self.pole_shift <= 0.1:
            raise ParamsError(f"controller.pole_shift: got {self.pole_shift}, use 0 .. 0.1 rad/s")
        self.weights()
        Q, R = self.inner_weights()
        if np.any(np.linalg.eigvalsh(0.5 * (Q + Q.T)) < -1e-12):
            raise ParamsError("controller.Q: its symmetric part must be positive semidefinite")
        if np.any(np.linalg.eigvalsh(R) <= 0):
            raise ParamsError("controller.R: must be positive definite")

    def outer_design(self, params: Params) -> dict:
        """The continuous design on ``params``: its parts, before the law is sampled.

        Returns a dict with ``plant`` (G, a ``StateSpace``), ``inner_gains`` (K3),
        ``outer`` (K, continuous, fast modes residualized), ``gamma``, ``residualized_modes``
        and ``slowest_decay_rate`` (of the continuous loop on the unshifted G) [1/s].
        """
        from ..design import reduced_model, siso_plant_ss
        from ..linearize import linearize_servo_plant
        from .lqr import lqr_gain

        model = linearize_servo_plant(params)
        Q, R = self.inner_weights()
        K3 = lqr_gain(*reduced_model(model), Q, R)
        plant = siso_plant_ss(model, K3)
        W1, W2, W3, Wd = self.weights()
        try:
            outer, gamma = mixed_sensitivity_law(plant, W1, W2, W3, Wd, self.pole_shift)
        except (ValueError, ArithmeticError) as err:   # slycot.exceptions derive from ValueError
            first = " ".join(str(err).split())[:200] or err.__class__.__name__
            hint = ("with Wd left out the plant's integrator needs controller.pole_shift > 0 "
                    "(e.g. 1e-3)" if self.Wd is None and not self.pole_shift else
                    "check the weights W1, W2, W3, Wd")
            raise ParamsError(f"controller: the H-infinity synthesis failed ({first}); {hint}") from None
        # Modes beyond the Nyquist frequency cannot be run by the sampled law: SB10AD leaves
        # one far out (a few 1e7 rad/s) when W2 is a constant; keep its static gain.
        outer, removed = residualize_fast_modes(outer, np.pi / self.period)
        Ap, Bp, Cp = plant.A, plant.B, plant.C
        Ak, Bk, Ck, Dk = outer.A, outer.B, outer.C, outer.D
        loop = np.block([[Ap - Bp @ Dk @ Cp, Bp @ Ck], [-Bk @ Cp, Ak]])
        growth = float(np.max(np.linalg.eigvals(loop).real))
        if growth >= 0.0:
            hint = ("raise controller.pole_shift, give Wd or soften W1" if self.Wd is None else
                    f"soften the weights (gamma {gamma:.3g}; its modes faster than the Nyquist "
                    f"frequency were replaced by their static gain)" if removed else
                    "soften the weights W1, Wd")
            raise ParamsError(f"controller: the synthesized position loop is unstable on the "
                              f"unshifted plant (growth rate {growth:.3g} 1/s); {hint}")
        return {"plant": plant, "inner_gains": K3, "outer": outer, "gamma": gamma,
                "residualized_modes": removed, "slowest_decay_rate": -growth}

    def synthesize(self, params: Params) -> DesignedController:
        design = self.outer_design(params)
        law = self._law(design["outer"], design["inner_gains"], params.robot.r)
        check_law(law)
        info = {"gamma": design["gamma"], "inner_gains": design["inner_gains"].tolist(),
                "outer_states": int(design["outer"].nstates),
                "residualized_modes": design["residualized_modes"],
                "slowest_decay_rate_per_s": design["slowest_decay_rate"],
                "synthesis": "continuous H-infinity mixed sensitivity (SLICOT SB10AD by bisection, "
                             f"through slycot) on G(s{f' + {self.pole_shift:g}' if self.pole_shift else ''})"
                             f" with {'an input disturbance' if self.Wd is not None else 'no disturbance'}"
                             f" channel; the outer law discretized by {self.discretization} at "
                             f"{self.rate_hz:g} Hz"}
        return lti_design(self, law, info)

    def _law(self, outer, K3: np.ndarray, wheel_radius: float) -> LinearController:
        """The whole law on y = (phi, phi_dot, theta, theta_dot) - x_ref at the controller rate.

        e = p_ref - p = -r (y_phi + y_theta), theta_cmd = K e, and
        u = -K3 (y_phi_dot, y_theta - theta_cmd, y_theta_dot).
        """
        continuous = LinearController(np.asarray(outer.A), np.asarray(outer.B), np.asarray(outer.C),
                                      np.asarray(outer.D).reshape(1, 1), 0.0)
        K = discretize(continuous, self.period, self.discretization)
        K3 = np.asarray(K3, dtype=float).ravel()
        E = np.array([[-wheel_radius, 0.0, -wheel_radius, 0.0]])
        A = K.A
        B = K.B @ E
        C = K3[1] * K.C
        D = -np.array([[0.0, K3[0], K3[1], K3[2]]]) + K3[1] * K.D @ E
        return LinearController(A, B, C, D, self.period)
