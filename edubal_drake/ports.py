"""The port layouts of station, firmware, interface and loggers, named once.

Every vector that crosses a system boundary is listed here by its element
names (SI units, radians), with a Drake ``namedview`` for named access::

    from edubal_drake.ports import TrueState
    x = TrueState(result.signals["true_state"][-1])
    x.theta, x.phi_left

The station (:mod:`edubal_drake.station`), the firmware, the hardware
interface, the emulator and the loggers read their sizes and element names
from here; like :mod:`edubal_drake.params` this module imports nothing of the
package but the parameters.
"""

from __future__ import annotations

from pydrake.common.containers import namedview

from .params import Params

__all__ = ["TRUE_STATE_NAMES", "COMMAND_NAMES", "STATUS_NAMES", "Y_NAMES", "ESTIMATED_STATE_NAMES",
           "TILT_NAMES", "WHEEL_NAMES", "AXES", "BUTTON_NAMES", "BUTTON_COUNT", "sensor_layout",
           "sensor_port_sizes", "firmware_input_sizes", "FIRMWARE_INPUTS", "battery_cell_names",
           "TrueState", "Command", "Status", "ControllerInput", "EstimatedState"]

#: Ground truth of the station (``true_state``).
TRUE_STATE_NAMES = (
    "x", "y", "yaw", "theta", "phi_left", "phi_right",
    "x_dot", "y_dot", "yaw_rate", "theta_dot", "phi_dot_left", "phi_dot_right",
    "axle_height", "roll",
)
#: The firmware's ``command`` input: (theta_ref [rad], position_ref [m], velocity_ref [m/s],
#: yaw_rate [rad/s]).
COMMAND_NAMES = ("theta_ref", "position_ref", "velocity_ref", "yaw_rate")
#: The supervisor's ``status`` output.
STATUS_NAMES = ("enabled", "mode", "fault_angle", "fault_slip", "fault_battery", "fault_sensor",
                "battery_warning", "enable_scale")
#: The controller's input y: the measured state minus the reference state.
Y_NAMES = ("phi", "phi_dot", "theta", "theta_dot")
#: The firmware's ``estimated_state`` output (phi from the arming origin, theta from theta_eq).
ESTIMATED_STATE_NAMES = ("phi_hat", "phi_dot_hat", "theta_dev_hat", "theta_dot_hat")
#: The firmware's ``tilt`` output (the tilt estimator's body pitch and rate).
TILT_NAMES = ("theta_hat", "theta_dot_hat_raw")
#: Per-wheel vectors (wheel_angle, motor_voltage, motor_current), left on +y.
WHEEL_NAMES = ("left", "right")
#: IMU axes.
AXES = ("x", "y", "z")
BUTTON_COUNT = 4
BUTTON_NAMES = tuple(f"button_{i + 1}" for i in range(BUTTON_COUNT))

TrueState = namedview("TrueState", TRUE_STATE_NAMES)
Command = namedview("Command", COMMAND_NAMES)
Status = namedview("Status", STATUS_NAMES)
ControllerInput = namedview("ControllerInput", Y_NAMES)
EstimatedState = namedview("EstimatedState", ESTIMATED_STATE_NAMES)


def battery_cell_names(params: Params) -> tuple[str, ...]:
    """``cell_1`` .. ``cell_n`` of the battery."""
    return tuple(f"cell_{i + 1}" for i in range(params.battery.cells))


def sensor_layout(params: Params) -> dict[str, tuple[str, ...]]:
    """The station's measured outputs (what a real robot reports too): name -> element names."""
    return {"wheel_angle": WHEEL_NAMES, "imu_accel": AXES, "imu_gyro": AXES,
            "battery_cell_voltage": battery_cell_names(params), "buttons": BUTTON_NAMES,
            "motor_current": WHEEL_NAMES}


def sensor_port_sizes(params: Params) -> dict[str, int]:
    """The station's measured outputs and their sizes."""
    return {name: len(names) for name, names in sensor_layout(params).items()}


#: The firmware's inputs, in order: the station's sensors it reads, then the command.
FIRMWARE_INPUTS = ("wheel_angle", "imu_accel", "imu_gyro", "battery_cell_voltage", "buttons",
                   "command")


def firmware_input_sizes(params: Params) -> dict[str, int]:
    """The firmware's input ports and their sizes."""
    sizes = sensor_port_sizes(params)
    return {name: (len(COMMAND_NAMES) if name == "command" else sizes[name])
            for name in FIRMWARE_INPUTS}
