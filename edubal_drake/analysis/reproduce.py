"""Reproduce the paper's Sections 2-3 with the Drake model and compare with the printed numbers.

Every computed number comes from the Drake diagram built from the URDF and
the parameters (``Linearize``, ``LinearQuadraticRegulator``,
``ControllabilityMatrix``) and python-control (transfer functions, margins).

Verdicts
--------
``match``
    Agrees with the printed value at its printed precision.
``within parameter rounding``
    Does not agree at printed precision, but the printed value lies within
    the range the quantity spans when the printed parameters (m, l, t_EM)
    move within their own rounding intervals: the paper computed with
    unrounded parameters.
``deviation (documented)``
    A known disagreement explained in docs/modeling.md.
``holds`` / ``FAILS``
    A qualitative statement of the paper.
``MISMATCH``
    None of the above.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field

import numpy as np

from .. import paper
from ..design import (
    MotorPiDesign,
    critical_gain,
    design_lqr3,
    design_lqr4,
    motor_pi_for,
    siso_plant,
    tf_coefficients,
)
from ..linearize import LinearModel, linearize_servo_plant
from ..params import Params, parameter_range, replace

__all__ = ["PaperComputation", "Row", "Reproduction", "compute", "reproduce",
           "routh_critical_gain_quartic"]

VERDICT_FAILING = ("MISMATCH", "FAILS")


@dataclass
class PaperComputation:
    """Everything Sections 2-3 compute, for one parameter set."""

    model: LinearModel
    eigenvalues: np.ndarray
    controllability_rank: int
    K4: np.ndarray
    K3: np.ndarray
    G: object
    G_num: np.ndarray
    G_den: np.ndarray
    G_zeros: np.ndarray
    G_poles: np.ndarray
    critical_gain: float
    closed_loop_poles_kp: np.ndarray
    closed_loop_poles_lqr4: np.ndarray
    equilibrium_tilt_deg: float
    motor_pi: MotorPiDesign

    def printed_counterparts(self) -> dict[str, float]:
        """Computed values under the keys of :data:`edubal_drake.paper.PRINTED`."""
        values = {f"K_lqr4[{i}]": float(k) for i, k in enumerate(self.K4.ravel())}
        values.update({f"K_lqr3[{i}]": float(k) for i, k in enumerate(self.K3.ravel())})
        num = _pad(self.G_num, 3)
        den = _pad(self.G_den, 5)
        values.update({
            "G_num[s^2]": num[0], "G_num[s^0]": num[2],
            "G_den[s^3]": den[1], "G_den[s^2]": den[2], "G_den[s^1]": den[3],
            "equilibrium_tilt_deg": self.equilibrium_tilt_deg,
            "servo_K": self.motor_pi.dc_gain,
            "servo_t_em": self.motor_pi.fitted_t_em,
        })
        return values


def _pad(coeffs: np.ndarray, n: int) -> np.ndarray:
    coeffs = np.asarray(coeffs, dtype=float)
    return np.concatenate([np.zeros(n - len(coeffs)), coeffs]) if len(coeffs) < n else coeffs


def compute(params: Params) -> PaperComputation:
    """Run Sections 2-3 of the paper on the Drake model of ``params``."""
    import control
    from pydrake.systems.primitives import ControllabilityMatrix, LinearSystem

    model = linearize_servo_plant(params)
    eig = np.linalg.eigvals(model.A)
    Co = ControllabilityMatrix(LinearSystem(model.A, model.B, model.C, model.D))
    K4 = design_lqr4(model)
    K3 = design_lqr3(model)
    G = siso_plant(model, K3)
    num, den = tf_coefficients(G)
    kp_loop = control.feedback(paper.KP_NYQUIST * G, 1)
    return PaperComputation(
        model=model,
        eigenvalues=eig,
        controllability_rank=int(np.linalg.matrix_rank(Co)),
        K4=K4,
        K3=K3,
        G=G,
        G_num=num,
        G_den=den,
        G_zeros=np.roots(num),
        G_poles=np.roots(den),
        critical_gain=critical_gain(G),
        closed_loop_poles_kp=np.asarray(control.poles(kp_loop)),
        closed_loop_poles_lqr4=np.linalg.eigvals(model.A - model.B @ K4),
        equilibrium_tilt_deg=math.degrees(model.info["theta_eq"]),
        motor_pi=motor_pi_for(params),
    )


def routh_critical_gain_quartic(num: tuple[float, float, float],
                                den: tuple[float, float, float, float]) -> float:
    """Critical P gain of G = (b2 s^2 + b0) / (s^4 + a3 s^3 + a2 s^2 + a1 s) by Routh-Hurwitz.

    The closed loop s^4 + a3 s^3 + (a2 + k b2) s^2 + a1 s + k b0 is stable iff
    its coefficients are positive and a3 (a2 + k b2) a1 > a1^2 + a3^2 k b0,
    which is linear in k; the boundary is the critical gain. This is the
    closed-form check of :func:`~edubal_drake.design.critical_gain`.
    """
    b2, b0 = num[0], num[-1]
    a3, a2, a1 = den[0], den[1], den[2]
    return (a3 * a2 * a1 - a1**2) / (a3**2 * b0 - a3 * b2 * a1)


@dataclass
class Row:
    """One line of the reproduction table."""

    quantity: str
    paper: str
    computed: str
    rel_error: float | None
    verdict: str


@dataclass
class Reproduction:
    """The reproduction table and the computed data behind it."""

    rows: list[Row]
    computation: PaperComputation
    params: Params
    rounding_ranges: dict[str, tuple[float, float]] = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        """True when no row is a MISMATCH or FAILS."""
        return all(row.verdict not in VERDICT_FAILING for row in self.rows)

    def to_json(self) -> dict:
        """The JSON object of ``edubal paper --json``."""
        c = self.computation
        pi = c.motor_pi
        return {
            "A": c.model.A.tolist(),
            "B": c.model.B.tolist(),
            "C": c.model.C.tolist(),
            "D": c.model.D.tolist(),
            "state": list(c.model.state),
            "eigenvalues_A": [[float(e.real), float(e.imag)] for e in c.eigenvalues],
            "controllability_rank": c.controllability_rank,
            "K_lqr4": c.K4.ravel().tolist(),
            "K_lqr3": c.K3.ravel().tolist(),
            "G_num": c.G_num.tolist(),
            "G_den": c.G_den.tolist(),
            "G_zeros": [[float(z.real), float(z.imag)] for z in c.G_zeros],
            "G_poles": [[float(p.real), float(p.imag)] for p in c.G_poles],
            "critical_gain": c.critical_gain,
            "kp_nyquist": paper.KP_NYQUIST,
            "closed_loop_poles_kp": [[float(p.real), float(p.imag)] for p in c.closed_loop_poles_kp],
            "equilibrium_tilt_deg": c.equilibrium_tilt_deg,
            "motor_pi": {
                "Kp": pi.kp, "Ki": pi.ki, "poles": list(pi.poles), "zero": pi.zero,
                "natural_frequency": pi.natural_frequency, "dc_gain": pi.dc_gain,
                "fitted_K": pi.fitted_gain, "fitted_t_em": pi.fitted_t_em,
                "dominant_time_constant": pi.dominant_time_constant,
            },
            "rows": [row.__dict__ for row in self.rows],
            "ok": self.ok,
        }

    def to_markdown(self) -> str:
        """The table as GitHub-flavoured Markdown."""
        lines = ["| quantity | paper | computed | rel. error | verdict |",
                 "|---|---|---|---|---|"]
        for row in self.rows:
            err = "" if row.rel_error is None else f"{row.rel_error:.1e}"
            lines.append(f"| {row.quantity} | {row.paper} | {row.computed} | {err} | {row.verdict} |")
        return "\n".join(lines)

    def to_text(self) -> str:
        """The table as aligned plain text for a terminal."""
        header = ("quantity", "paper", "computed", "rel. error", "verdict")
        body = [(r.quantity, r.paper, r.computed,
                 "" if r.rel_error is None else f"{r.rel_error:.1e}", r.verdict) for r in self.rows]
        widths = [max(len(str(x[i])) for x in [header, *body]) for i in range(5)]
        fmt = "  ".join(f"{{:<{w}}}" for w in widths)
        out = [fmt.format(*header), fmt.format(*("-" * w for w in widths))]
        out += [fmt.format(*row) for row in body]
        return "\n".join(out)


def printed_critical_gain() -> float:
    """The P loop's critical gain of the paper's printed G(s), by the Routh-Hurwitz closed
    form (:func:`routh_critical_gain_quartic`)."""
    return routh_critical_gain_quartic(
        (paper.printed("G_num[s^2]").value, paper.printed("G_num[s^0]").value),
        (paper.printed("G_den[s^3]").value, paper.printed("G_den[s^2]").value,
         paper.printed("G_den[s^1]").value))


def _rounding_corners(params: Params) -> list[Params]:
    """Parameter sets at the corners of the printed parameters' rounding box."""
    spans = []
    for key, text in paper.PRINTED_PARAMETERS.items():
        decimals = len(text.split(".")[1]) if "." in text else 0
        half = 0.5 * 10.0 ** (-decimals)
        section, name = key.split(".")
        value = getattr(getattr(params, section), name)
        low, high = parameter_range(key) or (-math.inf, math.inf)
        # a value printed at the edge of the plausible range: the box stops at the edge
        spans.append([(key, max(low, value - half)), (key, min(high, value + half))])
    return [replace(params, **dict(corner)) for corner in itertools.product(*spans)]


def _verdict(value: paper.PrintedValue, computed: float,
             span: tuple[float, float] | None) -> str:
    if abs(computed - value.value) <= value.half_unit * (1 + 1e-9):
        return "match"
    if span is not None and span[0] - value.half_unit <= value.value <= span[1] + value.half_unit:
        return "within parameter rounding"
    return "MISMATCH"


def _fmt(x: float) -> str:
    return f"{x:.6g}"


def reproduce(params: Params | None = None, rounding_check: bool = True) -> Reproduction:
    """Compute Sections 2-3 and compare with the printed values.

    Parameters
    ----------
    params : Params, optional
        Parameters (default: the paper's).
    rounding_check : bool
        Also evaluate the corners of the printed parameters' rounding box, to
        tell "within parameter rounding" from "MISMATCH".
    """
    params = params or Params()
    comp = compute(params)
    values = comp.printed_counterparts()
    ranges: dict[str, tuple[float, float]] = {}
    if rounding_check:
        corner_values = [compute(p).printed_counterparts() for p in _rounding_corners(params)]
        for key in values:
            samples = [values[key], *(cv[key] for cv in corner_values)]
            ranges[key] = (min(samples), max(samples))

    rows: list[Row] = []
    deviations = {"servo_K", "servo_t_em"}
    for pv in paper.PRINTED:
        computed = values[pv.key]
        rel = abs(computed - pv.value) / abs(pv.value)
        verdict = _verdict(pv, computed, ranges.get(pv.key))
        if pv.key in deviations and verdict == "MISMATCH":
            verdict = "deviation (documented)"
        rows.append(Row(f"{pv.label} ({pv.where})", f"{pv.value:g}", _fmt(computed), rel, verdict))

    # Qualitative statements of the paper.
    n_unstable = int(np.sum(comp.eigenvalues.real > 1e-9))
    rows.append(Row("open loop: eigenvalues with Re > 0 (Sec. 2.3)", "unstable",
                    f"{n_unstable} ({_fmt(max(comp.eigenvalues.real))} 1/s)", None,
                    "holds" if n_unstable >= 1 else "FAILS"))
    rows.append(Row("controllability rank (Sec. 2.3)", "4 (full)", str(comp.controllability_rank),
                    None, "holds" if comp.controllability_rank == 4 else "FAILS"))
    lqr4_stable = bool(np.all(comp.closed_loop_poles_lqr4.real < 0))
    rows.append(Row("LQR 4-state closed loop stable (Sec. 3.2)", "stable",
                    f"max Re {_fmt(max(comp.closed_loop_poles_lqr4.real))}", None,
                    "holds" if lqr4_stable else "FAILS"))
    has_integrator = bool(np.any(np.abs(comp.G_poles) < 1e-8))
    rows.append(Row("G(s) has an integrator (Sec. 3.1)", "yes", "yes" if has_integrator else "no",
                    None, "holds" if has_integrator else "FAILS"))
    rhp_zeros = comp.G_zeros[comp.G_zeros.real > 1e-9]
    printed_zero = math.sqrt(-paper.printed("G_num[s^0]").value / paper.printed("G_num[s^2]").value)
    if len(rhp_zeros):
        z = float(rhp_zeros.real.max())
        rows.append(Row("G(s) non-minimum-phase zero [1/s] (Sec. 3.1)",
                        f"{printed_zero:.4g} (from printed G)", _fmt(z),
                        abs(z - printed_zero) / printed_zero,
                        "match" if abs(z - printed_zero) / printed_zero < 1e-3 else "MISMATCH"))
    else:
        rows.append(Row("G(s) non-minimum-phase zero (Sec. 3.1)", "yes", "none", None, "FAILS"))
    kp_stable = bool(np.all(comp.closed_loop_poles_kp.real < 0))
    rows.append(Row(f"P position loop Kp = {paper.KP_NYQUIST} stable (Fig. 5)", "stable",
                    f"max Re {_fmt(max(comp.closed_loop_poles_kp.real))}", None,
                    "holds" if kp_stable else "FAILS"))
    routh = printed_critical_gain()
    rel = abs(comp.critical_gain - routh) / routh
    rows.append(Row("critical gain of the P loop (Sec. 3.1)", f"{routh:.4g} (Routh on printed G)",
                    _fmt(comp.critical_gain), rel, "match" if rel < 2e-3 else "MISMATCH"))
    pi = comp.motor_pi
    t_em = paper.printed("servo_t_em").value
    rows.append(Row("servo t_EM from the dominant PI pole [s] (Sec. 2.2)", f"{t_em:g}",
                    _fmt(pi.dominant_time_constant), abs(pi.dominant_time_constant - t_em) / t_em,
                    "deviation (documented)"))
    return Reproduction(rows, comp, params, ranges)
