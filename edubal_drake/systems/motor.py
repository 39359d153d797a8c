"""DC gearmotors with voltage limit and gearbox backlash (one system for both wheels).

Electrical model (armature inductance neglected, all quantities referred to
the wheel side of the 30:1 gearbox):

    T = k (U - k w_m) / R = (k / R) U - b w_m,   i = (U - k w_m) / R,

with back-EMF/torque constant ``k = 1 / gain`` [V s/rad], resistance
``R = k^2 tau / J`` [ohm] and back-EMF damping ``b = k^2 / R = J / tau``
[N m s/rad], where ``gain`` and ``tau`` are the identified
``G_EM = gain / (tau s + 1)`` (paper Eq. 5) and ``J`` is the wheel inertia plus
the reflected rotor inertia N^2 J_rotor. A wheel spinning freely then responds
to voltage exactly as G_EM (tested by simulation against the closed form).

The back-EMF is physics, continuous in time: it is not computed here from a
sampled speed but lives in the plant as the joint damping ``b`` of each wheel
joint (:func:`edubal_drake.plant.render_urdf`), inside the continuous rolling
dynamics or, for the discrete contact plant, integrated implicitly by SAP.
This system supplies the voltage-driven part ``(k / R) U`` of the torque, a
direct feedthrough of the held voltage, so the torque the plant integrates
over a step is the one of the voltage applied during that step, whatever the
plant's time step.

Backlash: a gap of total width ``b_gap`` between the gearbox output and the
wheel. The gap position ``g`` (output side minus wheel angle, in
[-b_gap/2, b_gap/2]) is state. While engaged on one side and pushing, the
motor and wheel move together and the full torque is transmitted. When the
motor torque reverses, the gearbox output leaves the flank: no torque
reaches the wheel and the rotor moves freely (inertia N^2 J_rotor, back-EMF
damping) until it reaches the other flank, where it re-engages
inelastically. During the free phase the torque output is ``+b w_wheel``,
which cancels the plant's joint damping (the wheel feels no back-EMF while
disengaged; this cancellation uses the speed at the start of the step). The
encoders sit on the motor shaft, so they measure ``phi + g``.

The plant keeps the reflected rotor inertia on the wheel joint even during
the free phase; that approximation is documented in docs/modeling.md.
"""

from __future__ import annotations

import numpy as np
from numba import njit
from pydrake.systems.framework import BasicVector, LeafSystem

from ..params import MotorParams

__all__ = ["MotorConstants", "motor_constants", "Gearmotors", "gearmotor_constants",
           "gear_update", "gear_torque", "gear_current"]

# Layout of the constants vector of the gear kernels (gearmotor_constants).
_K, _R, _HALF_GAP, _J_FREE, _H, _SUBSTEPS, _LIMIT = range(7)


class MotorConstants:
    """Electrical constants derived from the identified motor model.

    Attributes
    ----------
    k : float
        Torque and back-EMF constant at the wheel [N m/A = V s/rad].
    R : float
        Armature resistance [ohm].
    J : float
        Inertia used for the identification (wheel + reflected rotor) [kg m^2].
    """

    def __init__(self, k: float, R: float, J: float):
        self.k, self.R, self.J = k, R, J

    @property
    def damping(self) -> float:
        """Back-EMF damping b = k^2 / R at the wheel [N m s/rad]."""
        return self.k * self.k / self.R

    def torque(self, voltage, speed):
        """Motor torque at the wheel for armature ``voltage`` [V] and rotor ``speed`` [rad/s]."""
        return self.k * (voltage - self.k * speed) / self.R

    def current(self, voltage, speed):
        """Armature current [A]."""
        return (voltage - self.k * speed) / self.R


def motor_constants(motor: MotorParams, wheel_inertia: float) -> MotorConstants:
    """Derive k, R from gain, tau and the wheel-side inertia ``wheel_inertia + N^2 J_rotor``."""
    k = 1.0 / motor.gain
    J = wheel_inertia + motor.reflected_inertia
    return MotorConstants(k=k, R=k * k * motor.tau / J, J=J)


def gearmotor_constants(motor: MotorParams, wheel_inertia: float, period: float,
                        substeps: int = 10) -> np.ndarray:
    """The constants vector of the gear kernels: k, R, half gap, free rotor inertia, substep,
    substeps, voltage limit."""
    c = motor_constants(motor, wheel_inertia)
    return np.array([c.k, c.R, 0.5 * motor.backlash, max(motor.reflected_inertia, 1e-12),
                     period / substeps, float(substeps), motor.voltage_limit])


@njit(cache=True)
def _engaged(g, U, w_wheel, c):
    hg = c[_HALF_GAP]
    T_em = c[_K] * (U - c[_K] * w_wheel) / c[_R]
    return hg == 0.0 or (g >= hg and T_em >= 0.0) or (g <= -hg and T_em <= 0.0)


@njit(cache=True)
def gear_update(x, U, w_wheel, c):
    """The gear state after one period: ``x`` = (g [2], w_m [2], wheel speed [2]), ``U`` the
    saturated voltages [V], ``w_wheel`` the wheel speeds [rad/s], ``c`` the constants."""
    new = x.copy()
    k, R, hg, J, h = c[_K], c[_R], c[_HALF_GAP], c[_J_FREE], c[_H]
    for j in range(2):
        g, w = x[j], x[2 + j]
        if _engaged(g, U[j], w_wheel[j], c):
            # Motor and wheel move together.
            new[j] = (hg if g >= hg else -hg) if hg != 0.0 else 0.0
            new[2 + j] = w_wheel[j]
            continue
        # Free flight across the gap (rotor inertia, back-EMF damping), semi-implicit.
        if g >= hg or g <= -hg:
            w = w_wheel[j]  # leaving the flank at the wheel's speed
        for _ in range(int(c[_SUBSTEPS])):
            w = (w + h * k * U[j] / (R * J)) / (1.0 + h * k * k / (R * J))
            g += h * (w - w_wheel[j])
            if g >= hg or g <= -hg:
                g = min(max(g, -hg), hg)
                w = w_wheel[j]  # inelastic re-engagement
                break
        new[j] = g
        new[2 + j] = w
    new[4] = w_wheel[0]
    new[5] = w_wheel[1]
    return new


@njit(cache=True)
def gear_torque(x, U, c, out):
    """Voltage-driven wheel torques [N m] into ``out`` (2) for gear state ``x``, voltages ``U``."""
    for j in range(2):
        if _engaged(x[j], U[j], x[4 + j], c):
            out[j] = c[_K] * U[j] / c[_R]
        else:
            out[j] = c[_K] * c[_K] / c[_R] * x[4 + j]
    return out


@njit(cache=True)
def gear_current(x, U, w_wheel, c, out):
    """Armature currents [A] into ``out`` (2)."""
    for j in range(2):
        rotor = w_wheel[j] if _engaged(x[j], U[j], w_wheel[j], c) else x[2 + j]
        out[j] = (U[j] - c[_K] * rotor) / c[_R]
    return out


class Gearmotors(LeafSystem):
    """Both wheel motors with voltage saturation and backlash.

    The back-EMF damping ``b`` must be in the plant (joint damping of the
    wheel joints, see the module docstring); the gap and the free rotor are
    updated at ``period``.

    Input ports
    -----------
    motor_voltage : 2
        Commanded armature voltages (left, right) [V]; saturated at
        +-``voltage_limit``.
    wheel_speed : 2
        Wheel speeds relative to the body (left, right) [rad/s].

    Output ports
    ------------
    wheel_torque : 2
        Voltage-driven torque on each wheel joint [N m]: ``(k / R) U`` while
        engaged, ``+b w_wheel`` while the gap is open (cancelling the plant's
        damping; ``w_wheel`` of the last update, as the engagement test).
    motor_current : 2
        Armature currents [A].
    gearbox_output_angle_offset : 2
        Gap position g = (gearbox output angle) - (wheel angle) [rad].

    State (discrete, per wheel): gap position g [rad], rotor speed w_m at
    the output [rad/s] (meaningful while the gap is open), and the wheel speed
    of the last update [rad/s].
    """

    def __init__(self, motor: MotorParams, wheel_inertia: float, period: float,
                 substeps: int = 10):
        super().__init__()
        self._c = gearmotor_constants(motor, wheel_inertia, period, substeps)
        self._limit = motor.voltage_limit
        self._half_gap = 0.5 * motor.backlash
        self._voltage = self.DeclareVectorInputPort("motor_voltage", 2)
        self._speed = self.DeclareVectorInputPort("wheel_speed", 2)
        # State: [g_L, g_R, w_L, w_R, wheel speed L, R]; start engaged on the + flank.
        x0 = np.zeros(6)
        x0[:2] = self._half_gap
        self._state = self.DeclareDiscreteState(BasicVector(x0))
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)
        # The torque depends on the held voltage and the gap state only (the engagement test and
        # the free-phase cancellation use the wheel speed of the last update), so an integrator
        # evaluates it once per step, not at every stage.
        self.DeclareVectorOutputPort("wheel_torque", 2, self._calc_torque,
                                     prerequisites_of_calc={self.xd_ticket(),
                                                            self._voltage.ticket()})
        self.DeclareVectorOutputPort("motor_current", 2, self._calc_current)
        self.DeclareVectorOutputPort("gearbox_output_angle_offset", 2, self._calc_gap,
                                     prerequisites_of_calc={self.xd_ticket()})

    def _inputs(self, context):
        U = np.clip(self._voltage.Eval(context), -self._limit, self._limit)
        return U, self._speed.Eval(context), context.get_discrete_state(self._state).get_value()

    def _update(self, context, state):
        U, w_wheel, x = self._inputs(context)
        state.get_mutable_vector(self._state).SetFromVector(gear_update(x, U, w_wheel, self._c))

    def _calc_torque(self, context, output):
        U = np.clip(self._voltage.Eval(context), -self._limit, self._limit)
        x = context.get_discrete_state(self._state).get_value()
        output.SetFromVector(gear_torque(x, U, self._c, np.zeros(2)))

    def _calc_current(self, context, output):
        U, w_wheel, x = self._inputs(context)
        output.SetFromVector(gear_current(x, U, w_wheel, self._c, np.zeros(2)))

    def _calc_gap(self, context, output):
        output.SetFromVector(context.get_discrete_state(self._state).get_value()[0:2])
