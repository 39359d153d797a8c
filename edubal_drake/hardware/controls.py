"""Meshcat controls for ``edubal run``: sliders, key bindings, a live robot view and live plots.

* Sliders: theta reference [deg], velocity reference [m/s], yaw rate [rad/s],
  one slider per state-feedback gain (0 to twice its designed value) and a
  gain scale that multiplies them all (live tuning: written into the
  controller's numeric parameter).
* Keys: ArrowUp/ArrowDown change the velocity by 0.05 m/s, ArrowLeft/ArrowRight
  the yaw rate by 0.25 rad/s, Space stops (both back to 0).
* The robot drawn from the estimated state (body pitch, wheel angle) and, beside
  it, live plots of the last 10 s of up to four chosen signals (element names of
  ``hardware.run.HARDWARE_SIGNALS``; default the estimated tilt, the left motor
  voltage and the link's round-trip time), each strip scaled to its range,
  redrawn every step of ``run_hardware_loop``.
"""

from __future__ import annotations

from collections import deque

import numpy as np
from pydrake.systems.framework import LeafSystem

from ..params import Params

__all__ = ["MeshcatControls"]

KEYS = (("faster", "ArrowUp"), ("slower", "ArrowDown"), ("left", "ArrowLeft"),
        ("right", "ArrowRight"), ("stop", "Space"))
#: Plotted by default: element names of ``hardware.run.HARDWARE_SIGNALS``.
DEFAULT_PLOTS = ("theta_hat", "voltage_left", "rtt_median_ms")
COLORS = ((1, 0, 0, 1), (0, 0, 1, 1), (0, 0.6, 0, 1), (0.8, 0.5, 0, 1))


def resolve_plots(names) -> list[tuple[str, str, int]]:
    """(element, signal, index) for each element name; ValueError naming the unknown one."""
    from .run import HARDWARE_SIGNALS

    out = []
    for name in names:
        found = [(name, signal, elements.index(name)) for signal, elements in HARDWARE_SIGNALS.items()
                 if name in elements]
        if not found:
            known = ", ".join(e for elements in HARDWARE_SIGNALS.values() for e in elements)
            raise ValueError(f"--plot: unknown signal {name!r}; choose from {known}")
        out.append(found[0])
    if len(out) > len(COLORS):
        raise ValueError(f"--plot: at most {len(COLORS)} signals")
    return out


class _CommandSource(LeafSystem):
    """command[4] = (theta_ref, position_ref, velocity_ref, yaw_rate) from the controls."""

    def __init__(self, controls: "MeshcatControls"):
        super().__init__()
        self._controls = controls
        self.DeclareVectorOutputPort("command", 4, self._calc)

    def _calc(self, context, output):
        output.SetFromVector(self._controls.command())


class MeshcatControls:
    """See the module docstring."""

    def __init__(self, params: Params, meshcat=None, window: float = 10.0, plots=DEFAULT_PLOTS):
        from pydrake.geometry import Box, Cylinder, Meshcat, Rgba

        self.meshcat = meshcat or Meshcat()
        m = self.meshcat
        m.AddSlider("theta_ref [deg]", -5.0, 5.0, 0.1, 0.0)
        m.AddSlider("velocity [m/s]", -0.5, 0.5, 0.01, 0.0)
        m.AddSlider("yaw rate [rad/s]", -2.0, 2.0, 0.05, 0.0)
        m.AddSlider("gain scale", 0.5, 1.5, 0.01, 1.0)
        for name, key in KEYS:
            m.AddButton(f"{name} ({key})", key)
        self._clicks = {name: 0 for name, _ in KEYS}
        self._velocity_keys, self._yaw_keys = 0.0, 0.0
        rp = params.robot
        self._r = rp.r
        m.SetObject("/robot/body", Box(0.04, 0.12, 2 * rp.l + 0.04), Rgba(0.2, 0.4, 0.8, 1))
        m.SetObject("/robot/wheel", Cylinder(rp.r, rp.track_width), Rgba(0.1, 0.1, 0.1, 1))
        self._l = rp.l
        self._history: deque = deque(maxlen=int(window / 0.05) + 1)
        self.source = _CommandSource(self)
        self._plots = resolve_plots(plots)

    def command(self) -> np.ndarray:
        m = self.meshcat
        for name, key in KEYS:
            clicks = m.GetButtonClicks(f"{name} ({key})")
            new, self._clicks[name] = clicks - self._clicks[name], clicks
            if new:
                if name == "faster":
                    self._velocity_keys += 0.05 * new
                elif name == "slower":
                    self._velocity_keys -= 0.05 * new
                elif name == "left":
                    self._yaw_keys += 0.25 * new
                elif name == "right":
                    self._yaw_keys -= 0.25 * new
                else:
                    self._velocity_keys = self._yaw_keys = 0.0
        return np.array([np.radians(m.GetSliderValue("theta_ref [deg]")), 0.0,
                         m.GetSliderValue("velocity [m/s]") + self._velocity_keys,
                         m.GetSliderValue("yaw rate [rad/s]") + self._yaw_keys])

    def make_on_step(self, loop):
        """The callback for ``run_hardware_loop``: gains, robot pose, live plots."""
        from pydrake.math import RigidTransform, RotationMatrix

        remote = loop.firmware is None  # the firmware runs on the robot: gains by PARAM_SET
        controller = (loop.interface if remote
                      else loop.firmware.diagram.GetSubsystemByName("controller"))
        # Gain sliders for a static row u = -K y (the whole law is D = -K); none for laws with
        # state (a delay memory, an observer, a filter), whose D alone is not the law.
        K0 = controller.nominal_gains if getattr(controller, "tunable", False) else np.zeros(0)
        names = [f"K[{i}]" for i in range(len(K0))]
        for name, k in zip(names, K0):
            lo, hi = sorted((0.0, 2.0 * float(k)))
            self.meshcat.AddSlider(name, lo, hi, max(abs(float(k)) / 100.0, 1e-6), float(k))
        applied = [None]

        def on_step(context):
            K = np.array([self.meshcat.GetSliderValue(n) for n in names])
            K *= self.meshcat.GetSliderValue("gain scale")
            if names and (applied[0] is None or not np.array_equal(K, applied[0])):
                if remote:
                    controller.set_gains(K)
                else:
                    controller.set_gains(controller.GetMyMutableContextFromRoot(context), K)
                applied[0] = K
            fw = loop.interface if remote else loop.firmware.diagram
            fw_ctx = fw.GetMyContextFromRoot(context)
            tilt = fw.GetOutputPort("tilt").Eval(fw_ctx)
            x_hat = fw.GetOutputPort("estimated_state").Eval(fw_ctx)
            theta, phi = float(tilt[0]), float(x_hat[0])
            p = self._r * (phi + theta)
            self.meshcat.SetTransform("/robot/wheel", RigidTransform([p, 0, self._r]))
            R = RotationMatrix.MakeYRotation(theta)
            self.meshcat.SetTransform("/robot/body", RigidTransform(
                R, [p, 0, self._r] + R.multiply([0, 0, self._l + 0.02])))
            values = {}
            for _, signal, _ in self._plots:
                if signal not in values:
                    values[signal] = self._evaluate(loop, signal, context)
            self._history.append((context.get_time(), values))
            self._draw_plots()

        return on_step

    @staticmethod
    def _evaluate(loop, signal: str, context) -> np.ndarray:
        if signal == "command":
            return loop.command.get_output_port().Eval(loop.command.GetMyContextFromRoot(context))
        if loop.firmware is None:  # everything else comes from the robot
            port = loop.interface.GetOutputPort(signal)
            return port.Eval(loop.interface.GetMyContextFromRoot(context))
        if signal in ("link_status", "link_stats"):
            port = loop.interface.GetOutputPort("status" if signal == "link_status" else signal)
            return port.Eval(loop.interface.GetMyContextFromRoot(context))
        fw = loop.firmware.diagram
        return fw.GetOutputPort(signal).Eval(fw.GetMyContextFromRoot(context))

    def _draw_plots(self) -> None:
        from pydrake.geometry import Rgba

        if len(self._history) < 2:
            return
        t = np.array([h[0] for h in self._history])
        for row, (label, name, index) in enumerate(self._plots):
            color = COLORS[row]
            y = np.array([float(h[1][name][index]) for h in self._history])
            y = np.nan_to_num(y)
            span = max(float(np.max(np.abs(y))), 1e-6)
            # a 1 m x 0.2 m strip per signal, 0.3 m behind the robot, scaled to its range
            pts = np.vstack([(t - t[-1]) / 10.0, np.full_like(t, 0.3),
                             0.5 + 0.3 * row + 0.1 * y / span])
            self.meshcat.SetLine(f"/plots/{row}_{label}", pts, 2.0, Rgba(*color))
