"""The paper's nonlinear model (Eqs. 3-4 with the first-order servo, Eq. 6) in closed form.

Adding Eqs. 3 and 4 eliminates the motor torque; with p = r (phi + theta)
and the servo phi_dd = (K u - phi_d) / t_EM:

    theta_dd = [g l m sin(theta) + r l m theta_d^2 sin(theta) - r m (l cos(theta) + r) phi_dd]
               / [m (2 l^2 + 2 r l cos(theta) + r^2)]

State x = (phi, phi_d, theta, theta_d) with theta from the upright
equilibrium, input u = phi_d_ref. Works on floats, numpy arrays (batched
along the last axis) and ``pydrake.symbolic`` expressions, so the same
formula feeds simulation, batched sweeps and sums-of-squares programs.
"""

from __future__ import annotations

import numpy as np

from ...params import Params

__all__ = ["paper_dynamics", "paper_dynamics_rational", "paper_symbolic_system"]


def paper_dynamics_rational(params: Params, x, u, s, c):
    """The model with sin(theta) = s and cos(theta) = c given: (x_dot with theta_dd * D, D).

    Returns ``([phi_d, phi_dd, theta_d, N], D)`` with theta_dd = N / D and
    D = m (2 l^2 + 2 r l c + r^2) > 0 for |c| <= 1: polynomial in (x, u, s, c),
    the form the sums-of-squares programs need.
    """
    rp, sp = params.robot, params.servo
    m, r, l, g = rp.m, rp.r, rp.l, rp.g
    phi_d, theta_d = x[1], x[3]
    phi_dd = (sp.K * u - phi_d) / sp.t_em
    N = g * l * m * s + r * l * m * theta_d**2 * s - r * m * (l * c + r) * phi_dd
    D = m * (2 * l**2 + 2 * r * l * c + r**2)
    return [phi_d, phi_dd, theta_d, N], D


def paper_dynamics(params: Params, x, u, sin=np.sin, cos=np.cos):
    """x_dot of the paper's nonlinear model; ``sin``/``cos`` select the scalar type's functions."""
    f, D = paper_dynamics_rational(params, x, u, sin(x[2]), cos(x[2]))
    return [f[0], f[1], f[2], f[3] / D]


def paper_symbolic_system(params: Params):
    """The model as a Drake ``SymbolicVectorSystem`` (evaluated in C++), output = state."""
    from pydrake.symbolic import Variable, cos, sin
    from pydrake.systems.primitives import SymbolicVectorSystem

    x = [Variable(n) for n in ("phi", "phi_d", "theta", "theta_d")]
    u = Variable("u")
    f = paper_dynamics(params, x, u, sin=sin, cos=cos)
    return SymbolicVectorSystem(state=x, input=[u], dynamics=f, output=x)
