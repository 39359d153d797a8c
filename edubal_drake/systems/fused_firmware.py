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
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, LeafSystem, ValueProducer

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
    What the robot tunes live is a numeric parameter of the context, as in the modular blocks:
    the kernel constants (PI gains, the complementary filter's blend), the law's ``D`` (the whole
    law of a static state feedback), the PID constants and the supervisor's constants
    (:meth:`gains`, :meth:`set_gains`, :meth:`pi_gains`, :meth:`set_pi_gains`,
    :meth:`set_time_constant`, :meth:`set_supervisor_constants`); ``A``, ``B``, ``C`` are fixed.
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
        # The tunable numbers, in the context (as built by default): one parameter vector of
        # the constants, D, PID, supervisor (one read a tick), and each one's slice of it.
        parts = (self._c, self._law[3], self._pid, self._sup)
        ends = np.cumsum([0] + [len(v) for v in parts])
        self._slices = tuple(slice(int(a), int(b)) for a, b in zip(ends[:-1], ends[1:]))
        self._tunables = self.DeclareNumericParameter(BasicVector(np.concatenate(
            [np.asarray(v, dtype=float) for v in parts]) if ends[-1] else np.zeros(0)))
        # An unrestricted update, like the modular blocks' (SampledBlock): it samples the
        # state the station's step at the same instant starts from.
        self.DeclarePeriodicUnrestrictedUpdateEvent(self._h, 0.0, self._update)
        # The tick at an untaken sample instant, computed once for the outputs and the update
        # that read it (as SampledBlock's): a cache entry on all of the context's sources.
        n = int(np.sum(self._sizes))
        self._fresh = self.DeclareCacheEntry(
            description="the firmware state after the tick at the context's time",
            value_producer=ValueProducer(allocate=lambda: AbstractValue.Make(BasicVector(n)),
                                         calc=self._calc_fresh),
            prerequisites_of_calc={self.all_sources_ticket()})
        self._out = np.zeros(sum(OUTPUT_SIZES.values()))
        self.DeclareVectorOutputPort("outputs", len(self._out), self._calc)

    @property
    def period(self) -> float:
        """The tick [s]."""
        return self._h

    def tuned(self, context) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The tunable numbers as set in ``context`` (read-only views): the kernel constants,
        the law's D, the PID constants, the supervisor's constants."""
        v = context.get_numeric_parameter(self._tunables).get_value()
        return tuple(v[s] for s in self._slices)

    def _tick(self, context, x):
        A, B, C, _ = self._law
        c, D, pid, sup = self.tuned(context)
        return firmware_tick(x, self._inputs.Eval(context), self._cells, c, self._sizes,
                             A, B, C, D, pid, sup)

    def _calc_fresh(self, context, value) -> None:
        x = context.get_discrete_state(self._state).get_value()
        value.get_mutable_value().SetFromVector(self._tick(context, x))

    def _ticked(self, context, stored) -> np.ndarray:
        """The state after this instant's tick: from the cache at an untaken instant."""
        if untaken(stored, context.get_time(), self._h):
            return self._fresh.Eval(context).get_value()
        return self._tick(context, stored)

    def _update(self, context, state):
        x = context.get_discrete_state(self._state).get_value()
        state.get_mutable_discrete_state().get_mutable_vector(self._state).SetFromVector(
            self._ticked(context, x))

    def _calc(self, context, output):
        stored = context.get_discrete_state(self._state).get_value()
        x = self._fresh.Eval(context).get_value() if untaken(stored, context.get_time(),
                                                              self._h) else stored
        # (the soft start is also in the supervisor's constants; no table entry writes it, and
        # the modular firmware reads its own, so the kernel constants' copy is the one used)
        soft = context.get_numeric_parameter(self._tunables).GetAtIndex(_SOFT)  # (constants first)
        output.SetFromVector(firmware_outputs(x, stored, self._sizes, soft, self._out))

    # -- live tuning: what the robot's parameter table writes (hardware.robot_params) --------
    @property
    def tunable(self) -> bool:
        """True for a static LTI row on y (no state): only then is ``D = -K`` the whole law."""
        return (int(self._c[_LAW]) == LAW_LTI and self._law[0].shape[0] == 0
                and self._law[3].size == 4)

    @property
    def nominal_gains(self) -> np.ndarray:
        """K = -D of the law as built."""
        return -self._law[3].copy()

    @property
    def complementary(self) -> bool:
        """True when the tilt filter is the complementary filter (its time constant tunes)."""
        return self._c[_KALMAN] == 0.0

    def _write(self, context, which: int, values: np.ndarray) -> None:
        part = self._slices[which]
        values = np.asarray(values, dtype=float).ravel()
        if values.size != part.stop - part.start:
            raise ValueError(f"tunable part {which}: {values.size} values for "
                             f"{part.stop - part.start}")
        vector = context.get_numeric_parameter(self._tunables).get_value().copy()
        vector[part] = values
        context.get_mutable_numeric_parameter(self._tunables).SetFromVector(vector)

    def gains(self, context) -> np.ndarray:
        """K = -D as set in ``context`` (this system's own)."""
        return -self.tuned(context)[1].copy()

    def set_gains(self, context, K) -> None:
        """Replace K = -D in ``context`` (this system's own)."""
        K = np.asarray(K, dtype=float).ravel()
        if K.shape != self._law[3].shape or not np.all(np.isfinite(K)):
            raise ValueError(f"controller gains: expected {self._law[3].size} finite values")
        self._write(context, 1, -K)

    def pi_gains(self, context) -> tuple[float, float]:
        """The wheel-speed PI's (kp, ki) as set in ``context``."""
        c = self.tuned(context)[0]
        return float(c[_KP]), float(c[_KI])

    def set_pi_gains(self, context, kp: float, ki: float) -> None:
        """Replace the PI's (kp, ki) in ``context``."""
        c = self.tuned(context)[0].copy()
        c[_KP], c[_KI] = kp, ki
        self._write(context, 0, c)

    def set_time_constant(self, context, time_constant: float) -> None:
        """Replace the complementary filter's cross-over time constant T [s] in ``context``
        (its blend T / (T + h), h the filter's period, as the modular filter)."""
        if not self.complementary:
            raise ValueError("tilt time constant: only the complementary filter has one")
        c = self.tuned(context)[0].copy()
        c[_TILT_A] = time_constant / (time_constant + c[_TILT_H])
        self._write(context, 0, c)

    def set_supervisor_constants(self, context, constants) -> None:
        """Replace the supervisor's kernel constants in ``context`` with those of another
        supervisor of the same layout (``SafetySupervisor.constants()``)."""
        constants = np.asarray(constants, dtype=float)
        if constants.shape != self._sup.shape:
            raise ValueError(f"supervisor constants: expected {self._sup.size} values")
        self._write(context, 3, constants)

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
