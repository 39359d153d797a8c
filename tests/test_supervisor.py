"""Every transition of the safety supervisor, driven sample by sample (paper Sec. 4.4)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from edubal_drake.params import Params, SupervisorParams
from edubal_drake.systems.supervisor import STATUS_NAMES, Fault, Mode, SafetySupervisor

H = 1e-3
P = Params()
EQ = P.robot.equilibrium_tilt
GOOD_CELLS = [3.3, 3.3, 3.3]
NO_BUTTON = [0, 0, 0, 0]
REARM = [1, 0, 0, 0]


def make(**changes) -> SafetySupervisor:
    params = SupervisorParams(**changes)
    return SafetySupervisor(params, EQ, P.robot.r, P.battery.warning_cell_voltage,
                            P.battery.cutoff_cell_voltage, H, imu_position=P.sensors.imu_position)


def rest_accel(theta: float) -> np.ndarray:
    """Specific force of a robot at rest at pitch theta, body frame."""
    return np.array([-P.robot.g * math.sin(theta), 0.0, P.robot.g * math.cos(theta)])


def run(sup, x, n, theta=EQ, theta_dot=0.0, wheel=None, accel=None, cells=GOOD_CELLS,
        buttons=NO_BUTTON):
    wheel = np.zeros(6) if wheel is None else wheel
    accel = rest_accel(theta) if accel is None else accel
    for _ in range(n):
        x = sup.step(x, [theta, theta_dot], wheel, accel, cells, buttons)
    return x


def status(sup, x) -> dict:
    return dict(zip(STATUS_NAMES, sup.status(x)))


def armed():
    sup = make(start_armed=True)
    return sup, sup.initial_state()


def test_boots_off_and_rearms_when_upright_and_still():
    sup = make(rearm_time=1.0)
    x = sup.initial_state()
    assert status(sup, x)["mode"] == Mode.OFF and sup.enable_scale(x) == 0.0
    x = run(sup, x, 990)
    assert status(sup, x)["mode"] == Mode.OFF  # not yet 1 s
    x = run(sup, x, 20)
    assert status(sup, x)["mode"] == Mode.RUNNING


def test_no_rearm_when_not_upright_or_moving():
    sup = make()
    x = run(sup, sup.initial_state(), 3000, theta=EQ + math.radians(5))
    assert status(sup, x)["mode"] == Mode.OFF
    x = run(sup, sup.initial_state(), 3000, theta_dot=0.5)
    assert status(sup, x)["mode"] == Mode.OFF
    x = run(sup, sup.initial_state(), 3000, wheel=np.array([0, 1.0, 0, 0, 0, 0]))
    assert status(sup, x)["mode"] == Mode.OFF


def test_stillness_must_be_continuous():
    sup = make(rearm_time=1.0)
    x = run(sup, sup.initial_state(), 800)
    x = run(sup, x, 1, theta_dot=1.0)  # a twitch resets the timer
    x = run(sup, x, 800)
    assert status(sup, x)["mode"] == Mode.OFF


def test_button_rearms_inside_limits_only():
    sup = make()
    x = run(sup, sup.initial_state(), 1, theta=EQ + math.radians(20), buttons=REARM)
    assert status(sup, x)["mode"] == Mode.RUNNING
    x = run(sup, make().initial_state(), 1, theta=math.radians(45), buttons=REARM)
    assert status(sup, x)["mode"] == Mode.OFF


def test_button_must_be_pressed_not_held():
    sup, x = make(), make().initial_state()
    x = run(sup, x, 1, theta=math.radians(45), buttons=REARM)  # pressed outside the limits
    x = run(sup, x, 5, theta=EQ + math.radians(20), buttons=REARM)  # still held: no new press
    assert status(sup, x)["mode"] == Mode.OFF


def test_soft_start_ramps():
    sup = make(soft_start_time=0.3)
    x = run(sup, sup.initial_state(), 1, buttons=REARM)
    x = run(sup, x, 150)
    assert sup.enable_scale(x) == pytest.approx(0.5, abs=0.01)
    x = run(sup, x, 200)
    assert sup.enable_scale(x) == 1.0


@pytest.mark.parametrize("theta_deg", [40.5, -30.5, 90.0])
def test_angle_limiter_trips_immediately(theta_deg):
    sup, x = armed()
    x = run(sup, x, 1, theta=math.radians(theta_deg))
    s = status(sup, x)
    assert s["mode"] == Mode.OFF and s["fault_angle"] == 1.0 and sup.enable_scale(x) == 0.0


@pytest.mark.parametrize("theta_deg", [39.5, -29.5])
def test_angle_limiter_allows_inside(theta_deg):
    sup, x = armed()
    x = run(sup, x, 100, theta=math.radians(theta_deg))
    assert status(sup, x)["mode"] == Mode.RUNNING


def test_angle_fault_latches_until_upright_and_still():
    sup, x = armed()
    x = run(sup, x, 1, theta=math.radians(60))
    x = run(sup, x, 500, theta=EQ + math.radians(10))  # back inside the limits, not upright
    assert status(sup, x)["mode"] == Mode.OFF and status(sup, x)["fault_angle"] == 1.0
    x = run(sup, x, int(SupervisorParams().rearm_time / H) + 5)
    s = status(sup, x)
    assert s["mode"] == Mode.RUNNING and s["fault_angle"] == 0.0


def test_slip_trips_after_persistence():
    """Wheels accelerating at 200 rad/s^2 while the IMU feels no horizontal acceleration."""
    sup, x = armed()
    spin = np.array([0, 0, 200.0, 0, 0, 0])  # r phi_dd = 8 m/s^2
    x = run(sup, x, 40, wheel=spin)
    assert status(sup, x)["mode"] == Mode.RUNNING  # the filter and persistence hold it
    x = run(sup, x, 200, wheel=spin)
    s = status(sup, x)
    assert s["mode"] == Mode.OFF and s["fault_slip"] == 1.0


def test_consistent_acceleration_is_not_slip():
    """Driving with a = r phi_dd seen by both the wheels and the IMU."""
    sup, x = armed()
    a = 3.0
    accel = rest_accel(EQ) + a * np.array([math.cos(EQ), 0, math.sin(EQ)])
    x = run(sup, x, 2000, wheel=np.array([0, 0, a / P.robot.r, 0, 0, 0]), accel=accel)
    assert status(sup, x)["mode"] == Mode.RUNNING


def test_short_slip_is_tolerated():
    sup, x = armed()
    x = run(sup, x, 15, wheel=np.array([0, 0, 400.0, 0, 0, 0]))
    x = run(sup, x, 500)
    assert status(sup, x)["mode"] == Mode.RUNNING


def test_slip_fault_needs_the_button():
    sup, x = armed()
    x = run(sup, x, 300, wheel=np.array([0, 0, 200.0, 0, 0, 0]))
    assert status(sup, x)["fault_slip"] == 1.0
    x = run(sup, x, 5000)  # upright and still (held in the air): no auto re-arm
    assert status(sup, x)["mode"] == Mode.OFF
    x = run(sup, x, 1, buttons=REARM)
    s = status(sup, x)
    assert s["mode"] == Mode.RUNNING and s["fault_slip"] == 0.0


def test_paper_slip_model_ignores_rotation():
    """A pure pitch acceleration while rolling: the paper's formula sees slip, the full model not.

    The IMU at (l_x, l_z) then accelerates horizontally by
    theta_dd (r + l_z cos - l_x sin) - theta_d^2 (l_x cos + l_z sin) (rigid-body kinematics),
    while phi_dd = 0.
    """
    theta_dd = 80.0
    lx, _, lz = P.sensors.imu_position
    c, s = math.cos(EQ), math.sin(EQ)
    for model, trips in (("paper", True), ("full", False)):
        sup = make(start_armed=True, slip_model=model)
        x = sup.initial_state()
        rate = 0.0
        for _ in range(150):
            rate += theta_dd * H
            a_h = theta_dd * (P.robot.r + lz * c - lx * s) - rate**2 * (lx * c + lz * s)
            accel = rest_accel(EQ) + a_h * np.array([c, 0, s])
            x = sup.step(x, [EQ, rate], np.zeros(6), accel, GOOD_CELLS, NO_BUTTON)
        assert bool(status(sup, x)["fault_slip"] == 1.0) is trips, model


def test_battery_warning_with_hysteresis():
    sup, x = armed()
    x = run(sup, x, 1, cells=[3.3, 2.95, 3.3])
    assert status(sup, x)["battery_warning"] == 1.0 and status(sup, x)["mode"] == Mode.RUNNING
    x = run(sup, x, 1, cells=[3.3, 3.02, 3.3])  # inside the hysteresis band
    assert status(sup, x)["battery_warning"] == 1.0
    x = run(sup, x, 1, cells=[3.3, 3.06, 3.3])
    assert status(sup, x)["battery_warning"] == 0.0


def test_battery_cutoff_after_persistence_and_no_rearm():
    sup, x = armed()
    x = run(sup, x, 400, cells=[3.3, 2.7, 3.3])
    assert status(sup, x)["mode"] == Mode.RUNNING  # 0.4 s < 0.5 s persistence
    x = run(sup, x, 200, cells=[3.3, 2.7, 3.3])
    s = status(sup, x)
    assert s["mode"] == Mode.OFF and s["fault_battery"] == 1.0
    x = run(sup, x, 3000, cells=[3.3, 2.7, 3.3], buttons=REARM)
    assert status(sup, x)["mode"] == Mode.OFF  # button cannot re-arm an empty battery
    x = run(sup, x, 3000, cells=GOOD_CELLS)
    assert status(sup, x)["mode"] == Mode.OFF  # charged: still needs the button
    x = run(sup, x, 1, cells=GOOD_CELLS, buttons=[0, 0, 0, 0])
    x = run(sup, x, 1, cells=GOOD_CELLS, buttons=REARM)
    assert status(sup, x)["mode"] == Mode.RUNNING


@pytest.mark.parametrize("bad", ["tilt", "accel", "cells"])
def test_non_finite_input_fails_safe(bad):
    sup, x = armed()
    kwargs = {"tilt": dict(theta=float("nan")), "accel": dict(accel=np.array([np.nan, 0, 9.8])),
              "cells": dict(cells=[3.3, float("nan"), 3.3])}[bad]
    x = run(sup, x, 1, **kwargs)
    s = status(sup, x)
    assert s["mode"] == Mode.OFF and s["fault_sensor"] == 1.0
    x = run(sup, x, 5000, **kwargs)  # never re-arms on bad data, not even by button
    x = run(sup, x, 1, buttons=REARM, **kwargs)
    assert status(sup, x)["mode"] == Mode.OFF


def test_fault_index_layout():
    assert STATUS_NAMES[2 + Fault.ANGLE] == "fault_angle"
    assert STATUS_NAMES[2 + Fault.SLIP] == "fault_slip"
    assert STATUS_NAMES[2 + Fault.BATTERY] == "fault_battery"
    assert STATUS_NAMES[2 + Fault.SENSOR] == "fault_sensor"


def test_imu_filter_is_matched_on_the_wheel_side():
    """A sudden, consistent 20 m/s^2 acceleration: the IMU reports it through its 5 Hz filter.
    Filtering the wheel side the same way keeps the two equal; without it, a false trip."""
    f_c, a = 5.0, 20.0
    beta = math.exp(-2 * math.pi * f_c * H)
    for matched, trips in ((True, False), (False, True)):
        sup = SafetySupervisor(SupervisorParams(start_armed=True), EQ, P.robot.r,
                               P.battery.warning_cell_voltage, P.battery.cutoff_cell_voltage, H,
                               imu_position=P.sensors.imu_position,
                               accel_filter_hz=f_c if matched else None)
        x, a_imu = sup.initial_state(), 0.0
        for _ in range(300):
            a_imu = beta * a_imu + (1 - beta) * a
            accel = rest_accel(EQ) + a_imu * np.array([math.cos(EQ), 0, math.sin(EQ)])
            x = sup.step(x, [EQ, 0.0], np.array([0, 0, a / P.robot.r, 0, 0, 0]), accel,
                         GOOD_CELLS, NO_BUTTON)
        assert bool(status(sup, x)["fault_slip"] == 1.0) is trips, matched


def test_slow_slip_trips_the_speed_channel():
    """A sustained 1.5 m/s^2 mismatch never reaches the 4 m/s^2 acceleration threshold,
    but the slip speed (leaky integral, 0.5 s) crosses 0.4 m/s after about 0.36 s."""
    sup, x = armed()
    a = 1.5
    wheel = np.array([0, 0, a / P.robot.r, 0, 0, 0])  # wheels accelerate, the body does not
    x = run(sup, x, 300, wheel=wheel)
    assert status(sup, x)["mode"] == Mode.RUNNING
    # Leaky integral: v(t) = a tau (1 - exp(-t / tau)) = 0.4 at t = -tau ln(1 - 0.4 / (a tau)).
    tau = SupervisorParams().slip_speed_window
    t_trip = -tau * math.log(1 - 0.4 / (a * tau))
    x = run(sup, x, int(t_trip / H) - 300 + 20, wheel=wheel)
    assert status(sup, x)["fault_slip"] == 1.0
