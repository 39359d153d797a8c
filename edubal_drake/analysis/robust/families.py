"""EduBal's closed loops as parametric families over an uncertainty box (ideal and as-run).

Both families evaluate the project's own model formulas on intervals, so the certificate
of :mod:`.certificate` is about the loop each model describes:

* :class:`IdealFamily`: the paper's plant (:func:`~edubal_drake.analysis.robust.sampled.
  paper_plant_entries`, the closed form the Monte Carlo and worst-case search use), sampled
  by zero-order hold at the controller's period (interval ``expm``, the period itself may be
  uncertain) with the law and its compute delay; continuous laws give a continuous family.
  Keys: ``robot.m, robot.l, robot.r, robot.g, servo.K, servo.t_em, controller.rate_hz``.
* :class:`AsRunFamily`: the firmware as built (every block linearized by its own sample
  function, :mod:`~edubal_drake.analysis.models.as_run`) on the rolling plant of each parameter
  point: the generated rolling equations (:mod:`edubal_drake.systems._rolling_equations`,
  derived from the URDF's ``MultibodyPlant``) evaluated on intervals, the plant sampled
  exactly over the PI period (interval ``expm``) and the lifted frame composed in interval
  arithmetic. Keys: :data:`~edubal_drake.analysis.robust.sampled.AS_RUN_KEYS`.

The firmware blocks' matrices and the law's are floating-point numbers taken as exact.
"""

from __future__ import annotations

import math
import types

import numpy as np

from ...params import Params, parameter_range
from .interval import (
    DualIntervalMatrix,
    Interval,
    IntervalDual,
    IntervalMath,
    IntervalMatrix,
    block,
    centred_form,
    dual_variables,
    expm,
    expm_derivatives,
    stack_rows,
)

__all__ = ["IdealFamily", "AsRunFamily", "IDEAL_KEYS", "rolling_parameter_enclosure"]

#: Keys the ideal family can vary (the integer compute delay is not among them).
IDEAL_KEYS = ("robot.m", "robot.l", "robot.r", "robot.g", "servo.K", "servo.t_em",
              "controller.rate_hz")


def _box(uncertain, allowed: tuple, model: str):
    """(keys, centre, half width) of the uncertain keys; ValueError naming a key not allowed."""
    keys, lows, highs = [], [], []
    for u in uncertain:
        if u.key not in allowed:
            raise ValueError(f"uncertainty.{u.key}: not a parameter the {model} certificate "
                             f"varies; use {', '.join(allowed)}")
        if not u.high > u.low:
            raise ValueError(f"uncertainty.{u.key}: the certificate needs low < high")
        keys.append(u.key)
        lows.append(u.low)
        highs.append(u.high)
    lows, highs = np.array(lows, dtype=float), np.array(highs, dtype=float)
    return tuple(keys), 0.5 * (lows + highs), 0.5 * (highs - lows)


def _max_scale(keys, centre, half_width) -> float:
    """The largest scale for which the box stays inside every key's physical range (open at 0)."""
    k = math.inf
    for key, c, w in zip(keys, centre, half_width):
        lo, hi = parameter_range(key) or ((1.0, 1e4) if key == "controller.rate_hz" else (0, math.inf))
        lo = max(lo, 0.0)
        k = min(k, (c - lo) / w if c > lo else 0.0, (hi - c) / w if math.isfinite(hi) else math.inf)
    return 0.999 * k


def _columns(params: Params, values: dict, rate_hz):
    """Every key's value (float, array or Interval): the box's where varied, else nominal."""
    out = {}
    for key in IDEAL_KEYS:
        if key in values:
            out[key] = values[key]
        elif key == "controller.rate_hz":
            out[key] = rate_hz
        else:
            section, name = key.split(".")
            out[key] = float(getattr(getattr(params, section), name))
    return out


class IdealFamily:
    """The ideal loop (paper plant, exact states, the law, its delay) over a box.

    Parameters
    ----------
    params : Params
        The nominal robot.
    uncertain : list of :class:`~edubal_drake.analysis.robust.sampled.Uncertain`
        The box (keys of :data:`IDEAL_KEYS`).
    controller : DesignedController, LinearController or gain row
        As :func:`~edubal_drake.analysis.robust.sampled.stability_measure` takes it.
    rate_hz, delay_samples : optional
        Controller rate (None: the law's; continuous when it has none) and compute delay.
    """

    def __init__(self, params: Params, uncertain, controller, rate_hz=None, delay_samples=None):
        from .sampled import _as_law

        self.params = params
        self.law, self.rate_hz, self.delay = _as_law(controller, rate_hz, delay_samples)
        self.delay = int(self.delay or 0)
        self.keys, self.centre, self.half_width = _box(uncertain, IDEAL_KEYS, "ideal")
        self.discrete = self.rate_hz is not None
        if not self.discrete and "controller.rate_hz" in self.keys:
            raise ValueError("uncertainty.controller.rate_hz: a continuous law has no rate")
        if self.discrete and not self.law.dt and self.law.states:
            raise ValueError("controller: a continuous law with states needs a continuous analysis")
        self.period = 1.0 / self.rate_hz if self.discrete else 1.0
        self.max_scale = _max_scale(self.keys, self.centre, self.half_width)

    def _plant(self, values: dict):
        from .sampled import paper_plant_entries

        c = _columns(self.params, values, self.rate_hz)
        e = paper_plant_entries(c["robot.m"], c["robot.r"], c["robot.l"], c["robot.g"],
                                c["servo.K"], c["servo.t_em"])
        return e, c["controller.rate_hz"]

    def _closed_loop(self, Phi: IntervalMatrix, Gamma: IntervalMatrix,
                     derivative: bool = False) -> IntervalMatrix:
        """The closed loop (x, law state, delay line) from the sampled plant (or, continuous,
        from A and B); ``derivative``: the same linear map without its constant (law) part,
        which turns derivatives of Phi and Gamma into the closed loop's."""
        law, d = self.law, self.delay
        lead = Phi.shape[:-2]
        nc = law.states
        keep = 0.0 if derivative else 1.0
        Ac, Bc, Cc, Dc = (np.broadcast_to(np.asarray(M, float), (*lead, *np.shape(M)))
                          for M in (law.A, law.B[:, :4], law.C, law.D[:, :4]))
        Ac_, Bc_ = keep * Ac, keep * Bc

        def zeros(a, b):
            return np.zeros((*lead, a, b))

        if not self.discrete or d == 0:
            top = [Phi + Gamma @ Dc] + ([Gamma @ Cc] if nc else [])
            return block([top] + ([[Bc_, Ac_]] if nc else []))
        shift = np.zeros((d, d))
        shift[np.arange(d - 1), np.arange(1, d)] = keep
        rows = [[Phi] + ([zeros(4, nc)] if nc else []) + [Gamma @ np.eye(1, d)]]
        if nc:
            rows.append([Bc_, Ac_, zeros(nc, d)])
        last_x = zeros(d, 4)
        last_x[..., d - 1, :] = keep * Dc[..., 0, :]
        line_row = [last_x]
        if nc:
            last_c = zeros(d, nc)
            last_c[..., d - 1, :] = keep * Cc[..., 0, :]
            line_row.append(last_c)
        line_row.append(np.broadcast_to(shift, (*lead, d, d)))
        rows.append(line_row)
        return block(rows)

    def _rows(self, values: dict) -> list:
        """The 5 x 5 matrix [[A h, B h], [0, 0]] (continuous: [[A, B], [0, 0]]) as scalars."""
        e, rate = self._plant(values)
        rows = [[0.0] * 5 for _ in range(5)]
        for name, value in e.items():
            rows[int(name[1])][int(name[2]) if name[0] == "A" else 4] = value
        if self.discrete:
            h = Interval.of(rate).reciprocal() if isinstance(rate, float) else 1.0 / rate
            rows = [[x * h for x in row] for row in rows]
        return rows

    def _from_exponential(self, E: IntervalMatrix, derivative: bool = False) -> IntervalMatrix:
        return self._closed_loop(E[..., :4, :4], E[..., :4, 4:], derivative)

    def enclosure(self, lo: np.ndarray, hi: np.ndarray) -> IntervalMatrix:
        lo, hi = np.atleast_2d(lo), np.atleast_2d(hi)
        rows = self._rows({k: Interval(lo[:, i], hi[:, i]) for i, k in enumerate(self.keys)})
        M = _matrix(rows, len(lo))
        return self._from_exponential(expm(M) if self.discrete else M)

    def centred(self, lo: np.ndarray, hi: np.ndarray):
        """(the loop at each box centre, enclosures of its partial derivatives over each box)."""
        lo, hi = np.atleast_2d(lo), np.atleast_2d(hi)
        N, K = len(lo), len(self.keys)
        c = 0.5 * (lo + hi)
        M = _matrix(self._rows({k: Interval(c[:, i]) for i, k in enumerate(self.keys)}), N)
        Fc = self._from_exponential(expm(M) if self.discrete else M)
        dual = _dual_matrix(self._rows(dict(zip(self.keys, dual_variables(lo, hi)))), N, K)
        dE = expm_derivatives(dual.value, dual.grad) if self.discrete else dual.grad
        return Fc, self._from_exponential(dE, derivative=True)

    def matrices(self, points: np.ndarray) -> np.ndarray:
        points = np.atleast_2d(points)
        return _point_matrices(self, points)

    def loop_point(self, lo: np.ndarray, hi: np.ndarray, point: str = "plant input"
                   ) -> tuple[IntervalMatrix, np.ndarray]:
        """The loop broken at ``point`` as a rank-one term of the closed loop: (b, c) with the
        loop whose signal at ``point`` is multiplied by f equal to F + (f - 1) b c'.

        ``plant input``: with a compute delay, f scales the law's output entering the delay
        line (the same SISO loop: a scalar commutes with the delay), so b is the line's last
        slot and c the law's output row [Dc, Cc, 0]; without one b = [Gamma; 0] (continuous:
        [B; 0]) and c = [Dc, Cc]. ``sensor NAME`` (phi, phi_dot, theta, theta_dot): f scales
        the law's input of that state, so c picks the state and b is the law's column for it
        (its state's Bc_i and, into the delay line, Dc_i; without a delay Gamma Dc_i). b is
        enclosed over each box (shape (N, s, 1)) where it depends on the parameters.
        """
        lo, hi = np.atleast_2d(lo), np.atleast_2d(hi)
        law, d, N = self.law, self.delay, len(lo)
        nc = law.states
        Dc, Cc = np.asarray(law.D, float)[:, :4], np.asarray(law.C, float).reshape(1, nc)
        Bc = np.asarray(law.B, float)[:, :4].reshape(nc, 4)
        sensors = ("sensor phi", "sensor phi_dot", "sensor theta", "sensor theta_dot")
        if point != "plant input" and point not in sensors:
            raise ValueError(f"point: got {point!r}; use plant input or {', '.join(sensors)}")
        delayed = self.discrete and d > 0
        s = 4 + nc + (d if delayed else 0)
        if point == "plant input":
            c = np.concatenate([Dc[0], Cc[0], np.zeros(d if delayed else 0)])
            gain = 1.0
        else:
            i = sensors.index(point)
            c = np.eye(s)[i]
            gain = float(Dc[0, i])
        b = np.zeros((N, s, 1))
        if point != "plant input" and nc:
            b[:, 4:4 + nc, 0] = Bc[:, sensors.index(point)]
        if delayed:
            b[:, s - 1, 0] = gain
            return IntervalMatrix(b), c
        rows = self._rows({k: Interval(lo[:, i], hi[:, i]) for i, k in enumerate(self.keys)})
        M = _matrix(rows, N)
        column = (expm(M) if self.discrete else M)[..., :4, 4:]
        head = column.scale(gain) if gain != 1.0 else column
        b = block([[head]] + ([[IntervalMatrix(b[:, 4:])]] if nc else []))
        return b, c

    def plant_input(self, lo: np.ndarray, hi: np.ndarray) -> tuple[IntervalMatrix, np.ndarray]:
        """:meth:`loop_point` at the plant input."""
        return self.loop_point(lo, hi, "plant input")


def _point_matrices(family, points: np.ndarray) -> np.ndarray:
    """Floating-point matrices at points: the midpoints of the enclosures of degenerate boxes."""
    return family.enclosure(points, points).mid


# ---------------------------------------------------------------------------- as-run family
def _interval_kernel(name: str, trig=IntervalMath):
    """The generated rolling kernel ``name`` as plain Python, its ``math`` replaced by
    ``trig`` (interval sin and cos by default; ``math`` for arrays of floats)."""
    from ...rolling_kernel import kernels

    compiled = getattr(kernels(), name)
    py = compiled.py_func
    scope = dict(py.__globals__)
    scope["math"] = trig
    return types.FunctionType(py.__code__, scope, py.__name__)


def rolling_parameter_enclosure(params: Params, values: dict, trig=IntervalMath) -> tuple:
    """The rolling plant's parameter vector (:data:`~edubal_drake.rolling.PARAMETER_NAMES`)
    with the entries that depend on the box's keys as Intervals (``values``: key -> Interval).

    The entries are the URDF's (:func:`~edubal_drake.plant.render_urdf`) as Drake reads
    them: the body's unit inertia about its origin, ``I_cm / m + |c|^2 E - c c^T``, the
    wheels' cylinder, the motor joint's back-EMF damping ``2 (J_wheel + N^2 J_rotor) / tau``.
    Tests compare them with :func:`~edubal_drake.rolling.rolling_parameters`.
    ``values`` may hold floats or arrays instead (with ``trig=math``); returns
    (parameter vector, torque per volt of one motor).
    """
    from ...params import ROLL_TO_PITCH_INERTIA, YAW_TO_PITCH_INERTIA
    from ...rolling import PARAMETER_NAMES, rolling_parameters

    nominal = rolling_parameters(params)
    p = [float(v) for v in nominal]
    index = {n: i for i, n in enumerate(PARAMETER_NAMES)}
    rp, mp = params.robot, params.motor

    def get(key):
        return values[key] if key in values else float(getattr(rp, key.split(".")[1]))

    m, l, r, g = get("robot.m"), get("robot.l"), get("robot.r"), get("robot.g")
    a = rp.equilibrium_tilt
    sa, ca = trig.sin(a), trig.cos(a)
    c = (-(l * sa), 0.0, l * ca)
    # Unit inertia about the centre of mass: I / m (l^2 when the pitch inertia is m l^2).
    gyy = l**2 if rp.Iyy is None else rp.Iyy / m
    gxx = ROLL_TO_PITCH_INERTIA * gyy if rp.Ixx is None else rp.Ixx / m
    gzz = YAW_TO_PITCH_INERTIA * gyy if rp.Izz is None else rp.Izz / m
    cx, cz = c[0], c[2]
    body = {"mass": m, "com_x": cx, "com_z": cz,
            "Gxx": gxx + cz * cz, "Gyy": gyy + (cx * cx + cz * cz),
            "Gzz": gzz + cx * cx, "Gxz": -(cx * cz)}
    for k, v in body.items():
        p[index[f"body_{k}"]] = v
    w = rp.wheel_width
    radial = (3 * r**2 + w * w) / 12.0
    for k, v in {"Gxx": radial, "Gyy": r**2 / 2.0, "Gzz": radial}.items():
        p[index[f"wheels_{k}"]] = v
    wheel_inertia = rp.wheel_mass * r**2 / 2.0
    J = wheel_inertia + mp.gear_ratio**2 * mp.rotor_inertia
    p[index["damping_phi"]] = 2 * (J / mp.tau)
    p[index["r"]] = r
    p[index["g"]] = g
    return p, J * mp.gain / mp.tau   # torque per volt k / R = J / (k tau), k = 1 / gain


class AsRunFamily:
    """The firmware as built (``as_run``) on the rolling plant of every point of a box.

    Parameters
    ----------
    params : Params
        The nominal robot (the firmware's design point).
    uncertain : list of Uncertain
        The box (keys of :data:`~edubal_drake.analysis.robust.sampled.AS_RUN_KEYS`).
    as_run : AsRunModel
        The lifted as-run model (:func:`~edubal_drake.analysis.models.as_run.as_run_model`).
    """

    discrete = True

    def __init__(self, params: Params, uncertain, as_run):
        from .sampled import AS_RUN_KEYS

        self.params, self.model = params, as_run
        self.keys, self.centre, self.half_width = _box(uncertain, AS_RUN_KEYS, "as-run")
        self.period = as_run.frame_period
        self.max_scale = _max_scale(self.keys, self.centre, self.half_width)
        names = ("acceleration", "acceleration_jacobian", "specific_force_jacobian",
                 "gyro_jacobian")
        self._kernels = {n: _interval_kernel(n) for n in names}
        self._float_kernels = {n: _interval_kernel(n, math) for n in names}
        self._chain = _probe_chain(as_run.controller)

    def _continuous(self, values: dict, exact: bool = False) -> dict:
        """The continuous plant data as scalars (Interval or IntervalDual; with ``exact``
        False, floats or arrays of the float values) of the box values."""
        p, tpv = rolling_parameter_enclosure(self.params, values, math if exact else IntervalMath)
        s0 = np.array([0.0, self.params.robot.equilibrium_tilt, 0.0, 0.0])
        k = self._float_kernels if exact else self._kernels

        def run(name, *args, size):
            out = np.empty(size, dtype=object)
            k[name](*args, out)
            return list(out)

        Ja = run("acceleration_jacobian", s0, np.zeros(6), p, size=20)   # (2, 10) row-major
        a0 = run("acceleration", s0, np.zeros(6), p, size=2)
        Jf = run("specific_force_jacobian", s0, a0, p, size=18)          # (3, 6)
        Jg = run("gyro_jacobian", s0, p, size=12)                        # (3, 4)
        two_tpv = 2 * tpv
        A = [[0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0], Ja[0:4], Ja[10:14]]
        B = [0.0, 0.0, Ja[4] * two_tpv, Ja[14] * two_tpv]
        # Specific force: J = Jf[:, 4:6] Ja + Jf[:, :4] (chain rule through the acceleration).
        accel_C = [[Jf[6 * i + j] + (Jf[6 * i + 4] * Ja[j] + Jf[6 * i + 5] * Ja[10 + j])
                    for j in range(4)] for i in range(3)]
        accel_D = [[(Jf[6 * i + 4] * Ja[4] + Jf[6 * i + 5] * Ja[14]) * two_tpv] for i in range(3)]
        gyro_C = [[Jg[4 * i + j] for j in range(4)] for i in range(3)]
        return {"A": A, "B": [[b] for b in B], "accel_C": accel_C, "accel_D": accel_D,
                "gyro_C": gyro_C}

    def plant_data(self, lo: np.ndarray, hi: np.ndarray) -> dict:
        """Interval plant data of N boxes: Phi, Gamma (per volt, both motors), gyro_C,
        accel_C, accel_D (per volt, both motors).

        Every entry of the continuous data is enclosed in the mean-value form
        (:func:`~.interval.centred_form`: the generated equations at the box centre plus
        their interval derivatives over the box times the offsets), intersected with its
        plain interval evaluation; the plant is then sampled by the interval ``expm``.
        """
        lo, hi = np.atleast_2d(lo), np.atleast_2d(hi)
        N = len(lo)
        c = 0.5 * (lo + hi)
        centre = self._continuous({k: Interval(c[:, i]) for i, k in enumerate(self.keys)})
        duals = dual_variables(lo, hi)
        box = self._continuous(dict(zip(self.keys, duals)))
        data = {name: _matrix([[centred_form(fc, fb, lo, hi) for fc, fb in zip(rc, rb)]
                               for rc, rb in zip(centre[name], box[name])], N)
                for name in centre}
        M = block([[data["A"], data["B"]], [np.zeros((N, 1, 5))]]).scale(self.model.fast_period)
        E = expm(M)
        return {"Phi": E[:, :4, :4], "Gamma": E[:, :4, 4:], "gyro_C": data["gyro_C"],
                "accel_C": data["accel_C"], "accel_D": data["accel_D"]}

    def enclosure(self, lo: np.ndarray, hi: np.ndarray) -> IntervalMatrix:
        return _lifted_frame(self.model, self._chain, self.plant_data(lo, hi))

    def centred(self, lo: np.ndarray, hi: np.ndarray):
        """(F at each box centre, enclosures of dF/dp_i over each box): Interval matrices
        (N, s, s) and (K, N, s, s), for the mean-value form of the frame map."""
        lo, hi = np.atleast_2d(lo), np.atleast_2d(hi)
        N, K = len(lo), len(self.keys)
        c = 0.5 * (lo + hi)
        h = self.model.fast_period
        point = self._continuous({k: Interval(c[:, i]) for i, k in enumerate(self.keys)})
        data = {name: _matrix(rows, N) for name, rows in point.items()}
        M = block([[data["A"], data["B"]], [np.zeros((N, 1, 5))]]).scale(h)
        E = expm(M)
        plant = {"Phi": E[:, :4, :4], "Gamma": E[:, :4, 4:], **{k: data[k] for k in
                                                                 ("gyro_C", "accel_C", "accel_D")}}
        Fc = _lifted_frame(self.model, self._chain, plant)
        box = self._continuous(dict(zip(self.keys, dual_variables(lo, hi))))
        dual = {name: _dual_matrix(rows, N, K) for name, rows in box.items()}
        A, B = dual["A"], dual["B"]
        M = block([[A.value, B.value], [np.zeros((N, 1, 5))]]).scale(h)
        dM = block([[A.grad, B.grad], [np.zeros((K, N, 1, 5))]]).scale(h)
        E, dE = expm(M), expm_derivatives(M, dM)
        plant = {"Phi": DualIntervalMatrix(E[:, :4, :4], dE[..., :4, :4]),
                 "Gamma": DualIntervalMatrix(E[:, :4, 4:], dE[..., :4, 4:]),
                 **{k: dual[k] for k in ("gyro_C", "accel_C", "accel_D")}}
        F = _lifted_frame(self.model, self._chain, plant)
        return Fc, F.grad

    def matrices(self, points: np.ndarray) -> np.ndarray:
        """The frame maps at the points, in floating point (vectorized over the points)."""
        from scipy.linalg import expm as float_expm

        points = np.atleast_2d(points)
        N = len(points)
        data = self._continuous({k: points[:, i] for i, k in enumerate(self.keys)}, exact=True)
        mats = {name: np.stack([np.stack([np.broadcast_to(np.asarray(e, float), (N,)) for e in row],
                                         -1) for row in rows], -2) for name, rows in data.items()}
        M = np.zeros((N, 5, 5))
        M[:, :4, :4], M[:, :4, 4:] = mats["A"], mats["B"]
        E = float_expm(M * self.model.fast_period)
        plant = {"Phi": E[:, :4, :4], "Gamma": E[:, :4, 4:], "gyro_C": mats["gyro_C"],
                 "accel_C": mats["accel_C"], "accel_D": mats["accel_D"]}
        return _lifted_frame(self.model, self._chain,
                             {k: IntervalMatrix(v) for k, v in plant.items()}).mid


def _dual_matrix(rows, N: int, K: int) -> DualIntervalMatrix:
    """A DualIntervalMatrix (N, r, c) from rows of IntervalDuals (or constants)."""
    def grad(e, i):
        if isinstance(e, IntervalDual):
            return Interval(e.grad.lo[i], e.grad.hi[i])
        return 0.0

    value = _matrix([[e.value if isinstance(e, IntervalDual) else e for e in row] for row in rows], N)
    grads = [_matrix([[grad(e, i) for e in row] for row in rows], N) for i in range(K)]
    return DualIntervalMatrix(value, IntervalMatrix(np.stack([g.mid for g in grads]),
                                                    np.stack([g.rad for g in grads])))


def _matrix(rows, N: int) -> IntervalMatrix:
    """An interval matrix (N, r, c) from rows of Intervals (each of shape (N,) or scalar)."""
    rows = [[Interval.of(e) for e in row] for row in rows]
    lo = np.stack([np.stack([np.broadcast_to(e.lo, (N,)) for e in row], -1) for row in rows], -2)
    hi = np.stack([np.stack([np.broadcast_to(e.hi, (N,)) for e in row], -1) for row in rows], -2)
    return IntervalMatrix.from_interval(Interval(lo, hi))


def _probe_chain(chain):
    """The controller chain's step x+ = X x + W wheel + T tilt and output u = S x (exact
    compositions of its blocks' matrices, evaluated in floating point)."""
    n = chain.size
    X = np.column_stack([chain.step(e, np.zeros(6), np.zeros(2)) for e in np.eye(n)])
    W = np.column_stack([chain.step(np.zeros(n), e, np.zeros(2)) for e in np.eye(6)])
    T = np.column_stack([chain.step(np.zeros(n), np.zeros(6), e) for e in np.eye(2)])
    S = np.column_stack([chain.out("wheel_speed_ref", e) for e in np.eye(n)])
    return X, W, T, S


def _lifted_frame(model, chain, plant: dict) -> IntervalMatrix:
    """The as-run frame map F (N, S, S) from interval plant data: the composition of the
    frame's fast samples (:meth:`~edubal_drake.analysis.models.as_run.AsRunModel.frame`)."""
    sizes = model._sizes()
    S = int(sum(sizes))
    offsets = np.cumsum([0] + sizes)
    I = np.eye(S)
    # Selections as (point) interval matrices: every product with the firmware's constant
    # matrices below is then rounded outwards too.
    sel = [IntervalMatrix(I[offsets[i]:offsets[i + 1]]) for i in range(len(sizes))]
    xp, dl, zo, zt, zc, zp, vp = sel
    o, t, p = model.odometry, model.tilt, model.pi
    Xc, Wc, Tc, Sc = chain

    def sample(first: bool) -> IntervalMatrix:
        enc = stack_rows([xp[0:1], xp[0:1]])
        gyro = plant["gyro_C"] @ xp
        zo_n = o.A @ zo + o.B["wheel_angle"] @ enc
        wheel = o.S["wheel"] @ zo_n
        zt_n = (t.B["imu_gyro"] @ gyro) + (t.A @ zt + t.B["imu_accel"] @ dl)
        tilt = t.S["tilt"] @ zt_n
        if first:
            zc_n = (Tc @ tilt) + (Xc @ zc + Wc @ wheel)
        else:
            zc_n = zc
        u = Sc @ zc_n
        speed = (wheel[..., 3:4, :] + wheel[..., 4:5, :]).scale(0.5)
        zp_n = (p.B["wheel_speed_ref"] @ u) + (p.A @ zp + p.B["wheel_speed"] @ speed)
        v = p.S["motor_voltage"] @ zp_n
        f = (plant["accel_C"] @ xp) + (plant["accel_D"] @ vp)
        beta = model.beta
        dl_n = f.scale(1 - beta) + dl.scale(beta)
        xp_n = (plant["Phi"] @ xp) + (plant["Gamma"] @ v)
        return stack_rows([xp_n, dl_n, zo_n, zt_n, zc_n, zp_n, v])

    F = sample(True)
    if model.samples_per_frame > 1:
        later = sample(False)
        for _ in range(model.samples_per_frame - 1):
            F = later @ F
    return F
