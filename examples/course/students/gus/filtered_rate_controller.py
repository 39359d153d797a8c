"""A student's own controller as a Drake LeafSystem (``type: python`` in the YAML).

State feedback u = -K (phi, phi_dot, theta, w) where w is the tilt rate through a first-order
low-pass filter at ``rate_filter_hz`` (a common fix for a noisy gyro). The firmware builds
``FilteredRateController(period, options)`` with ``options`` from the YAML file.

Ports (the contract of ``type: python``):
  input  y [4]                (phi, phi_dot, theta, theta_dot), each minus its reference
  input  command [4]          (theta_ref, position_ref, velocity_ref, yaw_rate), unused here
  output wheel_speed_ref [1]  u [rad/s]
"""

import math

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem


class FilteredRateController(LeafSystem):
    def __init__(self, period, options):
        super().__init__()
        self._K = np.asarray(options.get("K", [-0.1, -2.04, -90.23, -14.97]), dtype=float)
        if self._K.shape != (4,):
            raise ValueError("options.K: give 4 gains")
        cutoff = float(options.get("rate_filter_hz", 40.0))
        self._a = math.exp(-2.0 * math.pi * cutoff * period)
        self._y = self.DeclareVectorInputPort("y", 4)
        self.DeclareVectorInputPort("command", 4)
        self._w = self.DeclareDiscreteState(1)  # the filtered tilt rate of the last sample
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)
        self.DeclareVectorOutputPort("wheel_speed_ref", BasicVector(1), self._output)

    def _filtered(self, context):
        w = context.get_discrete_state(self._w).get_value()[0]
        return self._a * w + (1.0 - self._a) * self._y.Eval(context)[3]

    def _output(self, context, output):
        y = self._y.Eval(context)
        x = np.array([y[0], y[1], y[2], self._filtered(context)])
        output.SetAtIndex(0, -float(self._K @ x))

    def _update(self, context, discrete_state):
        discrete_state.get_mutable_vector(self._w).SetAtIndex(0, self._filtered(context))
