"""The safety supervisor of the firmware (paper Sec. 4.4).

Two modes: ``OFF`` (motors off) and ``RUNNING``. Faults latch: once a fault
switches the motors off they stay off until an explicit re-arm, which clears
the fault bits.

RUNNING -> OFF, immediately:
    * angle limiter: estimated body-axis pitch outside (theta_min, theta_max);
    * sensor fault: a non-finite input;
RUNNING -> OFF, after a persistence time:
    * wheel slip / pick-up: |LPF(a_IMU - a_wheels)| > slip_threshold, with
      a_IMU the IMU specific force rotated into the world frame by the
      estimated pitch (the paper's transformation; gravity has no horizontal
      component) and a_wheels the horizontal acceleration of the IMU expected
      from rolling without slip. ``slip_model = "paper"`` uses the paper's
      a_wheels = r phi_dd; ``"full"`` adds the body rotation,
      r theta_dd + theta_dd (l_z cos theta - l_x sin theta)
      - theta_d^2 (l_x cos theta + l_z sin theta) for the IMU at (l_x, l_z),
      with theta_dd differentiated from the gyro rate (the 10 Hz filter on the
      difference takes its noise). a_wheels first passes the same first-order
      filter as the IMU's accelerometer (``accel_filter_hz``), so that like is
      compared with like. The paper's form trips during hard but recoverable
      manoeuvres (docs/modeling.md). A second channel catches slow slip,
      where the acceleration mismatch never peaks but the speed mismatch
      grows (wheels spinning up on a slippery floor): a leaky integral of the
      same difference, |v_slip| > slip_speed_threshold;
    * battery: a cell below the cut-off voltage.
OFF -> RUNNING (re-arm, clears the faults):
    * upright (|theta - theta_eq| < rearm_angle) and still (|theta_dot|,
      |phi_dot| < rearm_rate) continuously for rearm_time, unless a slip or
      battery fault is latched: a robot held still in the air after a
      pick-up looks exactly like one standing upright, so those faults need
    * the re-arm button pressed while inside the angle limits;
    and in both cases no cell below the cut-off.
While RUNNING the enable scale ramps from 0 to 1 over soft_start_time
(soft start). The battery warning (buzzer) is independent of the mode.
Fail safe: anything unexpected (NaN, missing data) means motors off.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from pydrake.systems.framework import BasicVector, LeafSystem

from ..params import SupervisorParams
from ..ports import STATUS_NAMES

__all__ = ["STATUS_NAMES", "Mode", "Fault", "SafetySupervisor", "supervisor_step",
           "enable_scale", "supervisor_status"]

#: Layout of the ``status`` port.


class Mode:
    """Supervisor modes (values of ``status[1]``)."""

    OFF = 0.0
    RUNNING = 1.0


class Fault:
    """Indices of the fault bits in the supervisor state and ``status``."""

    ANGLE, SLIP, BATTERY, SENSOR = 0, 1, 2, 3


# State layout.
(_MODE, _F0, _WARN, _RUN_T, _STILL_T, _SLIP_T, _BATT_T, _SLIP_F, _BUTTON_PREV, _RATE_PREV, _AW_F,
 _SLIP_V) = (0, 1, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14)
_N_STATE = 15


# Layout of the constants vector of the kernels (SafetySupervisor.constants).
(_C_H, _C_WARN, _C_CUT, _C_BATT_PERSIST, _C_R, _C_LX, _C_LZ, _C_FULL, _C_BETA_IMU, _C_BETA,
 _C_LEAK, _C_BUTTON, _C_LO, _C_HI, _C_SLIP, _C_SLIP_PERSIST, _C_SLIP_SPEED, _C_THETA_EQ,
 _C_REARM_ANGLE, _C_REARM_RATE, _C_REARM_TIME, _C_SOFT) = range(22)
# Plain numbers for the compiled kernels (Mode and Fault spelled out).
_OFF, _RUNNING = Mode.OFF, Mode.RUNNING
_FAULT_ANGLE, _FAULT_SLIP, _FAULT_BATTERY, _FAULT_SENSOR = (Fault.ANGLE, Fault.SLIP, Fault.BATTERY,
                                                          Fault.SENSOR)


@njit(cache=True)
def supervisor_step(x, tilt, wheel, accel, cells, buttons, c):
    """One supervisor sample: the new state from state ``x`` and the inputs (see the module
    docstring; ``c`` from :meth:`SafetySupervisor.constants`)."""
    h = c[_C_H]
    x = x.copy()
    theta, theta_dot = tilt[0], tilt[1]
    sensor_ok = True
    for v in (tilt, wheel, accel, cells, buttons):
        for value in v:
            if not np.isfinite(value):
                sensor_ok = False
    low = np.min(cells)
    # Battery warning with 50 mV hysteresis, independent of the mode.
    if low < c[_C_WARN]:
        x[_WARN] = 1.0
    elif low > c[_C_WARN] + 0.05:
        x[_WARN] = 0.0
    x[_BATT_T] = x[_BATT_T] + h if sensor_ok and low < c[_C_CUT] else 0.0
    battery_empty = x[_BATT_T] >= c[_C_BATT_PERSIST]
    # Slip monitor: world-horizontal IMU acceleration against wheel acceleration.
    if sensor_ok:
        cs, sn = math.cos(theta), math.sin(theta)
        a_imu = accel[0] * cs + accel[2] * sn
        a_wheels = c[_C_R] * wheel[2]
        if c[_C_FULL] != 0.0:
            theta_dd = (theta_dot - x[_RATE_PREV]) / h
            a_wheels += (theta_dd * (c[_C_R] + c[_C_LZ] * cs - c[_C_LX] * sn)
                         - theta_dot**2 * (c[_C_LX] * cs + c[_C_LZ] * sn))
        x[_RATE_PREV] = theta_dot
        x[_AW_F] = c[_C_BETA_IMU] * x[_AW_F] + (1 - c[_C_BETA_IMU]) * a_wheels
        x[_SLIP_F] = c[_C_BETA] * x[_SLIP_F] + (1 - c[_C_BETA]) * (a_imu - x[_AW_F])
        x[_SLIP_V] = c[_C_LEAK] * x[_SLIP_V] + h * (a_imu - x[_AW_F])
    button = sensor_ok and buttons[int(c[_C_BUTTON])] > 0.5
    pressed = button and x[_BUTTON_PREV] < 0.5
    x[_BUTTON_PREV] = 1.0 if button else 0.0
    inside = sensor_ok and c[_C_LO] < theta < c[_C_HI]

    if x[_MODE] == _RUNNING:
        x[_RUN_T] += h
        x[_SLIP_T] = x[_SLIP_T] + h if abs(x[_SLIP_F]) > c[_C_SLIP] else 0.0
        slipping = x[_SLIP_T] >= c[_C_SLIP_PERSIST] or abs(x[_SLIP_V]) > c[_C_SLIP_SPEED]
        sensor_fault = not sensor_ok
        angle_fault = sensor_ok and not inside
        slip_fault = sensor_ok and slipping
        if sensor_fault or angle_fault or slip_fault or battery_empty:
            x[_F0 + _FAULT_SENSOR] = 1.0 if sensor_fault else 0.0
            x[_F0 + _FAULT_ANGLE] = 1.0 if angle_fault else 0.0
            x[_F0 + _FAULT_SLIP] = 1.0 if slip_fault else 0.0
            x[_F0 + _FAULT_BATTERY] = 1.0 if battery_empty else 0.0
            x[_MODE], x[_RUN_T], x[_STILL_T], x[_SLIP_T] = _OFF, 0.0, 0.0, 0.0
        return x

    # OFF: wait for an explicit re-arm.
    upright = sensor_ok and abs(theta - c[_C_THETA_EQ]) < c[_C_REARM_ANGLE]
    still = sensor_ok and abs(theta_dot) < c[_C_REARM_RATE] and abs(wheel[1]) < c[_C_REARM_RATE]
    x[_STILL_T] = x[_STILL_T] + h if upright and still else 0.0
    battery_ok = sensor_ok and low >= c[_C_CUT]
    auto_ok = x[_F0 + _FAULT_SLIP] == 0.0 and x[_F0 + _FAULT_BATTERY] == 0.0
    if battery_ok and ((auto_ok and x[_STILL_T] >= c[_C_REARM_TIME]) or (pressed and inside)):
        x[_MODE], x[_RUN_T], x[_STILL_T], x[_SLIP_T], x[_SLIP_V] = _RUNNING, 0.0, 0.0, 0.0, 0.0
        x[_F0:_F0 + 4] = 0.0
    return x


@njit(cache=True)
def enable_scale(x, soft_start_time):
    """Motor enable scale of state ``x``: 0 when off, the soft-start ramp when running."""
    if x[_MODE] != _RUNNING:
        return 0.0
    if soft_start_time <= 0:
        return 1.0
    return min(1.0, x[_RUN_T] / soft_start_time)


@njit(cache=True)
def supervisor_status(x, soft_start_time, out):
    """The ``status`` vector (:data:`STATUS_NAMES`) of state ``x`` into ``out``."""
    out[0] = 1.0 if x[_MODE] == _RUNNING else 0.0
    out[1] = x[_MODE]
    out[2:6] = x[_F0:_F0 + 4]
    out[6] = x[_WARN]
    out[7] = enable_scale(x, soft_start_time)
    return out


class SafetySupervisor(LeafSystem):
    """Angle limiter, slip / pick-up monitor, battery monitor, latching re-arm, soft start.

    Input ports
    -----------
    tilt : 2
        Estimated body-axis pitch and rate [rad, rad/s].
    wheel : 6
        Odometry (phi, phi_dot, phi_ddot, ...).
    imu_accel : 3
        Specific force in the body frame [m/s^2].
    battery_cell_voltage : 3
        Cell voltages [V].
    buttons : 4
        1 while pressed.

    Output ports
    ------------
    enable : 1
        Scale in [0, 1] for the motor voltage.
    status : 8
        See :data:`STATUS_NAMES`.
    """

    def __init__(self, params: SupervisorParams, theta_eq: float, wheel_radius: float,
                 warning_cell_voltage: float, cutoff_cell_voltage: float, period: float,
                 cells: int = 3, imu_position: tuple[float, float, float] = (0.0, 0.0, 0.0),
                 accel_filter_hz: float | None = None):
        super().__init__()
        self._p = params
        self._lx, self._lz = float(imu_position[0]), float(imu_position[2])
        self._theta_eq = theta_eq
        self._r = wheel_radius
        self._warn_v = warning_cell_voltage
        self._cut_v = cutoff_cell_voltage
        self._h = period
        self._lo = math.radians(params.theta_min_deg)
        self._hi = math.radians(params.theta_max_deg)
        self._beta = math.exp(-2 * math.pi * params.slip_filter_hz * period)
        self._beta_imu = (0.0 if accel_filter_hz is None
                          else math.exp(-2 * math.pi * accel_filter_hz * period))
        self._leak = math.exp(-period / params.slip_speed_window)
        self._constants = self.constants()
        self._tilt = self.DeclareVectorInputPort("tilt", 2)
        self._wheel = self.DeclareVectorInputPort("wheel", 6)
        self._accel = self.DeclareVectorInputPort("imu_accel", 3)
        self._cells = self.DeclareVectorInputPort("battery_cell_voltage", cells)
        self._buttons = self.DeclareVectorInputPort("buttons", 4)
        x0 = np.zeros(_N_STATE)
        if params.start_armed:
            x0[_MODE] = Mode.RUNNING
            x0[_RUN_T] = params.soft_start_time  # already through the soft start
        self._state = self.DeclareDiscreteState(BasicVector(x0))
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)
        # The constants as a numeric parameter: an on-board firmware retunes the limits live
        # (hardware.robot_params), at a sample boundary, without rebuilding the diagram.
        self._constants_index = self.DeclareNumericParameter(BasicVector(self._constants))
        self.DeclareVectorOutputPort("enable", 1, self._calc_enable,
                                     prerequisites_of_calc={self.xd_ticket()})
        self.DeclareVectorOutputPort("status", len(STATUS_NAMES), self._calc_status,
                                     prerequisites_of_calc={self.xd_ticket()})

    # -- the state machine, usable without a Drake context (unit tests) -------------
    def constants(self) -> np.ndarray:
        """The constants vector of :func:`supervisor_step`."""
        p = self._p
        return np.array([
            self._h, self._warn_v, self._cut_v, p.battery_persistence, self._r, self._lx, self._lz,
            1.0 if p.slip_model == "full" else 0.0, self._beta_imu, self._beta, self._leak,
            float(p.rearm_button), self._lo, self._hi, p.slip_threshold, p.slip_persistence,
            p.slip_speed_threshold, self._theta_eq, math.radians(p.rearm_angle_deg), p.rearm_rate,
            p.rearm_time, p.soft_start_time])

    def step(self, x: np.ndarray, tilt, wheel, accel, cells, buttons) -> np.ndarray:
        """One supervisor sample: new state from state ``x`` and the inputs."""
        return supervisor_step(*(np.asarray(v, dtype=float) for v in
                                 (x, tilt, wheel, accel, cells, buttons)), self._constants)

    def enable_scale(self, x: np.ndarray) -> float:
        """Motor enable scale of state ``x``: 0 when off, the soft-start ramp when running."""
        return float(enable_scale(np.asarray(x, dtype=float), self._p.soft_start_time))

    def status(self, x: np.ndarray) -> np.ndarray:
        """The ``status`` vector of state ``x`` (see :data:`STATUS_NAMES`)."""
        return supervisor_status(np.asarray(x, dtype=float), self._p.soft_start_time,
                                 np.zeros(len(STATUS_NAMES)))

    def set_constants(self, context, constants) -> None:
        """Replace the kernel constants in ``context`` (this system's own) with those of
        another supervisor of the same layout (``other.constants()``)."""
        context.get_mutable_numeric_parameter(self._constants_index).SetFromVector(
            np.asarray(constants, dtype=float))

    def initial_state(self) -> np.ndarray:
        """The state at boot."""
        return self.CreateDefaultContext().get_discrete_state(self._state).get_value().copy()

    # -- Drake plumbing --------------------------------------------------------------
    def _update(self, context, state):
        x = context.get_discrete_state(self._state).get_value()
        c = context.get_numeric_parameter(self._constants_index).get_value()
        new = supervisor_step(x, *(np.asarray(port.Eval(context), dtype=float) for port in (
            self._tilt, self._wheel, self._accel, self._cells, self._buttons)), c)
        state.get_mutable_vector(self._state).SetFromVector(new)

    def _calc_enable(self, context, output):
        output.SetAtIndex(0, self.enable_scale(context.get_discrete_state(self._state).get_value()))

    def _calc_status(self, context, output):
        output.SetFromVector(self.status(context.get_discrete_state(self._state).get_value()))
