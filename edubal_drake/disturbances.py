"""Wrenches a scenario applies to the robot's body: pushes and a hand that lifts it.

Each disturbance is a typed configuration (the ``disturbances:`` entries of a scenario file,
SI units, ranges beside the fields) that builds the station's disturbance callable
``(t, X_WB, V_WB) -> (torque_W, force_W, point_B)``
(:attr:`edubal_drake.station.StationOptions.disturbance`). Several disturbances add up as
one wrench about the body origin.

Note: no ``from __future__ import annotations``; Drake's YAML loader reads the field types.
"""

import dataclasses as dc
import math
import typing

import numpy as np

from .params import Params, ParamsError, exactly_one, ranged_field

__all__ = ["Push", "HandLift", "Disturbance", "disturbance_callable"]


@dc.dataclass
class Push:
    """A constant force on the body for a while (a finger, a shove).

    Attributes
    ----------
    start : float
        When the push begins [s].
    duration : float
        How long it lasts [s].
    force : list of 3 float
        The force in the world frame (x forward, z up) [N].
    height : float
        Where it acts: the height of the point above the axle along the body axis [m].
    """

    start: float = ranged_field(1.0, 0.0, 3600.0, "s")
    duration: float = ranged_field(0.1, 0.0, 3600.0, "s", lo_open=True)
    force: typing.List[float] = dc.field(default_factory=lambda: [4.0, 0.0, 0.0])
    height: float = ranged_field(0.12, -0.5, 0.5, "m")

    def check(self, key: str) -> None:
        """Shape and size of ``force`` (ParamsError naming ``key``)."""
        if len(self.force) != 3 or not all(math.isfinite(f) and abs(f) <= 1000.0
                                           for f in self.force):
            raise ParamsError(f"{key}.force: expected 3 numbers in [-1000, 1000] N, "
                              f"got {self.force}")

    def callable(self, params: Params):
        force = np.asarray(self.force, dtype=float)
        point = np.array([0.0, 0.0, self.height])
        start, end = self.start, self.start + self.duration

        def push(t: float, _X_WB=None, _V_WB=None):
            return np.zeros(3), (force if start <= t < end else np.zeros(3)), point

        return push


@dc.dataclass
class HandLift:
    """A hand grabs the body, lifts it, holds it up and puts it back down (impedance control,
    a spring-damper on the height and on the body axis, holding it at the equilibrium tilt).

    Attributes
    ----------
    grab, lifted, set_down, release : float
        When the hand grabs, reaches ``height``, starts lowering, lets go [s], in this order.
    height : float
        How far the axle is lifted [m].
    """

    grab: float = ranged_field(1.0, 0.0, 3600.0, "s")
    lifted: float = ranged_field(1.5, 0.0, 3600.0, "s")
    set_down: float = ranged_field(3.0, 0.0, 3600.0, "s")
    release: float = ranged_field(3.5, 0.0, 3600.0, "s")
    height: float = ranged_field(0.15, 0.0, 1.0, "m")

    def check(self, key: str) -> None:
        """The four instants in order, with 0.1 s to set it down (ParamsError naming ``key``)."""
        if not self.grab < self.lifted <= self.set_down < self.release - 0.1:
            raise ParamsError(f"{key}: need grab < lifted <= set_down < release - 0.1 s, got "
                              f"{self.grab}, {self.lifted}, {self.set_down}, {self.release}")

    def target_height(self, t: float) -> float:
        """The height the hand holds the axle at, above the floor contact height [m]."""
        if t < self.grab or t >= self.release:
            return 0.0
        if t < self.lifted:
            return self.height * (t - self.grab) / (self.lifted - self.grab)
        if t < self.set_down:
            return self.height
        return self.height * max(0.0, 1 - (t - self.set_down) / (self.release - self.set_down - 0.1))

    def callable(self, params: Params):
        mass = params.robot.m + 2 * params.robot.wheel_mass
        g, r = params.robot.g, params.robot.r
        com = np.array(params.robot.com_in_body)
        tilt = params.robot.equilibrium_tilt
        axis_up = np.array([math.sin(tilt), 0.0, math.cos(tilt)])

        def hand(t: float, X_WB, V_WB):
            if not self.grab <= t < self.release:
                return np.zeros(3), np.zeros(3), com
            p = X_WB.translation()
            v = V_WB.translational()
            w = V_WB.rotational()
            z_target = r + self.target_height(t)
            force = np.array([-20.0 * v[0], -20.0 * v[1],
                              mass * g + 400.0 * (z_target - p[2]) - 40.0 * v[2]])
            axis = X_WB.rotation().matrix()[:, 2]
            torque = 2.0 * np.cross(axis, axis_up) - 0.1 * w
            return torque, force, np.zeros(3)

        return hand


@dc.dataclass
class Disturbance:
    """One entry of a scenario's ``disturbances:``: exactly one of its keys."""

    push: typing.Optional[Push] = None
    hand_lift: typing.Optional[HandLift] = None

    def chosen(self, key: str):
        """The one disturbance this entry names, checked (ParamsError naming ``key``)."""
        name, value = exactly_one(self, key)
        value.check(f"{key}.{name}")
        return value


def disturbance_callable(disturbances: typing.List[Disturbance], params: Params):
    """The station's disturbance callable for ``disturbances`` (None for none): one alone as it
    is, several summed as one wrench about the body origin (each torque plus the moment of its
    force about the origin)."""
    parts = [d.chosen(f"disturbances[{i}]").callable(params) for i, d in enumerate(disturbances)]
    if not parts:
        return None
    if len(parts) == 1:
        return parts[0]

    def combined(t: float, X_WB, V_WB):
        R = X_WB.rotation().matrix()
        torque, force = np.zeros(3), np.zeros(3)
        for part in parts:
            tau, f, point_B = part(t, X_WB, V_WB)
            torque += np.asarray(tau) + np.cross(R @ np.asarray(point_B), f)
            force += f
        return torque, force, np.zeros(3)

    return combined
