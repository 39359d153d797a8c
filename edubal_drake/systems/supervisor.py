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
from pydrake.systems.framework import BasicVector, LeafSystem

from ..params import SupervisorParams
from ..ports import STATUS_NAMES

__all__ = ["STATUS_NAMES", "Mode", "Fault", "SafetySupervisor"]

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
        self.DeclareVectorOutputPort("enable", 1, self._calc_enable,
                                     prerequisites_of_calc={self.xd_ticket()})
        self.DeclareVectorOutputPort("status", len(STATUS_NAMES), self._calc_status,
                                     prerequisites_of_calc={self.xd_ticket()})

    # -- the state machine, usable without a Drake context (unit tests) -------------
    def step(self, x: np.ndarray, tilt, wheel, accel, cells, buttons) -> np.ndarray:
        """One supervisor sample: new state from state ``x`` and the inputs."""
        p, h = self._p, self._h
        x = np.array(x, dtype=float)
        inputs = np.concatenate([tilt, wheel, accel, cells, buttons])
        theta, theta_dot = tilt
        cells = np.asarray(cells)
        # Battery warning with 50 mV hysteresis, independent of the mode.
        if np.min(cells) < self._warn_v:
            x[_WARN] = 1.0
        elif np.min(cells) > self._warn_v + 0.05:
            x[_WARN] = 0.0
        sensor_ok = bool(np.all(np.isfinite(inputs)))
        x[_BATT_T] = x[_BATT_T] + h if sensor_ok and np.min(cells) < self._cut_v else 0.0
        battery_empty = x[_BATT_T] >= p.battery_persistence
        # Slip monitor: world-horizontal IMU acceleration against wheel acceleration.
        if sensor_ok:
            c, s = math.cos(theta), math.sin(theta)
            a_imu = accel[0] * c + accel[2] * s
            a_wheels = self._r * wheel[2]
            if p.slip_model == "full":
                theta_dd = (theta_dot - x[_RATE_PREV]) / h
                a_wheels += (theta_dd * (self._r + self._lz * c - self._lx * s)
                             - theta_dot**2 * (self._lx * c + self._lz * s))
            x[_RATE_PREV] = theta_dot
            x[_AW_F] = self._beta_imu * x[_AW_F] + (1 - self._beta_imu) * a_wheels
            x[_SLIP_F] = self._beta * x[_SLIP_F] + (1 - self._beta) * (a_imu - x[_AW_F])
            x[_SLIP_V] = self._leak * x[_SLIP_V] + h * (a_imu - x[_AW_F])
        button = bool(sensor_ok and buttons[p.rearm_button] > 0.5)
        pressed = button and x[_BUTTON_PREV] < 0.5
        x[_BUTTON_PREV] = 1.0 if button else 0.0
        inside = sensor_ok and self._lo < theta < self._hi

        if x[_MODE] == Mode.RUNNING:
            x[_RUN_T] += h
            x[_SLIP_T] = x[_SLIP_T] + h if abs(x[_SLIP_F]) > p.slip_threshold else 0.0
            slipping = x[_SLIP_T] >= p.slip_persistence or abs(x[_SLIP_V]) > p.slip_speed_threshold
            faults = {Fault.SENSOR: not sensor_ok, Fault.ANGLE: sensor_ok and not inside,
                      Fault.SLIP: bool(sensor_ok and slipping), Fault.BATTERY: battery_empty}
            if any(faults.values()):
                for bit, active in faults.items():
                    x[_F0 + bit] = 1.0 if active else 0.0
                x[_MODE], x[_RUN_T], x[_STILL_T], x[_SLIP_T] = Mode.OFF, 0.0, 0.0, 0.0
            return x

        # OFF: wait for an explicit re-arm.
        upright = sensor_ok and abs(theta - self._theta_eq) < math.radians(p.rearm_angle_deg)
        still = sensor_ok and abs(theta_dot) < p.rearm_rate and abs(wheel[1]) < p.rearm_rate
        x[_STILL_T] = x[_STILL_T] + h if upright and still else 0.0
        battery_ok = sensor_ok and np.min(cells) >= self._cut_v
        auto_ok = x[_F0 + Fault.SLIP] == 0.0 and x[_F0 + Fault.BATTERY] == 0.0
        if battery_ok and ((auto_ok and x[_STILL_T] >= p.rearm_time) or (pressed and inside)):
            x[_MODE], x[_RUN_T], x[_STILL_T], x[_SLIP_T], x[_SLIP_V] = Mode.RUNNING, 0.0, 0.0, 0.0, 0.0
            x[_F0:_F0 + 4] = 0.0
        return x

    def enable_scale(self, x: np.ndarray) -> float:
        """Motor enable scale of state ``x``: 0 when off, the soft-start ramp when running."""
        if x[_MODE] != Mode.RUNNING:
            return 0.0
        if self._p.soft_start_time <= 0:
            return 1.0
        return float(min(1.0, x[_RUN_T] / self._p.soft_start_time))

    def status(self, x: np.ndarray) -> np.ndarray:
        """The ``status`` vector of state ``x`` (see :data:`STATUS_NAMES`)."""
        scale = self.enable_scale(x)
        return np.array([1.0 if x[_MODE] == Mode.RUNNING else 0.0, x[_MODE], *x[_F0:_F0 + 4],
                         x[_WARN], scale])

    def initial_state(self) -> np.ndarray:
        """The state at boot."""
        return self.CreateDefaultContext().get_discrete_state(self._state).get_value().copy()

    # -- Drake plumbing --------------------------------------------------------------
    def _update(self, context, state):
        x = context.get_discrete_state(self._state).get_value()
        new = self.step(x, self._tilt.Eval(context), self._wheel.Eval(context),
                        self._accel.Eval(context), self._cells.Eval(context),
                        self._buttons.Eval(context))
        state.get_mutable_vector(self._state).SetFromVector(new)

    def _calc_enable(self, context, output):
        output.SetAtIndex(0, self.enable_scale(context.get_discrete_state(self._state).get_value()))

    def _calc_status(self, context, output):
        output.SetFromVector(self.status(context.get_discrete_state(self._state).get_value()))
