"""The robot's parameter table (PARAM_SET / PARAM_GET ids, docs/protocol.md) and its writes.

Every robot has the link parameters (:data:`LINK_PARAMETERS`). A robot that
runs its firmware on board (``loop`` robot) adds the firmware's
(:data:`FIRMWARE_PARAMETERS`): the controller's gains (a static state
feedback row only: then ``D = -K`` is the whole law), the wheel-speed PI
gains, the complementary filter's time constant and supervisor limits.

:class:`OnboardParameters` checks a write on the robot side (the range in the
table, then :meth:`edubal_drake.params.Params.validate` for parameters that are
``Params`` fields) and applies it to the running firmware's context, which the
emulator calls between two ticks: a write takes effect atomically at a sample
boundary. Every request is answered with the value now in force and a result
code (:data:`~edubal_drake.hardware.protocol.PARAM_RESULTS`).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

import numpy as np

from ..params import Params, ParamsError, replace
from . import protocol as P

__all__ = ["ParamSpec", "LINK_PARAMETERS", "FIRMWARE_PARAMETERS", "GAIN_BASE_ID", "MAX_GAINS",
           "parameter", "OnboardParameters"]


@dataclass(frozen=True)
class ParamSpec:
    """One entry of the table: protocol id, name, unit and the range checked on the robot."""

    id: int
    name: str
    unit: str
    low: float
    high: float
    what: str


LINK_PARAMETERS = tuple(ParamSpec(i, name, unit, low, high, what) for i, (name, unit, low, high),
                        what in zip(P.LINK_PARAMS, P.LINK_PARAMS.values(), (
                            "no MOTOR_COMMAND (loop host) or SETPOINT (loop robot) for this long: "
                            "motors off and disarmed (host) or references to zero (robot)",
                            "telemetry every round(value / 1000) ticks of the 1 ms loop",
                            "motor voltages are clipped to this")))
#: Controller gain K[i] has id GAIN_BASE_ID + i (u = -K y, y = phi, phi_dot, theta, theta_dot).
GAIN_BASE_ID, MAX_GAINS = 16, 16
_GAIN_UNITS = ("rad/s per rad", "rad/s per rad/s", "rad/s per rad", "rad/s per rad/s")
FIRMWARE_PARAMETERS = (
    ParamSpec(32, "pi.kp", "V s/rad", 0.0, 100.0, "wheel-speed PI proportional gain"),
    ParamSpec(33, "pi.ki", "V/rad", 0.0, 1.0e4, "wheel-speed PI integral gain"),
    ParamSpec(40, "firmware.complementary_time_constant", "s", 1e-3, 10.0,
              "complementary tilt filter cross-over (only with that estimator)"),
    ParamSpec(48, "supervisor.theta_min_deg", "deg", -90.0, 90.0, "angle limiter, lower"),
    ParamSpec(49, "supervisor.theta_max_deg", "deg", -90.0, 90.0, "angle limiter, upper"),
    ParamSpec(50, "supervisor.slip_threshold", "m/s^2", 0.1, 100.0, "slip monitor threshold"),
    *(ParamSpec(60 + i, f"firmware.spec_hash[{i}]", "1", 0.0, 65535.0,
                "read only: the exported controller's content hash, 16 bits each (C firmware)")
      for i in range(4)),
    ParamSpec(64, "firmware.retuned", "1", 0.0, 1.6e7,
              "read only: firmware parameter writes since boot (0: the exported configuration "
              "runs as exported; C firmware)"),
)
_GAIN_NAME = re.compile(r"controller\.K\[(\d+)\]$")


def _gain_spec(i: int) -> ParamSpec:
    unit = _GAIN_UNITS[i] if i < len(_GAIN_UNITS) else "1"
    return ParamSpec(GAIN_BASE_ID + i, f"controller.K[{i}]", unit, -1.0e6, 1.0e6,
                     "state-feedback gain (static laws only)")


def parameter(key) -> ParamSpec:
    """The table entry of a name (``pi.kp``, ``controller.K[2]``) or an id; KeyError if none."""
    if isinstance(key, str):
        m = _GAIN_NAME.match(key)
        if m and int(m.group(1)) < MAX_GAINS:
            return _gain_spec(int(m.group(1)))
        for spec in LINK_PARAMETERS + FIRMWARE_PARAMETERS:
            if spec.name == key:
                return spec
        raise KeyError(key)
    if GAIN_BASE_ID <= key < GAIN_BASE_ID + MAX_GAINS:
        return _gain_spec(key - GAIN_BASE_ID)
    for spec in LINK_PARAMETERS + FIRMWARE_PARAMETERS:
        if spec.id == key:
            return spec
    raise KeyError(key)


def parameter_names() -> list[str]:
    """Every name :func:`parameter` knows (the gains as ``controller.K[i]``)."""
    return ([s.name for s in LINK_PARAMETERS] + ["controller.K[i]"]
            + [s.name for s in FIRMWARE_PARAMETERS])


class _ModularTuning:
    """Live tuning of the modular firmware: one Drake system per block."""

    def __init__(self, diagram):
        self._law, self._pi, self._tilt, self._sup = (
            diagram.GetSubsystemByName(name)
            for name in ("controller", "wheel_speed_pi", "tilt_estimator", "supervisor"))

    def gain_count(self) -> int:
        law = self._law
        return len(law.nominal_gains) if getattr(law, "tunable", False) else 0

    def gains(self, root):
        return self._law.gains(self._law.GetMyContextFromRoot(root))

    def set_gains(self, root, K) -> None:
        self._law.set_gains(self._law.GetMyMutableContextFromRoot(root), K)

    def pi_gains(self, root) -> tuple[float, float]:
        return self._pi.gains(self._pi.GetMyContextFromRoot(root))

    def set_pi_gains(self, root, kp: float, ki: float) -> None:
        self._pi.set_gains(self._pi.GetMyMutableContextFromRoot(root), kp, ki)

    def set_supervisor_constants(self, root, constants) -> None:
        self._sup.set_constants(self._sup.GetMyMutableContextFromRoot(root), constants)

    def set_time_constant(self, root, time_constant: float) -> None:
        self._tilt.set_time_constant(self._tilt.GetMyMutableContextFromRoot(root),
                                     time_constant)


class _FusedTuning:
    """Live tuning of the fused firmware: one block, the same numbers in its parameters."""

    def __init__(self, block):
        self._block = block

    def _ctx(self, root):
        return self._block.GetMyContextFromRoot(root)

    def _mutable(self, root):
        return self._block.GetMyMutableContextFromRoot(root)

    def gain_count(self) -> int:
        return len(self._block.nominal_gains) if self._block.tunable else 0

    def gains(self, root):
        return self._block.gains(self._ctx(root))

    def set_gains(self, root, K) -> None:
        self._block.set_gains(self._mutable(root), K)

    def pi_gains(self, root) -> tuple[float, float]:
        return self._block.pi_gains(self._ctx(root))

    def set_pi_gains(self, root, kp: float, ki: float) -> None:
        self._block.set_pi_gains(self._mutable(root), kp, ki)

    def set_supervisor_constants(self, root, constants) -> None:
        self._block.set_supervisor_constants(self._mutable(root), constants)

    def set_time_constant(self, root, time_constant: float) -> None:
        self._block.set_time_constant(self._mutable(root), time_constant)


class OnboardParameters:
    """The parameters of one robot: the link's and, with a ``firmware``, the firmware's.

    Parameters
    ----------
    params : Params
        The parameters the firmware was built with (kept up to date by writes).
    link_values : dict
        {id: value} of the link parameters; writes update it in place.
    firmware : Firmware, optional
        The on-board Python firmware (:func:`edubal_drake.firmware.make_firmware`), modular or
        fused: the same table, the same writes.
    """

    def __init__(self, params: Params, link_values: dict, firmware=None):
        self.params = params
        self.link = link_values
        self.firmware = firmware
        self._tuning = None
        if firmware is not None:
            d = firmware.diagram
            self._tuning = (_FusedTuning(d.GetSubsystemByName("fused_firmware"))
                            if d.HasSubsystemNamed("fused_firmware") else _ModularTuning(d))

    def _gain_count(self) -> int:
        return self._tuning.gain_count() if self._tuning is not None else 0

    def get(self, pid: int, root_context) -> tuple[float, int]:
        """(value, result code) of parameter ``pid``."""
        try:
            spec = parameter(pid)
        except KeyError:
            return math.nan, 1
        if pid in self.link:
            return float(self.link[pid]), 0
        if self.firmware is None:
            return math.nan, 4
        tuning = self._tuning
        if spec.name.startswith("controller.K["):
            i = pid - GAIN_BASE_ID
            if i >= self._gain_count():
                return math.nan, 4
            return float(tuning.gains(root_context)[i]), 0
        if spec.name.startswith("pi."):
            return tuning.pi_gains(root_context)[spec.name == "pi.ki"], 0
        if (spec.name == "firmware.complementary_time_constant"
                and self.params.firmware.estimator != "complementary"):
            return math.nan, 4
        if spec.name.startswith("firmware.spec_hash") or spec.name == "firmware.retuned":
            return math.nan, 4  # the Python firmware is not an exported controller
        section, key = spec.name.split(".")
        return float(getattr(getattr(self.params, section), key)), 0

    def set(self, pid: int, value: float, root_context) -> tuple[float, int]:
        """Check and apply a write; (value now in force, result code)."""
        current, result = self.get(pid, root_context)
        if result != 0:
            return current, result
        if not math.isfinite(value):
            return current, 3
        spec = parameter(pid)
        if not spec.low <= value <= spec.high:
            return current, 2
        if pid == 3 and value > self.params.motor.voltage_limit:
            return current, 2  # never above the robot's own motor limit
        if pid in self.link:
            self.link[pid] = float(value)
            return float(value), 0
        tuning = self._tuning
        if spec.name.startswith("controller.K["):
            K = np.array(tuning.gains(root_context), dtype=float)
            K[pid - GAIN_BASE_ID] = value
            tuning.set_gains(root_context, K)
        elif spec.name.startswith("pi."):
            kp, ki = tuning.pi_gains(root_context)
            tuning.set_pi_gains(root_context, value if spec.name == "pi.kp" else kp,
                                value if spec.name == "pi.ki" else ki)
        else:
            try:
                new = replace(self.params, **{spec.name: float(value)})
            except ParamsError:
                return current, 2
            if spec.name.startswith("supervisor."):
                from ..firmware import make_supervisor

                tuning.set_supervisor_constants(root_context, make_supervisor(new).constants())
            else:
                tuning.set_time_constant(root_context, value)
            self.params = new
        return self.get(pid, root_context)[0], 0
