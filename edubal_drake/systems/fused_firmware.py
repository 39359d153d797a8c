"""The firmware in one sampled block: odometry, tilt filter, controller chain, PI, supervisor.

:func:`edubal_drake.firmware.make_firmware` builds the firmware from one
Drake system per block (the *modular* firmware, the reference, and the one the
hardware loop runs). This block runs the same kernels (the functions the
modular blocks call) in the interrupt's order at every PI tick, in one Python
call:

1. odometry from the encoder angles, the tilt filter (every ``imu_every``
   ticks), and, every ``control_every`` ticks, the controller's inputs, the
   law (LTI or PID) and the compute delay, all with the supervisor's enable of
   the previous tick;
2. the per-wheel speed references (yaw mixing) and the PI voltages;
3. the supervisor's sample from this tick's estimates.

Like a :class:`~edubal_drake.systems.sampled.SampledBlock` (period: the PI
period) its outputs at a sample instant not yet taken are computed afresh,
so they are those of that sample, as in the modular diagram; the state counts
the samples taken. The status output is that of the supervisor state in the
context, as the modular supervisor's (its output is its discrete state, which
samples after the other blocks at an instant).
"""

from __future__ import annotations

import numpy as np
from numba import njit
from pydrake.systems.framework import BasicVector, LeafSystem

from .controllers import delay_step, inputs_step, lti_step, pid_step
from .estimators import complementary_step, kalman_step, odometry_output, odometry_step
from .pi import pi_step
from .supervisor import enable_scale, supervisor_status, supervisor_step

__all__ = ["FusedFirmware", "LAW_LTI", "LAW_PID", "OUTPUT_SIZES", "BLOCK_ORDER", "law_of"]

#: Law kinds the block runs.
LAW_LTI, LAW_PID = 0, 1
#: The blocks of the state, in order (a tick counter follows them).
BLOCK_ORDER = ("odometry", "tilt", "supervisor", "inputs", "law", "delay", "pi")
#: The ``outputs`` port, in order: name -> size.
OUTPUT_SIZES = {"motor_voltage": 2, "status": 8, "estimated_state": 4, "tilt": 2,
                "wheel_speed_ref": 1}
# Constants layout.
(_H, _BETA_ODO, _KALMAN, _TILT_H, _TILT_A, _L0, _L1, _CTRL_PERIOD, _THETA_EQ, _R, _KP, _KI,
 _VLIMIT, _YAW, _SOFT, _IMU_EVERY, _CTRL_EVERY, _LAW) = range(18)


@njit(cache=True)
def firmware_tick(x, inputs, cells, c, sizes, A, B, C, D, pid_c, sup_c):
    """One PI tick of the firmware from block state ``x`` (layout by ``sizes``: odometry,
    tilt filter, supervisor, controller inputs, law, delay, PI, tick) and
    ``inputs`` (wheel_angle 2, imu_accel 3, imu_gyro 3, cells, buttons 4, command 4)."""
    x = x.copy()
    starts = np.zeros(sizes.shape[0] + 1, dtype=np.int64)
    for i in range(sizes.shape[0]):
        starts[i + 1] = starts[i] + sizes[i]
    odo = x[starts[0]:starts[1]]
    tilt = x[starts[1]:starts[2]]
    sup = x[starts[2]:starts[3]]
    ci = x[starts[3]:starts[4]]
    law = x[starts[4]:starts[5]]
    delay = x[starts[5]:starts[6]]
    pi = x[starts[6]:starts[7]]
    k = int(x[starts[7]])
    angle = inputs[0:2]
    accel = inputs[2:5]
    gyro = inputs[5:8]
    battery = inputs[8:8 + cells]
    buttons = inputs[8 + cells:12 + cells]
    command = inputs[12 + cells:16 + cells]

    enable = enable_scale(sup, c[_SOFT])
    odo[:] = odometry_step(odo, angle, c[_H], c[_BETA_ODO])
    wheel = odometry_output(odo, np.zeros(6))
    if k % int(c[_IMU_EVERY]) == 0:
        if c[_KALMAN] != 0.0:
            tilt[:] = kalman_step(tilt, accel, gyro[1], c[_TILT_H], c[_L0], c[_L1])
        else:
            tilt[:] = complementary_step(tilt, accel, gyro[1], c[_TILT_H], c[_TILT_A])
    n_tilt = tilt.shape[0]
    estimate = tilt[n_tilt - 2:n_tilt]
    if k % int(c[_CTRL_EVERY]) == 0:
        ci[:] = inputs_step(ci, wheel, estimate, command, enable, c[_CTRL_PERIOD], c[_THETA_EQ],
                            c[_R])
        if int(c[_LAW]) == LAW_PID:
            law[:] = pid_step(law, ci[0:4], enable, pid_c)
        else:
            if D.shape[0] == 8:
                y = np.concatenate((ci[0:4], command))
            else:
                y = ci[0:4].copy()
            law[:] = lti_step(law, y, A, B, C, D, enable)
        delay[:] = delay_step(delay, law[0], enable)
    u = delay[0]
    refs = np.array([u - c[_YAW] * command[3], u + c[_YAW] * command[3]])
    pi[:] = pi_step(pi, refs, wheel[3:5], enable, c[_KP], c[_KI], c[_H], c[_VLIMIT])
    sup[:] = supervisor_step(sup, estimate, wheel, accel, battery, buttons, sup_c)
    x[starts[7]] = k + 1
    return x


@njit(cache=True)
def untaken(x, t, h):
    """True when time ``t`` is a sample instant whose sample state ``x`` has not taken."""
    k = round(t / h)
    return abs(t - k * h) <= 1e-9 * max(1.0, abs(t)) and k == int(x[x.shape[0] - 1])


@njit(cache=True)
def firmware_outputs(x, stored, sizes, soft_start_time, out):
    """The ``outputs`` port (:data:`OUTPUT_SIZES`) into ``out``: the blocks' outputs of block
    state ``x`` (the present sample's), the status of the supervisor state in ``stored`` (the
    context's: the modular supervisor's output is its state, sampled after the other blocks)."""
    starts = np.zeros(sizes.shape[0] + 1, dtype=np.int64)
    for i in range(sizes.shape[0]):
        starts[i + 1] = starts[i] + sizes[i]
    out[0:2] = x[starts[6] + 2:starts[6] + 4]
    supervisor_status(stored[starts[2]:starts[3]], soft_start_time, out[2:10])
    out[10:14] = x[starts[3] + 4:starts[3] + 8]
    out[14:16] = x[starts[2] - 2:starts[2]]
    out[16] = x[starts[5]]
    return out


def law_of(system):
    """(kind, (A, B, C, D), PID constants) of a modular law system, or None if it cannot fuse."""
    from .controllers import LtiController, PidController

    if type(system) is LtiController:
        A, B, C, D = system.matrices
        return LAW_LTI, (A, B, C.ravel(), D.ravel()), np.zeros(10)
    if type(system) is PidController:
        return LAW_PID, (np.zeros((0, 0)), np.zeros((0, 4)), np.zeros(0), np.zeros(4)), \
            system.constants()
    return None


def _initial(block) -> np.ndarray:
    return block.stored_state(block.CreateDefaultContext())


class FusedFirmware(LeafSystem):
    """The whole firmware as one zero-latency sampled block (see the module docstring).

    Parameters
    ----------
    period : float
        The PI period [s]: one tick.
    blocks : dict
        Initial states of the blocks by name (``odometry``, ``tilt``, ``supervisor``,
        ``inputs``, ``law``, ``delay``, ``pi``), as the modular blocks start.
    constants : array
        The kernel constants (see :meth:`from_blocks`).
    law : tuple
        (A, B, C row, D row) of an LTI law; ``pid_constants`` for a PID law.
    supervisor_constants : array
        :meth:`~edubal_drake.systems.supervisor.SafetySupervisor.constants`.
    cells : int
        Battery cells (size of that input).

    Input port: ``inputs`` [16 + cells]. Output port: ``outputs`` [17] (:data:`OUTPUT_SIZES`).
    The law's matrices are fixed when it is built: live gain tuning (``LtiController.set_gains``)
    needs the modular firmware, which the hardware loop runs.
    """

    def __init__(self, period: float, blocks: dict, constants: np.ndarray, law: tuple,
                 pid_constants: np.ndarray, supervisor_constants: np.ndarray, cells: int):
        super().__init__()
        parts = [np.asarray(blocks[name], dtype=float) for name in BLOCK_ORDER]
        parts.append(np.zeros(1))  # the samples taken
        self._sizes = np.array([len(p) for p in parts], dtype=np.int64)
        self._h = float(period)
        self._c = np.asarray(constants, dtype=float)
        A, B, C, D = law
        self._law = (np.ascontiguousarray(A, dtype=float), np.ascontiguousarray(B, dtype=float),
                     np.ascontiguousarray(C, dtype=float).ravel(),
                     np.ascontiguousarray(D, dtype=float).ravel())
        self._pid = np.asarray(pid_constants, dtype=float)
        self._sup = np.asarray(supervisor_constants, dtype=float)
        self._cells = int(cells)
        self._inputs = self.DeclareVectorInputPort("inputs", 16 + self._cells)
        self._state = self.DeclareDiscreteState(BasicVector(np.concatenate(parts)))
        # An unrestricted update, like the modular blocks' (SampledBlock): it samples the
        # state the station's step at the same instant starts from.
        self.DeclarePeriodicUnrestrictedUpdateEvent(self._h, 0.0, self._update)
        self._out = np.zeros(sum(OUTPUT_SIZES.values()))
        self.DeclareVectorOutputPort("outputs", len(self._out), self._calc)

    @property
    def period(self) -> float:
        """The tick [s]."""
        return self._h

    def _tick(self, context, x):
        A, B, C, D = self._law
        return firmware_tick(x, self._inputs.Eval(context), self._cells, self._c, self._sizes,
                             A, B, C, D, self._pid, self._sup)

    def _update(self, context, state):
        x = context.get_discrete_state(self._state).get_value()
        state.get_mutable_discrete_state().get_mutable_vector(self._state).SetFromVector(
            self._tick(context, x))

    def _calc(self, context, output):
        stored = context.get_discrete_state(self._state).get_value()
        x = self._tick(context, stored) if untaken(stored, context.get_time(), self._h) else stored
        output.SetFromVector(firmware_outputs(x, stored, self._sizes, self._c[_SOFT], self._out))

    @classmethod
    def from_blocks(cls, blocks: dict, yaw_gain: float, cells: int, **options) -> FusedFirmware:
        """The fused block of the modular blocks ``blocks`` (by their names in the firmware
        diagram), with their constants and initial states; ``options`` go to the constructor
        (a subclass's own)."""
        from .estimators import KalmanTiltFilter

        odometry, tilt, supervisor = blocks["odometry"], blocks["tilt_estimator"], blocks["supervisor"]
        inputs, law, delay, pi = (blocks[n] for n in ("controller_inputs", "controller",
                                                       "compute_delay", "wheel_speed_pi"))
        kind, matrices, pid_constants = law_of(law)
        kalman = isinstance(tilt, KalmanTiltFilter)
        h = pi.period
        constants = np.zeros(18)
        constants[[_H, _BETA_ODO, _KALMAN, _TILT_H, _CTRL_PERIOD, _THETA_EQ, _R]] = [
            h, odometry._beta, 1.0 if kalman else 0.0, tilt.period, inputs.period,
            inputs._theta_eq, inputs._r]
        if kalman:
            constants[_L0], constants[_L1] = tilt._L
        else:
            constants[_TILT_A] = tilt._a
        constants[[_KP, _KI, _VLIMIT, _YAW, _SOFT, _IMU_EVERY, _CTRL_EVERY, _LAW]] = [
            pi._kp, pi._ki, pi._limit, yaw_gain, supervisor._p.soft_start_time,
            round(tilt.period / h), round(inputs.period / h), kind]
        states = {"odometry": _initial(odometry), "tilt": _initial(tilt),
                  "supervisor": supervisor.initial_state(), "inputs": _initial(inputs),
                  "law": _initial(law), "delay": _initial(delay), "pi": _initial(pi)}
        return cls(h, states, constants, matrices, pid_constants, supervisor.constants(), cells,
                   **options)
