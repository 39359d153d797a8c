"""Sound interval arithmetic for certificates: scalars (batched) and matrices (midpoint-radius).

Every result encloses the exact result of the operation on every point of its operands,
in IEEE-754 double precision with round-to-nearest (numpy's default; nothing here changes
the rounding mode), assuming no overflow:

* :class:`Interval` holds ``[lo, hi]`` arrays (one interval per entry, so a batch of
  sub-boxes evaluates in one pass). Each ``+ - * /`` is rounded outwards by one ulp
  (``nextafter``), which is sound because IEEE's basic operations are correctly rounded
  (error at most half an ulp). ``sin``/``cos`` of a float are widened by two ulps (glibc's
  are accurate to one); of an interval, bounded by the Lipschitz constant 1.
* :class:`IntervalMatrix` holds a midpoint and a radius (..., n, m). A product's rounding
  error is bounded by ``gamma_n |A||B|`` (Higham, *Accuracy and Stability of Numerical
  Algorithms*, 2nd ed., Sec. 3.5) and the radius computed in floating point is inflated by
  a relative ``4 (n + 3) u`` plus ``n`` smallest subnormals for underflow (the scheme of
  Rump, "Fast and parallel interval arithmetic", BIT 39, 1999).
* :func:`expm` encloses ``exp(M)`` for every ``M`` of an interval matrix: a Taylor
  polynomial with the remainder bounded in the infinity norm, after scaling by a power of
  two (exact) and followed by interval squarings.
* :func:`certainly_positive_definite` proves that every symmetric matrix of an interval
  matrix is positive definite: Weyl's inequality for the radius and a floating-point
  Cholesky factorization with the backward-error bound of Demmel (1989) / Higham Thm. 10.3,
  as in Rump, "Verification of positive definiteness", BIT 46 (2006).
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["Interval", "IntervalMatrix", "expm", "certainly_positive_definite", "UNIT_ROUNDOFF",
           "times_symmetric"]

#: Unit roundoff of IEEE double precision.
UNIT_ROUNDOFF = 2.0**-53
_TINY = 2.0**-1074  # the smallest subnormal


def _gamma(n: int) -> float:
    """gamma_n = n u / (1 - n u), rounded up."""
    u = UNIT_ROUNDOFF
    return np.nextafter(n * u / (1.0 - n * u), np.inf)


def _up(x):
    """``x`` (non-negative, computed with a few roundings) rounded up by a relative 8 u."""
    return np.nextafter(np.asarray(x) * (1.0 + 8 * UNIT_ROUNDOFF), np.inf)


class Interval:
    """Intervals ``[lo, hi]`` (numpy arrays of one shape), every operation rounded outwards."""

    __slots__ = ("lo", "hi")
    __array_ufunc__ = None  # numpy operands defer to our reflected operators

    def __init__(self, lo, hi=None):
        self.lo = np.asarray(lo, dtype=float)
        self.hi = self.lo if hi is None else np.asarray(hi, dtype=float)

    @staticmethod
    def _out(lo, hi) -> "Interval":
        return Interval(np.nextafter(lo, -np.inf), np.nextafter(hi, np.inf))

    @staticmethod
    def of(x) -> "Interval":
        return x if isinstance(x, Interval) else Interval(x)

    @property
    def mid(self) -> np.ndarray:
        return 0.5 * (self.lo + self.hi)

    def contains(self, x) -> np.ndarray:
        return (self.lo <= x) & (x <= self.hi)

    def __add__(self, o):
        if isinstance(o, IntervalDual):
            return NotImplemented
        o = Interval.of(o)
        return Interval._out(self.lo + o.lo, self.hi + o.hi)

    __radd__ = __add__

    def __neg__(self):
        return Interval(-self.hi, -self.lo)

    def __sub__(self, o):
        if isinstance(o, IntervalDual):
            return NotImplemented
        o = Interval.of(o)
        return Interval._out(self.lo - o.hi, self.hi - o.lo)

    def __rsub__(self, o):
        return Interval.of(o) - self

    def __mul__(self, o):
        if isinstance(o, IntervalDual):
            return NotImplemented
        o = Interval.of(o)
        p = np.stack(np.broadcast_arrays(self.lo * o.lo, self.lo * o.hi, self.hi * o.lo,
                                         self.hi * o.hi))
        return Interval._out(p.min(axis=0), p.max(axis=0))

    __rmul__ = __mul__

    def reciprocal(self) -> "Interval":
        """1 / x; the whole real line where the interval contains 0 (nothing is then proved)."""
        zero = (self.lo <= 0) & (self.hi >= 0)
        with np.errstate(divide="ignore"):
            lo, hi = 1.0 / self.hi, 1.0 / self.lo
        return Interval._out(np.where(zero, -np.inf, lo), np.where(zero, np.inf, hi))

    def __truediv__(self, o):
        return self * Interval.of(o).reciprocal()

    def __rtruediv__(self, o):
        return Interval.of(o) * self.reciprocal()

    def square(self) -> "Interval":
        lo2, hi2 = self.lo * self.lo, self.hi * self.hi
        lo = np.where((self.lo <= 0) & (self.hi >= 0), 0.0, np.minimum(lo2, hi2))
        return Interval(np.maximum(np.nextafter(lo, -np.inf), 0.0),
                        np.nextafter(np.maximum(lo2, hi2), np.inf))

    def __pow__(self, k):
        if k == 2:
            return self.square()
        if float(k).is_integer() and k >= 1:
            out = self
            for _ in range(int(k) - 1):
                out = out * self
            return out
        raise ValueError(f"interval power {k!r}: only positive integer powers")


class IntervalMath:
    """``math`` for the generated kernels evaluated on intervals (only sin and cos occur)."""

    @staticmethod
    def _wrap(f, x):
        if isinstance(x, Interval):
            m = x.mid
            w = _up(np.maximum(x.hi - m, m - x.lo))
            v = f(m)
            ulp4 = 4 * np.spacing(np.abs(v)) + 4 * _TINY  # sin/cos within 4 ulps (SVML builds)
            return Interval(np.maximum(np.nextafter(v - w - ulp4, -np.inf), -1.0),
                            np.minimum(np.nextafter(v + w + ulp4, np.inf), 1.0))
        v = f(x)
        ulp4 = 4 * np.spacing(np.abs(v)) + 4 * _TINY
        return Interval(np.maximum(np.nextafter(v - ulp4, -np.inf), -1.0),
                        np.minimum(np.nextafter(v + ulp4, np.inf), 1.0))

    @classmethod
    def sin(cls, x):
        return cls._wrap(np.sin, x)

    @classmethod
    def cos(cls, x):
        return cls._wrap(np.cos, x)


class IntervalMatrix:
    """Interval matrices ``<mid, rad>`` (..., n, m): every matrix with |M - mid| <= rad."""

    __slots__ = ("mid", "rad")
    __array_ufunc__ = None

    def __init__(self, mid, rad=None):
        self.mid = np.asarray(mid, dtype=float)
        self.rad = np.zeros_like(self.mid) if rad is None else np.asarray(rad, dtype=float)

    @staticmethod
    def of(x) -> "IntervalMatrix":
        return x if isinstance(x, IntervalMatrix) else IntervalMatrix(x)

    @staticmethod
    def from_interval(x: Interval) -> "IntervalMatrix":
        """The midpoint-radius form enclosing ``[lo, hi]`` entrywise."""
        mid = 0.5 * (x.lo + x.hi)
        rad = np.maximum(x.hi - mid, mid - x.lo)
        return IntervalMatrix(mid, _up(rad) + _TINY * (rad > 0))

    @property
    def shape(self):
        return self.mid.shape

    @property
    def T(self) -> "IntervalMatrix":
        return IntervalMatrix(np.swapaxes(self.mid, -1, -2), np.swapaxes(self.rad, -1, -2))

    def __getitem__(self, index) -> "IntervalMatrix":
        return IntervalMatrix(self.mid[index], self.rad[index])

    def contains(self, M) -> np.ndarray:
        """Whether ``M`` (..., n, m) lies in the interval matrix, per batch entry."""
        return np.all(np.abs(np.asarray(M) - self.mid) <= self.rad, axis=(-1, -2))

    def magnitude(self) -> np.ndarray:
        """Entrywise upper bound of |M| over the interval matrix."""
        return _up(np.abs(self.mid) + self.rad)

    def __add__(self, o):
        o = IntervalMatrix.of(o)
        mid = self.mid + o.mid
        return IntervalMatrix(mid, _up(self.rad + o.rad + UNIT_ROUNDOFF * np.abs(mid)) + _TINY)

    __radd__ = __add__

    def __neg__(self):
        return IntervalMatrix(-self.mid, self.rad)

    def __sub__(self, o):
        return self + (-IntervalMatrix.of(o))

    def __rsub__(self, o):
        return IntervalMatrix.of(o) - self

    def scale(self, c: float) -> "IntervalMatrix":
        """``c M`` for a float ``c``."""
        mid = c * self.mid
        return IntervalMatrix(mid, _up(abs(c) * self.rad + UNIT_ROUNDOFF * np.abs(mid)) + _TINY)

    def __matmul__(self, o):
        o = IntervalMatrix.of(o)
        n = self.mid.shape[-1]
        mid = self.mid @ o.mid
        am, bm = np.abs(self.mid), np.abs(o.mid)
        rad = am @ o.rad + self.rad @ (bm + o.rad) + _gamma(n + 1) * (am @ bm)
        return IntervalMatrix(mid, rad * (1.0 + 4 * (n + 3) * UNIT_ROUNDOFF) + 2 * n * _TINY)

    def __rmatmul__(self, o):
        return IntervalMatrix.of(o) @ self


def times_symmetric(M: IntervalMatrix, r: np.ndarray) -> IntervalMatrix:
    """``[d] M`` for d in [-r, r] (per batch entry): midpoint 0, radius r |M| (rounded up)."""
    return IntervalMatrix(np.zeros_like(M.mid),
                          r[:, None, None] * M.magnitude() * (1 + 8 * UNIT_ROUNDOFF) + _TINY)


def block(rows: list[list]) -> IntervalMatrix:
    """An interval matrix from a grid of blocks (IntervalMatrix, arrays, or 0 for zeros)."""
    mids, rads = [], []
    for row in rows:
        mids.append([IntervalMatrix.of(b).mid for b in row])
        rads.append([IntervalMatrix.of(b).rad for b in row])
    return IntervalMatrix(np.block(mids), np.block(rads))


def _inf_norm_bound(M: IntervalMatrix) -> np.ndarray:
    """Upper bound of ||M||_inf over the interval matrix, per batch entry (a sum of n terms:
    inflated by gamma_n)."""
    n = M.shape[-1]
    return _up(M.magnitude().sum(axis=-1).max(axis=-1) * (1.0 + _gamma(n)))


def expm(M: IntervalMatrix, terms: int = 18) -> IntervalMatrix:
    """An interval matrix holding ``exp(A)`` for every ``A`` in ``M`` (..., n, n).

    ``M`` is scaled by ``2^-s`` (exact) until its infinity norm is at most 1/2, the
    Taylor polynomial of degree ``terms`` is evaluated by Horner's scheme in interval
    arithmetic, the remainder ``sum_{k > terms} A^k / k!`` is bounded entrywise by
    ``a^(terms+1) / (terms+1)! / (1 - a / (terms + 2))`` (``a`` >= ||A||_inf), and the
    result is squared ``s`` times.
    """
    a = float(np.max(_inf_norm_bound(M)))
    if not math.isfinite(a):   # an unbounded enclosure: nothing can be proved
        return IntervalMatrix(np.full(M.shape, np.nan), np.full(M.shape, np.inf))
    s = max(0, math.ceil(math.log2(a / 0.5))) if a > 0.5 else 0
    scaled = IntervalMatrix(np.ldexp(M.mid, -s), np.ldexp(M.rad, -s))
    a = _up(a * 2.0**-s)
    n = M.shape[-1]
    eye = np.broadcast_to(np.eye(n), M.shape)
    T = IntervalMatrix(eye)
    for k in range(terms, 0, -1):   # Horner: I + A/1 (I + A/2 (... (I + A/terms)))
        AT = scaled @ T
        # fl(1/k) differs from 1/k by at most u/k relative: widen by u/k |A T| for it.
        term = AT.scale(1.0 / k)
        term = IntervalMatrix(term.mid, _up(term.rad + UNIT_ROUNDOFF / k * AT.magnitude()) + _TINY)
        T = IntervalMatrix(eye) + term
    remainder = _up(a ** (terms + 1) / math.factorial(terms + 1) / (1.0 - a / (terms + 2)))
    T = IntervalMatrix(T.mid, _up(T.rad + remainder))
    for _ in range(s):
        T = T @ T
    return T


def certainly_positive_definite(M: IntervalMatrix) -> np.ndarray:
    """True where every symmetric matrix in ``M`` (..., n, n) is provably positive definite.

    The symmetric matrices of ``M`` lie in ``<S, R>``, S = (mid + mid^T) / 2 and
    R = (rad + rad^T) / 2 (plus rounding), and satisfy ``X >= S - ||R||_inf I`` (Weyl;
    ||R||_2 <= ||R||_inf for a symmetric R). ``S - c I`` with c >= ||R||_inf plus a shift
    ``d`` is factorized by Cholesky in floating point; if that succeeds with factor G,
    ``S - (c + d) I + E = G^T G`` with ``|E| <= gamma_(n+1) |G^T||G|`` (Demmel 1989), so
    ``S - c I >= (d - gamma_(n+1) ||G||_F^2 - u max|diag|) I``, positive when the
    computed bound on the right is.
    """
    mid = 0.5 * (M.mid + np.swapaxes(M.mid, -1, -2))
    rad = _up(0.5 * (M.rad + np.swapaxes(M.rad, -1, -2)) + UNIT_ROUNDOFF * np.abs(mid)) + _TINY
    # Congruence with D = diag(2^-k_i) (exact), k_i from the diagonal's magnitude: the test
    # then weighs each row's radius against its own diagonal (definiteness is unchanged).
    d0 = np.diagonal(mid, axis1=-2, axis2=-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        k = np.where(d0 > 0, np.round(0.5 * np.log2(np.where(d0 > 0, d0, 1.0))), 0.0)
    k = k.astype(int)
    factor = np.ldexp(1.0, -(k[..., :, None] + k[..., None, :]))   # one exact power of two
    mid = mid * factor
    rad = rad * factor + 2 * _TINY   # + the rounding of subnormal products (half a TINY each)
    mid = 0.5 * (mid + np.swapaxes(mid, -1, -2))   # symmetric again after any underflow
    rad = _up(rad + UNIT_ROUNDOFF * np.abs(mid)) + _TINY
    n = mid.shape[-1]
    c = _up(rad.sum(axis=-1).max(axis=-1))
    diag = np.abs(np.diagonal(mid, axis1=-2, axis2=-1))
    d = _up(2 * _gamma(n + 2) * (diag.sum(axis=-1) + n * c) + 2 * UNIT_ROUNDOFF * diag.max(axis=-1)
            + 4 * UNIT_ROUNDOFF * c + 4 * n * n * _TINY)
    shifted = mid - (c + d)[..., None, None] * np.eye(n)
    flat = shifted.reshape(-1, n, n)
    out = np.zeros(len(flat), dtype=bool)
    dflat = np.broadcast_to(d, mid.shape[:-2]).reshape(-1)
    c_flat = np.broadcast_to(c + d, mid.shape[:-2]).reshape(-1)
    if np.any(rad < 0):
        raise ValueError("certainly_positive_definite: a negative radius")
    for i, S in enumerate(flat):
        if not np.all(np.isfinite(S)):
            continue
        try:
            G = np.linalg.cholesky(S)
        except np.linalg.LinAlgError:
            continue
        # gamma_(n+1) ||G||_F^2 (the sum inflated by gamma_n^2), the rounding of the diagonal
        # shift fl(mid - fl(c + d)) (u |S_ii| + u (c + d)), and Rump's underflow term.
        error = _up(_gamma(n + 1) * float(np.sum(G * G)) * (1 + _gamma(n * n))
                    + UNIT_ROUNDOFF * (float(np.max(np.abs(np.diagonal(S)))) + 2 * float(c_flat[i]))
                    + 4 * n * n * _TINY)
        out[i] = error < dflat[i]
    return out.reshape(mid.shape[:-2])


class IntervalDual:
    """An Interval value with Interval partial derivatives (forward-mode differentiation).

    ``value`` encloses f over a box and ``grad`` (lo/hi of shape (n_keys, ...)) encloses
    each partial derivative of f over the same box, so that the *mean-value form*
    ``f(c) + sum_i grad_i ([p_i] - c_i)`` (:func:`centred_form`) encloses f with an
    overestimation of the order of the box width squared: the remedy for the dependency
    effect of plain interval evaluation of long expressions.
    """

    __slots__ = ("value", "grad")
    __array_ufunc__ = None

    def __init__(self, value: Interval, grad: Interval):
        self.value, self.grad = value, grad

    @staticmethod
    def of(x, n_keys: int) -> "IntervalDual":
        if isinstance(x, IntervalDual):
            return x
        v = Interval.of(x)
        zero = np.zeros((n_keys, *(np.shape(v.lo) or (1,))))
        return IntervalDual(v, Interval(zero))

    def _other(self, o):
        return IntervalDual.of(o, self.grad.lo.shape[0])

    def __add__(self, o):
        o = self._other(o)
        return IntervalDual(self.value + o.value, self.grad + o.grad)

    __radd__ = __add__

    def __neg__(self):
        return IntervalDual(-self.value, -self.grad)

    def __sub__(self, o):
        o = self._other(o)
        return IntervalDual(self.value - o.value, self.grad - o.grad)

    def __rsub__(self, o):
        return self._other(o) - self

    def __mul__(self, o):
        o = self._other(o)
        return IntervalDual(self.value * o.value, self.grad * o.value + o.grad * self.value)

    __rmul__ = __mul__

    def reciprocal(self) -> "IntervalDual":
        r = self.value.reciprocal()
        return IntervalDual(r, -(self.grad * r.square()))

    def __truediv__(self, o):
        return self * self._other(o).reciprocal()

    def __rtruediv__(self, o):
        return self._other(o) * self.reciprocal()

    def square(self) -> "IntervalDual":
        return IntervalDual(self.value.square(), self.grad * (2.0 * self.value))

    def __pow__(self, k):
        if k == 2:
            return self.square()
        raise ValueError(f"dual power {k!r}: only squares")


def dual_variables(lo: np.ndarray, hi: np.ndarray) -> list[IntervalDual]:
    """The box's coordinates as IntervalDuals: value [lo_i, hi_i], gradient e_i (N boxes)."""
    lo, hi = np.atleast_2d(lo), np.atleast_2d(hi)
    n = lo.shape[1]
    out = []
    for i in range(n):
        g = np.zeros((n, lo.shape[0]))
        g[i] = 1.0
        out.append(IntervalDual(Interval(lo[:, i], hi[:, i]), Interval(g)))
    return out


def centred_form(at_centre, over_box, lo: np.ndarray, hi: np.ndarray) -> Interval:
    """The mean-value enclosure ``f(c) + sum_i f_i'([p]) ([p_i] - c_i)``.

    ``at_centre``: f evaluated on the (point) centre, an Interval or float; ``over_box``: f
    evaluated on :func:`dual_variables` of the box, an IntervalDual (or a constant).
    """
    lo, hi = np.atleast_2d(lo), np.atleast_2d(hi)
    c = 0.5 * (lo + hi)
    fc = Interval.of(at_centre)
    if not isinstance(over_box, IntervalDual):
        return fc
    offset = Interval((lo - c).T, (hi - c).T)       # (n_keys, N), exact up to rounding
    offset = Interval(np.nextafter(offset.lo, -np.inf), np.nextafter(offset.hi, np.inf))
    term = over_box.grad * offset
    total = fc
    for i in range(term.lo.shape[0]):
        total = total + Interval(term.lo[i], term.hi[i])
    # Intersect with the plain interval evaluation (both enclose f).
    plain = over_box.value
    return Interval(np.maximum(total.lo, plain.lo), np.minimum(total.hi, plain.hi))


class DualIntervalMatrix:
    """An interval matrix with interval partial derivatives: ``value`` (N, r, c) encloses a
    matrix function over N boxes, ``grad`` (K, N, r, c) each of its K partial derivatives over
    the same boxes. Sums and products follow the product rule, so a composition of matrix
    operations carries enclosures of its Jacobian (for the mean-value form)."""

    __slots__ = ("value", "grad")
    __array_ufunc__ = None

    def __init__(self, value: IntervalMatrix, grad: IntervalMatrix | None):
        self.value, self.grad = value, grad

    @staticmethod
    def of(x) -> "DualIntervalMatrix":
        return x if isinstance(x, DualIntervalMatrix) else DualIntervalMatrix(IntervalMatrix.of(x),
                                                                              None)

    @property
    def shape(self):
        return self.value.shape

    @property
    def T(self) -> "DualIntervalMatrix":
        return DualIntervalMatrix(self.value.T, None if self.grad is None else self.grad.T)

    def __getitem__(self, index) -> "DualIntervalMatrix":
        index = index if isinstance(index, tuple) else (index,)
        return DualIntervalMatrix(self.value[index],
                                  None if self.grad is None else self.grad[(slice(None), *index)])

    @staticmethod
    def _sum(a, b):
        if a is None:
            return b
        return a if b is None else a + b

    def __add__(self, o):
        o = DualIntervalMatrix.of(o)
        return DualIntervalMatrix(self.value + o.value, self._sum(self.grad, o.grad))

    __radd__ = __add__

    def __neg__(self):
        return DualIntervalMatrix(-self.value, None if self.grad is None else -self.grad)

    def __sub__(self, o):
        return self + (-DualIntervalMatrix.of(o))

    def scale(self, c: float) -> "DualIntervalMatrix":
        return DualIntervalMatrix(self.value.scale(c), None if self.grad is None else
                                  self.grad.scale(c))

    def __matmul__(self, o):
        o = DualIntervalMatrix.of(o)
        g1 = None if self.grad is None else self.grad @ o.value
        g2 = None if o.grad is None else self.value @ o.grad
        return DualIntervalMatrix(self.value @ o.value, self._sum(g1, g2))

    def __rmatmul__(self, o):
        return DualIntervalMatrix.of(o) @ self


def stack_rows(parts: list):
    """Concatenate matrices (arrays, IntervalMatrix or DualIntervalMatrix; (r_i, c) or
    (N, r_i, c)) along their rows, broadcasting them to the batch size N."""
    duals = [p for p in parts if isinstance(p, DualIntervalMatrix)]
    if duals:
        parts = [DualIntervalMatrix.of(p) for p in parts]
        values = stack_rows([p.value for p in parts])
        N = values.shape[:-2]
        K = next(p.grad.shape[0] for p in parts if p.grad is not None)
        mids, rads = [], []
        for p in parts:
            shape = (K, *N, *p.value.shape[-2:])
            if p.grad is None:
                mids.append(np.zeros(shape))
                rads.append(np.zeros(shape))
            else:
                mids.append(np.broadcast_to(p.grad.mid, shape))
                rads.append(np.broadcast_to(p.grad.rad, shape))
        return DualIntervalMatrix(values, IntervalMatrix(np.concatenate(mids, axis=-2),
                                                         np.concatenate(rads, axis=-2)))
    parts = [IntervalMatrix.of(p) for p in parts]
    lead = np.broadcast_shapes(*(p.shape[:-2] for p in parts))
    return IntervalMatrix(
        np.concatenate([np.broadcast_to(p.mid, (*lead, *p.shape[-2:])) for p in parts], axis=-2),
        np.concatenate([np.broadcast_to(p.rad, (*lead, *p.shape[-2:])) for p in parts], axis=-2))


def expm_derivatives(M: IntervalMatrix, dM: IntervalMatrix) -> IntervalMatrix:
    """Enclosures of the partial derivatives of ``exp(M(p))`` over a box.

    ``M`` (N, n, n) encloses M(p) and ``dM`` (K, N, n, n) its K partial derivatives over the
    box; by the identity ``exp([[M, E], [0, M]]) = [[exp M, D], [0, exp M]]`` with
    ``D = int_0^1 exp(sM) E exp((1-s)M) ds`` the Frechet derivative of exp at M in the
    direction E, the upper right block of the interval exponential of the block matrix
    encloses every partial derivative (K, N, n, n).
    """
    K = dM.shape[0]
    n = M.shape[-1]
    big_mid = np.zeros((K, *M.shape[:-2], 2 * n, 2 * n))
    big_rad = np.zeros_like(big_mid)
    for s in (slice(0, n), slice(n, 2 * n)):
        big_mid[..., s, s] = M.mid
        big_rad[..., s, s] = M.rad
    big_mid[..., :n, n:] = dM.mid
    big_rad[..., :n, n:] = dM.rad
    E = expm(IntervalMatrix(big_mid, big_rad))
    return E[..., :n, n:]
