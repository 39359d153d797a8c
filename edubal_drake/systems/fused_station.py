"""The rolling station in one system: plant, gearmotors, encoders, IMU and battery per tick.

:func:`edubal_drake.station.make_station` builds the rolling station from one
Drake system per physical part (the *modular* station, the reference). This
system computes the same parts, in the same order within each tick, with
compiled kernels: the rolling plant's equations generated from its
``MultibodyPlant`` (:mod:`edubal_drake.rolling`, :mod:`edubal_drake.rolling_kernel`) and the kernels of
:mod:`~edubal_drake.systems.motor`, :mod:`~edubal_drake.systems.sensors` and
:mod:`~edubal_drake.systems.battery` that the modular systems run. One Python
call per tick instead of a dozen; the station diagram around it keeps the
station's ports.

The plant is integrated as in the modular station, by Kutta's third-order
Runge-Kutta method in fixed steps of ``time_step`` with the torque and the
disturbance wrench held over the step; the back-EMF is the damping inside the
dynamics (continuous). What happens at a tick t_k, as in the modular diagram:

1. the firmware (an earlier, unrestricted update) has computed the voltage
   U_k from the sensor readings at t_k;
2. the specific force at t_k (with the torque of the previous step) enters the
   accelerometer filter, and the noise is drawn for the next IMU sample;
3. the gear (backlash) state advances with the previous voltage, the battery
   with U_k (every ``battery_every`` ticks);
4. the plant is integrated to t_{k+1} with U_k, and the sensor readings at
   t_{k+1} are stored as the outputs (state output ports: no Python on reads).

Sensor noise comes from the counter-based generator of
:class:`~edubal_drake.systems.sensors.ImuNoise` (a hash of the seed, the IMU
sample index and the channel): the modular station draws the same numbers.
"""

from __future__ import annotations

import numpy as np
from numba import njit
from pydrake.systems.framework import BasicVector, LeafSystem

from . import _rolling_equations as rolling
from .battery import battery_step, cell_voltage
from .motor import gear_current, gear_torque, gear_update
from .sensors import imu_noise, quantize

__all__ = ["FusedRollingStation", "station_layout"]

# Internal state layout.
_X, _HOLD, _GEAR, _AF, _NOISE, _BATT, _WRENCH, _TICK = 0, 4, 6, 12, 15, 21, 23, 28
_N_INTERNAL = 29
# Constants layout.
(_DT, _Q, _BETA, _ACC_STD, _GYRO_STD, _BIAS0, _BIAS1, _BIAS2, _UNUSED, _IMU_EVERY, _BATT_EVERY,
 _LIMIT) = range(12)


def station_layout(cells: int) -> dict:
    """Slices of the ``outputs`` state: the station's port values at the current tick."""
    sizes = {"wheel_angle": 2, "imu_accel": 3, "imu_gyro": 3, "battery_cell_voltage": cells,
             "true_state": 14, "state_of_charge": 1, "motor_current": 2}
    out, start = {}, 0
    for name, size in sizes.items():
        out[name] = slice(start, start + size)
        start += size
    return out


@njit(cache=True)
def _draw_noise(z, imu_index, c, seed):
    imu_noise(seed, imu_index, c[_ACC_STD], c[_GYRO_STD], z[_NOISE:_NOISE + 6])


@njit(cache=True)
def _inputs(torque, wrench, u):
    u[0] = torque
    for j in range(5):
        u[1 + j] = wrench[j]
    return u


@njit(cache=True)
def _derivative(s, u, p, xdot, a):
    rolling.acceleration(s, u, p, a)
    xdot[0], xdot[1], xdot[2], xdot[3] = s[2], s[3], a[0], a[1]
    return xdot


@njit(cache=True)
def _rk3(s, u, p, h):
    """Kutta's third-order step (Drake's RungeKutta3Integrator in fixed steps)."""
    a = np.zeros(2)
    k1 = _derivative(s, u, p, np.zeros(4), a)
    k2 = _derivative(s + 0.5 * h * k1, u, p, np.zeros(4), a)
    # Drake's coefficients, and its grouping of the sums (the increments first, then the
    # state), so that the two agree to the last bit.
    k3 = _derivative(s + ((-h) * k1 + (2.0 * h) * k2), u, p, np.zeros(4), a)
    h6 = h / 6.0
    return s + ((h6 * k1 + (4.0 * h6) * k2) + h6 * k3)


@njit(cache=True)
def station_outputs(z, out, p, gear_c, batt_c, c, cells):
    """The port values (:func:`station_layout`) of internal state ``z`` into ``out``."""
    s = z[_X:_X + 4]
    phi, theta, phi_dot, theta_dot = s[0], s[1], s[2], s[3]
    out[0] = quantize(phi + z[_GEAR], c[_Q])
    out[1] = quantize(phi + z[_GEAR + 1], c[_Q])
    out[2], out[3], out[4] = z[_AF], z[_AF + 1], z[_AF + 2]
    extra = rolling.rates_and_positions(s, p, np.zeros(5))
    out[5] = extra[0] + z[_NOISE + 3] + c[_BIAS0]
    out[6] = extra[1] + z[_NOISE + 4] + c[_BIAS1]
    out[7] = extra[2] + z[_NOISE + 5] + c[_BIAS2]
    v = cell_voltage(z[_BATT:_BATT + 2], batt_c)
    for j in range(cells):
        out[8 + j] = v
    t = 8 + cells
    # true_state (TRUE_STATE_NAMES): x y yaw theta phi_l phi_r x_dot y_dot yaw_rate theta_dot
    # phi_dot_l phi_dot_r axle_height roll.
    for j in range(14):
        out[t + j] = 0.0
    out[t + 0] = extra[3]
    out[t + 3] = theta
    out[t + 4], out[t + 5] = phi, phi
    out[t + 6] = extra[4]
    out[t + 9] = theta_dot
    out[t + 10], out[t + 11] = phi_dot, phi_dot
    out[t + 12] = p[-5]  # r (PARAMETER_NAMES: ..., r, g, imu_x, imu_y, imu_z)
    out[t + 14] = z[_BATT]
    U = np.zeros(2)
    for j in range(2):
        U[j] = min(max(z[_HOLD + j], -c[_LIMIT]), c[_LIMIT])
    w = np.array([phi_dot, phi_dot])
    current = gear_current(z[_GEAR:_GEAR + 6], U, w, gear_c, np.zeros(2))
    out[t + 15], out[t + 16] = current[0], current[1]
    return out


@njit(cache=True)
def station_tick(state, voltage, wrench, p, gear_c, batt_c, c, cells, seed):
    """Advance the station ``state`` (internal state, then the port values) in place by one
    tick with this tick's voltage command and disturbance ``wrench``."""
    z = state[:_N_INTERNAL]
    out = state[_N_INTERNAL:]
    k = int(z[_TICK])
    s = z[_X:_X + 4].copy()
    limit = c[_LIMIT]
    U_prev = np.zeros(2)
    U_now = np.zeros(2)
    for j in range(2):
        U_prev[j] = min(max(z[_HOLD + j], -limit), limit)
        U_now[j] = min(max(voltage[j], -limit), limit)
    gear = z[_GEAR:_GEAR + 6].copy()
    w = np.array([s[2], s[2]])
    # 2. The specific force at t_k: torque of the previous step and last tick's wrench.
    imu_every = int(c[_IMU_EVERY])
    if k % imu_every == 0:
        torque_prev = gear_torque(gear, U_prev, gear_c, np.zeros(2))
        u = _inputs(torque_prev[0] + torque_prev[1], z[_WRENCH:_WRENCH + 5], np.zeros(6))
        a = rolling.acceleration(s, u, p, np.zeros(2))
        f = rolling.specific_force(s, a, p, np.zeros(3))
        beta = c[_BETA]
        for j in range(3):
            z[_AF + j] = beta * z[_AF + j] + (1 - beta) * (f[j] + z[_NOISE + j])
        _draw_noise(z, k // imu_every + 1, c, seed)
    # 3. Battery with this tick's voltage and the present current; gear with the held voltage.
    if k % int(c[_BATT_EVERY]) == 0:
        current = gear_current(gear, U_prev, w, gear_c, np.zeros(2))
        batt = battery_step(z[_BATT:_BATT + 2], U_now, current, batt_c)
        z[_BATT], z[_BATT + 1] = batt[0], batt[1]
    gear = gear_update(gear, U_prev, w, gear_c)
    for j in range(6):
        z[_GEAR + j] = gear[j]
    z[_HOLD], z[_HOLD + 1] = voltage[0], voltage[1]
    for j in range(5):
        z[_WRENCH + j] = wrench[j]
    # 4. The plant over [t_k, t_k+1] with this tick's voltage.
    torque = gear_torque(gear, U_now, gear_c, np.zeros(2))
    u = _inputs(torque[0] + torque[1], wrench, np.zeros(6))
    # The step between the tick times as the simulator computes them (k dt): not exactly dt.
    s = _rk3(s, u, p, (k + 1) * c[_DT] - k * c[_DT])
    for j in range(4):
        z[_X + j] = s[j]
    z[_TICK] = k + 1
    station_outputs(z, out, p, gear_c, batt_c, c, cells)


class FusedRollingStation(LeafSystem):
    """The rolling station's physics in one discrete system (see the module docstring).

    Input ports: ``motor_voltage`` [2] (V), ``wrench`` [5] (force x, z [N], torque y [N m],
    point x, z in the body frame [m]). Output port: ``state``, the discrete state (a state
    output: no Python on reads): the plant state (phi, theta, phi_dot, theta_dot) first,
    the port values (:attr:`layout`, offsets into the state) from :attr:`outputs_start` on.
    """

    def __init__(self, plant_parameters: np.ndarray, gear_constants: np.ndarray,
                 battery_constants: np.ndarray, cells: int, time_step: float,
                 encoder_step: float, accel_filter_beta: float, noise_std: tuple[float, float],
                 gyro_bias, seed: int, imu_every: int, battery_every: int, voltage_limit: float,
                 initial_soc: float, half_gap: float):
        super().__init__()
        self._p = np.asarray(plant_parameters, dtype=float)
        self._gear_c = np.asarray(gear_constants, dtype=float)
        self._batt_c = np.asarray(battery_constants, dtype=float)
        self._cells = int(cells)
        self._c = np.array([time_step, encoder_step, accel_filter_beta, noise_std[0], noise_std[1],
                            *gyro_bias, 0.0, imu_every, battery_every, voltage_limit], dtype=float)
        self._seed = int(seed)  # an integer argument: a float would round seeds above 2^53
        self._layout = {name: slice(sl.start + _N_INTERNAL, sl.stop + _N_INTERNAL)
                        for name, sl in station_layout(cells).items()}
        size = _N_INTERNAL + sum(sl.stop - sl.start for sl in self._layout.values())
        x0 = np.zeros(size)
        x0[_GEAR:_GEAR + 2] = half_gap
        x0[_BATT] = initial_soc
        self._voltage = self.DeclareVectorInputPort("motor_voltage", 2)
        self._wrench = self.DeclareVectorInputPort("wrench", 5)
        self._state = self.DeclareDiscreteState(BasicVector(x0))
        self.DeclarePeriodicDiscreteUpdateEvent(time_step, 0.0, self._update)
        self.DeclareStateOutputPort("state", self._state)

    @property
    def layout(self) -> dict:
        """Slices of the state holding each station port's value, by port name."""
        return dict(self._layout)

    @property
    def outputs_start(self) -> int:
        """Index of the first port value in the state (the plant state is at 0..3)."""
        return _N_INTERNAL

    def set_state(self, context, phi: float, theta: float, accel_filter) -> None:
        """Put the robot at rest at (phi, theta) with the accelerometer filter at
        ``accel_filter``, and the port values of that state (``context``: this system's).

        Only the plant and the filter are placed, as on the modular station: the tick count,
        the noise sample, the gear and the battery go on (an emulator holding the robot until
        it is armed calls this every tick). Before the first tick the first noise sample is
        drawn.
        """
        x = context.get_discrete_state(self._state).get_value().copy()
        z = x[:_N_INTERNAL]
        z[_X:_X + 4] = [phi, theta, 0.0, 0.0]
        z[_AF:_AF + 3] = accel_filter
        if z[_TICK] == 0.0:
            _draw_noise(z, 0, self._c, self._seed)
        station_outputs(z, x[_N_INTERNAL:], self._p, self._gear_c, self._batt_c, self._c,
                        self._cells)
        context.SetDiscreteState(self._state, x)

    def _update(self, context, state):
        station_tick(state.get_mutable_vector(self._state).get_mutable_value(),
                     self._voltage.Eval(context), self._wrench.Eval(context), self._p,
                     self._gear_c, self._batt_c, self._c, self._cells, self._seed)
