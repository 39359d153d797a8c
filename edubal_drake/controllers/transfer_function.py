"""``transfer_function``: u = sum over the signals of y of G_i y_i, each G_i = num_i / den_i.

The signals are ``phi``, ``phi_dot``, ``theta``, ``theta_dot`` (each minus its
reference); coefficients in descending powers of s (``domain: s``, sampled
at rate_hz by ``discretization: zoh | tustin``) or of z (``domain: z``, at
rate_hz). Each G_i must be proper. Realized by python-control (``tf2ss``
of each term, then the terms side by side: one state block per signal).
"""

import dataclasses as dc
import typing

import numpy as np

from ..params import Params, ParamsError
from .base import ControllerBase, DesignedController, LinearController, check_choice, register
from .state_space import check_law, discretize, lti_design

__all__ = ["TransferFunction", "TfTerm"]

_SIGNALS = ("phi", "phi_dot", "theta", "theta_dot")


#: The magnitudes a transfer function's nonzero coefficient may have, and the widest ratio of
#: two within one polynomial: beyond them the conversion to state space (SLICOT TD04AD)
#: overflows, loses every digit or does not end.
COEFFICIENT_RANGE = (1e-60, 1e60)
MAX_COEFFICIENT_RATIO = 1e24


def check_polynomial(coefficients, where: str, limits: tuple = COEFFICIENT_RANGE) -> np.ndarray:
    """The coefficients (descending powers) with leading zeros removed, as floats; ParamsError
    naming ``where`` unless every one is finite and every nonzero one within ``limits``
    (default :data:`COEFFICIENT_RANGE`) and :data:`MAX_COEFFICIENT_RATIO` of the others."""
    c = np.trim_zeros(np.asarray(coefficients, dtype=float), "f")
    if not np.all(np.isfinite(c)):
        raise ParamsError(f"{where}: every coefficient must be a finite number")
    nonzero = np.abs(c[c != 0])
    if nonzero.size:
        low, high = limits
        if nonzero.min() < low or nonzero.max() > high:
            raise ParamsError(f"{where}: a coefficient of magnitude "
                              f"{(nonzero.min() if nonzero.min() < low else nonzero.max()):.3g}; "
                              f"nonzero coefficients must be {low:g} .. {high:g} (rescale num and den)")
        if nonzero.max() / nonzero.min() > MAX_COEFFICIENT_RATIO:
            raise ParamsError(f"{where}: coefficients spanning {nonzero.max() / nonzero.min():.2g}; "
                              f"at most {MAX_COEFFICIENT_RATIO:g} within one polynomial")
    return c


@dc.dataclass
class TfTerm:
    """One term num(s) / den(s) (or of z), coefficients in descending powers."""

    num: typing.List[float] = dc.field(default_factory=list)
    den: typing.List[float] = dc.field(default_factory=lambda: [1.0])


@register("transfer_function")
@dc.dataclass
class TransferFunction(ControllerBase):
    """A transfer function from each signal of y to u (see the module docstring).

    Attributes
    ----------
    terms : mapping signal -> {num, den}
        Signals left out do not feed u.
    domain : str
        ``s`` or ``z``.
    discretization : str
        ``zoh`` or ``tustin`` (domain s).
    """

    type: str = "transfer_function"
    terms: typing.Dict[str, TfTerm] = dc.field(default_factory=dict)
    domain: str = "s"
    discretization: str = "tustin"

    def law(self) -> LinearController:
        """The realized law (continuous for domain s, discrete at rate_hz for z)."""
        import control

        dt = 0.0 if self.domain == "s" else self.period
        blocks = []
        for name in _SIGNALS:
            if name not in self.terms:
                blocks.append(None)
                continue
            term = self.terms[name]
            where = f"controller.terms.{name}"
            num = check_polynomial(term.num, f"{where}.num")
            den = check_polynomial(term.den, f"{where}.den")
            if den.size == 0:
                raise ParamsError(f"{where}.den: needs a nonzero coefficient")
            if num.size > den.size:
                raise ParamsError(f"{where}: improper (numerator degree {num.size - 1} > "
                                  f"denominator degree {den.size - 1}); add poles")
            if den.size > 21:
                raise ParamsError(f"{where}.den: at most degree 20")
            blocks.append(control.ss(control.tf(num if num.size else [0.0], den, dt or 0)))
        n = sum(b.nstates for b in blocks if b is not None)
        A, B, C, D = np.zeros((n, n)), np.zeros((n, 4)), np.zeros((1, n)), np.zeros((1, 4))
        k = 0
        for i, b in enumerate(blocks):
            if b is None:
                continue
            m = b.nstates
            A[k:k + m, k:k + m] = b.A
            B[k:k + m, i:i + 1] = b.B
            C[:, k:k + m] = b.C
            D[0, i] = b.D[0, 0]
            k += m
        law = LinearController(A, B, C, D, dt)
        check_law(law)
        return law

    def _validate(self):
        unknown = set(self.terms) - set(_SIGNALS)
        if unknown:
            raise ParamsError(f"controller.terms.{sorted(unknown)[0]}: unknown signal; use "
                              f"{', '.join(_SIGNALS)}")
        if not self.terms:
            raise ParamsError("controller.terms: give at least one term, e.g. theta: {num: [..], den: [..]}")
        check_choice(self, "domain", ("s", "z"))
        check_choice(self, "discretization", ("zoh", "tustin"))
        self.law()

    def synthesize(self, params: Params) -> DesignedController:
        law = self.law()
        if self.domain == "s":
            law = discretize(law, self.period, self.discretization)
        return lti_design(self, law)
