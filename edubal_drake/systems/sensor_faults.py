"""Sensor faults a scenario injects between the station's sensors and the firmware.

A :class:`SensorFault` (the ``sensor_faults:`` entries of a scenario file) corrupts some
channels of one sensor over a time window: ``bias`` adds ``value``, ``scale`` multiplies by
it, ``stuck`` reads ``value`` whatever the truth, ``dead`` reads NaN (a sensor that stopped
answering; the supervisor's sensor check sees it). :class:`SensorFaultInjector` applies the
faults of one port as a pass-through system (the same port size in and out; the station and
firmware keep their fixed ports).

Note: no ``from __future__ import annotations``; Drake's YAML loader reads the field types.
"""

import dataclasses as dc
import math
import typing

import numpy as np

from ..params import ParamsError, ranged_field

__all__ = ["SENSOR_CHANNELS", "SensorFault", "SensorFaultInjector", "fault_port"]

#: sensor name -> (station port, names of its channels in port order); battery channels are
#: the cells "1".."n".
SENSOR_CHANNELS = {
    "encoders": ("wheel_angle", ("left", "right")),
    "accelerometer": ("imu_accel", ("x", "y", "z")),
    "gyro": ("imu_gyro", ("x", "y", "z")),
    "battery": ("battery_cell_voltage", None),
}
FAULT_KINDS = ("bias", "scale", "stuck", "dead")


@dc.dataclass
class SensorFault:
    """A fault of one sensor over ``[start, end)``.

    Attributes
    ----------
    sensor : {"encoders", "accelerometer", "gyro", "battery"}
    kind : {"bias", "scale", "stuck", "dead"}
    value : float
        The bias (in the sensor's SI unit: rad, m/s^2, rad/s, V), the scale factor, or the
        value a stuck sensor reads; unused by ``dead``.
    channel : str
        ``"all"``, or one channel: ``left``/``right`` (encoders), ``x``/``y``/``z`` (IMU), a
        cell number (battery).
    start : float
        When the fault begins [s].
    end : float or None
        When it ends [s]; None: it lasts.
    """

    sensor: str = "gyro"
    kind: str = "bias"
    value: float = ranged_field(0.0, -1e4, 1e4, "sensor unit")
    channel: str = "all"
    start: float = ranged_field(0.0, 0.0, 3600.0, "s")
    end: typing.Optional[float] = ranged_field(None, 0.0, 3600.0, "s")

    def channels(self, key: str, cells: int) -> tuple[str, list[int]]:
        """(station port, channel indices) of this fault; ParamsError naming ``key``."""
        if self.sensor not in SENSOR_CHANNELS:
            raise ParamsError(f"{key}.sensor: got {self.sensor!r}, use one of "
                              f"{', '.join(SENSOR_CHANNELS)}")
        if self.kind not in FAULT_KINDS:
            raise ParamsError(f"{key}.kind: got {self.kind!r}, use one of {', '.join(FAULT_KINDS)}")
        if self.end is not None and self.end <= self.start:
            raise ParamsError(f"{key}.end: must be after start ({self.start} s), got {self.end}")
        port, names = SENSOR_CHANNELS[self.sensor]
        names = names or tuple(str(i + 1) for i in range(cells))
        if self.channel == "all":
            return port, list(range(len(names)))
        if self.channel not in names:
            raise ParamsError(f"{key}.channel: got {self.channel!r}, use all or one of "
                              f"{', '.join(names)}")
        return port, [names.index(self.channel)]


def fault_port(faults: typing.List[SensorFault], cells: int) -> dict[str, list]:
    """Station port -> [(channel indices, fault)] of ``faults`` (checked, ParamsError)."""
    ports: dict[str, list] = {}
    for i, fault in enumerate(faults):
        port, indices = fault.channels(f"sensor_faults[{i}]", cells)
        ports.setdefault(port, []).append((indices, fault))
    return ports


def SensorFaultInjector(size: int, faults: list):
    """A pass-through of one sensor port (``u`` in, ``y`` out, ``size`` wide) that applies
    ``faults`` ([(channel indices, SensorFault)], in order) while each is active."""
    from pydrake.systems.framework import LeafSystem

    windows = [(np.asarray(idx), f.kind, float(f.value), f.start,
                math.inf if f.end is None else f.end) for idx, f in faults]

    class Injector(LeafSystem):
        def __init__(self):
            super().__init__()
            self._u = self.DeclareVectorInputPort("u", size)
            self.DeclareVectorOutputPort("y", size, self._calc)

        def _calc(self, context, output):
            y = np.array(self._u.Eval(context), dtype=float)
            t = context.get_time()
            for idx, kind, value, start, end in windows:
                if start <= t < end:
                    if kind == "bias":
                        y[idx] += value
                    elif kind == "scale":
                        y[idx] *= value
                    elif kind == "stuck":
                        y[idx] = value
                    else:
                        y[idx] = np.nan
            output.SetFromVector(y)

    return Injector()
