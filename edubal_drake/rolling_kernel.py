"""The rolling plant as compiled functions of (state, inputs, parameters), for fast simulation.

The equations are those of :func:`edubal_drake.plant.make_rolling_dynamics`,
derived from the same symbolic ``MultibodyPlant`` (``rolling`` URDF variant),
but with every number that differs between robots kept as a *symbol*: each
body's mass, centre of mass and unit inertia, the actuator's rotor inertia and
gear ratio, the joint damping, the wheel radius, gravity and the IMU position.
:func:`generate_source` prints those expressions as plain Python functions;
the module ``edubal_drake.systems._rolling_equations`` is that output, compiled by
numba once for every robot (a test regenerates it and compares).
:func:`rolling_parameters` reads the symbols' values for one robot from its
own numeric plant, so the URDF stays the one description of the robot.

Regenerate after a change of the rolling variant's structure with::

    python -m edubal_drake.rolling_kernel > edubal_drake/systems/_rolling_equations.py
"""

from __future__ import annotations

import functools

import numpy as np

from .params import Params

__all__ = ["PARAMETER_NAMES", "rolling_parameters", "parametric_expressions", "generate_source",
           "kernels"]

_BODIES = ("body", "wheels", "axle")
_PER_BODY = ("mass", "com_x", "com_y", "com_z", "Gxx", "Gyy", "Gzz", "Gxy", "Gxz", "Gyz")
_JOINTS = ("x", "psi", "phi")
#: Names of the entries of the parameter vector (see :func:`rolling_parameters`).
PARAMETER_NAMES = (
    *[f"{b}_{k}" for b in _BODIES for k in _PER_BODY],
    "rotor_inertia", "gear_ratio", *[f"damping_{j}" for j in _JOINTS], "r", "g",
    "imu_x", "imu_y", "imu_z",
)


def rolling_parameters(params: Params, plant=None) -> np.ndarray:
    """The parameter vector (:data:`PARAMETER_NAMES`) of ``params``' rolling plant (``plant``:
    that plant when the caller has built it already)."""
    from .plant import _rolling_plant

    plant = plant or _rolling_plant(params)
    values = []
    for name in _BODIES:
        M = plant.GetBodyByName(name).default_spatial_inertia()
        G = M.get_unit_inertia()
        values += [M.get_mass(), *M.get_com(), *G.get_moments(), *G.get_products()]
    actuator = plant.GetJointActuatorByName("motors")
    values += [actuator.default_rotor_inertia(), actuator.default_gear_ratio()]
    values += [plant.GetJointByName(j).default_damping() for j in _JOINTS]
    values += [params.robot.r, params.robot.g, *params.sensors.imu_position]
    return np.array(values, dtype=float)


@functools.cache
def parametric_expressions():
    """(state, inputs, acceleration vars, parameter vars, xidd, specific force, outputs): the
    rolling equations with the parameters of :data:`PARAMETER_NAMES` as symbols (one
    derivation per process; the same for every robot)."""
    from pydrake.multibody.tree import SpatialInertia_, UnitInertia_
    from pydrake.symbolic import Expression, MakeVectorVariable

    from .plant import _derive_rolling, _rolling_map, _rolling_plant, _unit_gravity

    p = MakeVectorVariable(len(PARAMETER_NAMES), "p")
    sym = dict(zip(PARAMETER_NAMES, p))
    plant = _unit_gravity(_rolling_plant(Params())).ToSymbolic()
    context = plant.CreateDefaultContext()
    for name in _BODIES:
        v = [Expression(sym[f"{name}_{k}"]) for k in _PER_BODY]
        inertia = SpatialInertia_[Expression](v[0], np.array(v[1:4]), UnitInertia_[Expression](*v[4:]))
        plant.GetBodyByName(name).SetSpatialInertiaInBodyFrame(context, inertia)
    actuator = plant.GetJointActuatorByName("motors")
    actuator.SetRotorInertia(context, Expression(sym["rotor_inertia"]))
    actuator.SetGearRatio(context, Expression(sym["gear_ratio"]))
    T, idx = _rolling_map(plant, Expression(sym["r"]))
    damping = np.zeros(plant.num_velocities(), dtype=object)
    for j in _JOINTS:
        damping[plant.GetJointByName(j).velocity_start()] = Expression(sym[f"damping_{j}"])
    imu = np.array([Expression(sym[k]) for k in ("imu_x", "imu_y", "imu_z")])
    with np.errstate(all="ignore"):
        state, u, a, xidd, accel, outputs = _derive_rolling(plant, context, T, idx, damping,
                                                            Expression(sym["g"]), imu)
    return state, u, a, p, xidd, accel, outputs


_BINARY = {"truediv": "/", "pow": "**"}
_FUNCTIONS = {"sin": "math.sin", "cos": "math.cos", "tan": "math.tan", "asin": "math.asin",
              "acos": "math.acos", "atan": "math.atan", "atan2": "math.atan2", "exp": "math.exp",
              "log": "math.log", "sqrt": "math.sqrt", "abs": "abs", "sinh": "math.sinh",
              "cosh": "math.cosh", "tanh": "math.tanh"}


class _Printer:
    """Python source of Drake expressions, every repeated compound subexpression computed once.

    ``names`` maps variable ids to source text (``s[0]``); :meth:`line` returns the text of an
    expression and appends the assignments of its new temporaries to :attr:`lines`.
    """

    def __init__(self, names: dict):
        self.names = names
        self.lines: list[str] = []
        self._temps: dict[str, str] = {}

    def _temp(self, text: str) -> str:
        if text not in self._temps:
            self._temps[text] = f"t{len(self._temps)}"
            self.lines.append(f"    {self._temps[text]} = {text}")
        return self._temps[text]

    def line(self, expression) -> str:
        from pydrake.symbolic import Expression, ExpressionKind, Variable

        if isinstance(expression, Variable):
            return self.names[expression.get_id()]
        e = expression if isinstance(expression, Expression) else Expression(float(expression))
        kind = e.get_kind()
        if kind == ExpressionKind.Constant:
            return repr(float(e.Evaluate()))
        function, args = e.Unapply()
        if kind == ExpressionKind.Var:
            return self.names[args[0].get_id()]
        if kind in (ExpressionKind.Add, ExpressionKind.Mul):
            op = " + " if kind == ExpressionKind.Add else " * "
            terms = [self.line(a) for a in args[1:]]
            constant = float(args[0])
            if constant != (0.0 if kind == ExpressionKind.Add else 1.0):
                terms.insert(0, repr(constant))
            return self._temp(op.join(terms))
        name = function.__name__
        if name in _BINARY:
            return self._temp(f"{self.line(args[0])} {_BINARY[name]} {self.line(args[1])}")
        if name in _FUNCTIONS:
            return self._temp(f"{_FUNCTIONS[name]}({', '.join(self.line(a) for a in args)})")
        raise ValueError(f"rolling kernel: cannot print the symbolic function {name!r}")


def _function(name: str, doc: str, arguments: list, expressions) -> str:
    """Source of ``def name(*arguments, out) -> out`` filling ``out`` with ``expressions``."""
    names = {}
    for arg, variables in arguments:
        for k, v in enumerate(variables):
            names[v.get_id()] = f"{arg}[{k}]"
    printer = _Printer(names)
    results = [printer.line(e) for e in expressions]
    lines = ["@njit(cache=True)", f"def {name}({', '.join(a for a, _ in arguments)}, out):",
             f'    """{doc}"""', *printer.lines]
    lines += [f"    out[{k}] = {text}" for k, text in enumerate(results)]
    lines.append("    return out")
    return "\n".join(lines)


def generate_source() -> str:
    """The source of ``edubal_drake.systems._rolling_equations`` (see the module docstring)."""
    from pydrake.symbolic import Jacobian

    state, u, a, p, xidd, accel, outputs = parametric_expressions()
    header = ('"""Generated by ``python -m edubal_drake.rolling_kernel``: do not edit.\n\n'
              "The rolling plant's equations (:mod:`edubal_drake.rolling_kernel`) as numba\n"
              "functions: s = (phi, theta, phi_dot, theta_dot), u = ROLLING_INPUTS,\n"
              'p = PARAMETER_NAMES.\n"""\n\n'
              "import math\n\nfrom numba import njit\n\n\n")
    parts = [
        _function("acceleration", "(phi_ddot, theta_ddot) of state s, inputs u, parameters p.",
                  [("s", state), ("u", u), ("p", p)], list(xidd)),
        _function("specific_force", "Specific force at the IMU in its frame [m/s^2] from s and "
                  "the acceleration a.", [("s", state), ("a", a), ("p", p)], list(accel)),
        _function("rates_and_positions", "Gyro (3) [rad/s], axle x [m], x_dot [m/s] of state s.",
                  [("s", state), ("p", p)], list(outputs[4:9])),
        _function("acceleration_jacobian", "d(phi_ddot, theta_ddot)/d(s, u), row-major (2 x 10).",
                  [("s", state), ("u", u), ("p", p)],
                  list(Jacobian(np.asarray(xidd), np.concatenate([state, u])).ravel())),
        _function("specific_force_jacobian", "d(specific force)/d(s, a), row-major (3 x 6).",
                  [("s", state), ("a", a), ("p", p)],
                  list(Jacobian(np.asarray(accel), np.concatenate([state, a])).ravel())),
        _function("gyro_jacobian", "d(gyro)/d(s), row-major (3 x 4).", [("s", state), ("p", p)],
                  list(Jacobian(np.asarray(outputs[4:7]), state).ravel())),
    ]
    return header + "\n\n\n".join(parts) + "\n"


def kernels():
    """The compiled functions (``acceleration``, ``specific_force``, ``rates_and_positions``)."""
    from .systems import _rolling_equations

    return _rolling_equations


if __name__ == "__main__":  # pragma: no cover - the generator's command line
    print(generate_source(), end="")
