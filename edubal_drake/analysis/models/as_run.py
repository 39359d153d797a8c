"""The loop as it runs: a linear, lifted, multi-rate model of station + firmware at upright.

The idealized model of the paper (first-order servo, exact states, the
controller's own sample rate only) is not the loop the robot runs. This
module builds, at the upright equilibrium, the linear model of what runs:

* the **plant**: the station's own continuous rolling dynamics (derived from
  the URDF's ``MultibodyPlant``: mass matrix with the reflected rotor inertia,
  gravity, the back-EMF joint damping, rolling without slip eliminated
  exactly), linearized by Drake's ``Linearize``; driven by the motor
  torque ``(k / R) U`` of the voltage the PI loops hold over each period
  (exact zero-order-hold sampling, the back-EMF stays continuous);
* the **sensors**: encoders (the wheel angle), the gyro (the pitch rate),
  the accelerometer (specific force at the IMU, from the plant's Jacobians)
  through the IMU's digital low-pass filter, as the station models them;
* the **firmware**: every block that runs on the robot - odometry (speed
  filter), tilt estimator, the controller with its compute delay, the two PI
  wheel loops - each linearized from its own sample function (the code the
  simulation runs, by central differences), at its own rate.

The blocks act within their sample in data-flow order
(:mod:`edubal_drake.systems.sampled`), as in the station. The multi-rate
system is *lifted* to the controller frame: one frame is
``N`` fast samples (the PI/IMU period) and one controller sample, so the
frame-to-frame map is linear time-invariant.

What is left out, because it is off at the equilibrium or not linear:
voltage saturation, the supervisor (enabled, no fault), gearbox backlash,
encoder quantization, sensor noise and gyro bias, the battery (full voltage).

A loop is *broken* at a signal (:data:`BREAK_POINTS`): the signal computed
upstream is the output, the value used downstream the input, over one frame
(``N`` samples for a fast signal, one for a controller signal). The margin
functions of :mod:`edubal_drake.analysis.margins` take the result.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ...controllers.linearization import law_as_lti, sampled_law_block
from ...params import Params
from ...systems.linear_block import LinearBlock, linear_block, linearize_block

__all__ = ["BREAK_POINTS", "BrokenLoop", "AsRunModel", "RollingPlantModel", "rolling_plant_model",
           "linearize_block", "as_run_model", "IdealLimitModel", "ideal_limit_model",
           "IdealModel", "ideal_model", "samples_per_frame", "law_as_lti", "MULTILOOP_CUT"]

#: Loop-breaking points of the as-run model: name -> (signal, fast?).
BREAK_POINTS = {
    "plant input": "both motor voltages (common mode) [V], at the PI rate",
    "controller output": "the wheel-speed reference u [rad/s], at the controller rate",
    "sensor phi": "the wheel angle phi the controller reads [rad]",
    "sensor phi_dot": "the wheel speed phi_dot the controller reads [rad/s]",
    "sensor theta": "the tilt theta - theta_eq the controller reads [rad]",
    "sensor theta_dot": "the tilt rate theta_dot the controller reads [rad/s]",
}
_SENSOR_INDEX = {"sensor phi": 0, "sensor phi_dot": 1, "sensor theta": 2, "sensor theta_dot": 3}
#: The multi-loop cut: all four signals the controller reads, at once (4 channels).
MULTILOOP_CUT = "sensors"


@dataclass
class BrokenLoop:
    """A loop broken at one point, lifted to the frame: x+ = A x + B w, s = C x + D w.

    ``w`` is the value used downstream of the cut, ``s`` the value computed
    upstream; the loop is closed by ``w = s``. The loop transfer function in
    the negative-feedback convention is ``L = -(C (zI - A)^-1 B + D)``.
    ``dt`` is the frame period [s] (0 for a continuous loop), ``samples`` the
    number of samples of the cut signal per frame.
    """

    name: str
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    dt: float
    samples: int = 1
    sample_period: float = 0.0

    def to_control(self):
        """The loop transfer function L (negative feedback) as a python-control ``StateSpace``."""
        import control

        return control.ss(self.A, self.B, -self.C, -self.D, self.dt if self.dt else 0)

    def to_drake(self):
        """The loop transfer function L (negative feedback) as a Drake ``LinearSystem``."""
        from pydrake.systems.primitives import LinearSystem

        return LinearSystem(self.A, self.B, -self.C, -self.D, self.dt)


@dataclass
class RollingPlantModel:
    """The station's rolling plant linearized at upright (Drake ``Linearize`` of its dynamics).

    Attributes
    ----------
    A, B : arrays
        s_dot = A s + B tau, s = (phi, theta, phi_dot, theta_dot) with theta
        from the equilibrium; tau is the total voltage-driven motor torque
        [N m] on the motor joint (the back-EMF is in A).
    accel_C, accel_D : arrays (3, 4), (3,)
        Specific force at the IMU in its frame: d f = accel_C ds + accel_D tau [m/s^2].
    gyro_C : array (3, 4)
        Angular velocity of the IMU frame: d w = gyro_C ds [rad/s].
    torque_per_volt : float
        k / R of one motor [N m/V].
    """

    A: np.ndarray
    B: np.ndarray
    accel_C: np.ndarray
    accel_D: np.ndarray
    gyro_C: np.ndarray
    torque_per_volt: float


def rolling_plant_model(params: Params, method: str = "kernels") -> RollingPlantModel:
    """The station's rolling dynamics linearized at rest at the equilibrium tilt.

    ``method="kernels"`` (default, about 2 ms): the symbolic Jacobians of the plant's parametric
    equations (:mod:`edubal_drake.rolling_kernel`, derived from the same ``MultibodyPlant`` as
    the simulated system) evaluated for this robot. ``method="drake"``: Drake's ``Linearize``
    of the simulated system (:func:`edubal_drake.rolling.make_rolling_dynamics`) and the symbolic
    accelerometer Jacobian of the numeric plant (tests compare the two).
    """
    from ...systems.motor import motor_constants

    c = motor_constants(params.motor, params.robot.wheel_inertia)
    s0 = np.array([0.0, params.robot.equilibrium_tilt, 0.0, 0.0])
    u0 = np.zeros(6)
    if method == "drake":
        from pydrake.systems.primitives import Linearize

        from ...rolling import ROLLING_OUTPUTS, make_rolling_dynamics

        dyn = make_rolling_dynamics(params)
        system = dyn.system
        context = system.CreateDefaultContext()
        context.SetContinuousState(s0)
        system.get_input_port().FixValue(context, u0)
        lin = Linearize(system, context)
        gyro = [ROLLING_OUTPUTS.index(n) for n in ("gyro_x", "gyro_y", "gyro_z")]
        J = dyn.accelerometer_jacobian(s0, u0)
        return RollingPlantModel(np.asarray(lin.A()), np.asarray(lin.B())[:, :1], J[:, :4],
                                 J[:, 4], np.asarray(lin.C())[gyro], c.k / c.R)
    if method != "kernels":
        raise ValueError(f"method: {method!r}; use 'kernels' or 'drake'")
    from ...rolling import rolling_parameters
    from ...rolling_kernel import kernels

    k, p = kernels(), rolling_parameters(params)
    Ja = k.acceleration_jacobian(s0, u0, p, np.zeros(20)).reshape(2, 10)
    A = np.zeros((4, 4))
    A[0:2, 2:4] = np.eye(2)
    A[2:4] = Ja[:, :4]
    B = np.zeros((4, 1))
    B[2:4, 0] = Ja[:, 4]
    a0 = k.acceleration(s0, u0, p, np.zeros(2))
    Jf = k.specific_force_jacobian(s0, a0, p, np.zeros(18)).reshape(3, 6)
    # The chain rule through the acceleration: df/ds + df/da (da/ds, da/du).
    J = Jf[:, 4:6] @ Ja
    J[:, :4] += Jf[:, :4]
    gyro_C = k.gyro_jacobian(s0, p, np.zeros(12)).reshape(3, 4)
    return RollingPlantModel(A, B, J[:, :4], J[:, 4], gyro_C, c.k / c.R)


def _common_mode(pi: LinearBlock) -> LinearBlock:
    """The two wheels' PI loops with equal inputs, as one loop: the mean of each state pair.

    The rolling plant has one wheel coordinate, so both PI loops see the same
    speed and reference; their difference is an integrator nothing drives or
    sees (the yaw mode of the real robot), left out.
    """
    n = len(pi.A) // 2
    T = np.kron(np.eye(n), [[0.5, 0.5]])    # pairs (left, right) -> mean
    E = np.kron(np.eye(n), [[1.0], [1.0]])  # mean -> both
    both = np.array([[1.0], [1.0]])
    return LinearBlock(T @ pi.A @ E, {k: T @ B @ both for k, B in pi.B.items()},
                        {k: np.full((1, 2), 0.5) @ S @ E for k, S in pi.S.items()})


class _LiftedLoop:
    """A multi-rate loop lifted to its frame: subclasses define ``frame`` and the sizes."""

    points: tuple = tuple(BREAK_POINTS)

    def closed_loop(self) -> np.ndarray:
        """Frame map X+ = F X of the closed loop (no cut)."""
        n = self.state_size
        return np.column_stack([self.frame(e)[0] for e in np.eye(n)])

    def broken(self, cut: str) -> BrokenLoop:
        """The loop broken at ``cut`` (one of :attr:`points`), lifted to the frame."""
        if cut not in self.points and cut != MULTILOOP_CUT:
            raise ValueError(f"loop-breaking point {cut!r}: use one of {', '.join(self.points)}")
        fast = cut.startswith("plant input")
        m = self.samples_per_frame if fast else (4 if cut == MULTILOOP_CUT else 1)
        n = self.state_size
        cols_x = [self.frame(e, np.zeros(m), cut) for e in np.eye(n)]
        cols_w = [self.frame(np.zeros(n), e, cut) for e in np.eye(m)]
        A = np.column_stack([c[0] for c in cols_x])
        C = np.column_stack([c[1] for c in cols_x])
        B = np.column_stack([c[0] for c in cols_w])
        D = np.column_stack([c[1] for c in cols_w])
        return BrokenLoop(cut, A, B, C, D, self.frame_period, m,
                          self.fast_period if fast else self.frame_period)


def _cutter(cut, W, S):
    """``cut_here(name, value)``: at the cut, record the upstream value, return the next of W."""
    w = iter(np.asarray(W, dtype=float).ravel() if W is not None else [])

    def cut_here(name, value):
        if cut != name:
            return value
        S.append(value)
        return next(w)

    return cut_here


def _controller_inputs(cut, wheel, tilt, cut_here):
    """The controller's inputs with a sensor cut applied: (phi, phi_dot) = wheel[0:2], tilt."""
    if cut not in _SENSOR_INDEX and cut != MULTILOOP_CUT:
        return wheel, tilt
    wheel, tilt = wheel.copy(), tilt.copy()
    for name, i in _SENSOR_INDEX.items():
        if cut in (name, MULTILOOP_CUT):
            signal, index = (wheel, i) if i < 2 else (tilt, i - 2)
            signal[index] = cut_here(cut, signal[index])
    return wheel, tilt


@dataclass
class AsRunModel(_LiftedLoop):
    """The lifted linear model of the loop as it runs (see the module docstring).

    Build it with :func:`as_run_model`; :meth:`broken` gives the loop broken
    at a point, :meth:`closed_loop` the frame map of the closed loop.
    """

    plant: RollingPlantModel
    fast_period: float
    samples_per_frame: int
    Phi: np.ndarray
    Gamma: np.ndarray
    beta: float
    odometry: LinearBlock
    tilt: LinearBlock
    controller: LinearBlock
    pi: LinearBlock
    info: dict = field(default_factory=dict)

    @property
    def frame_period(self) -> float:
        """Controller period [s]."""
        return self.fast_period * self.samples_per_frame

    def with_plant(self, params: Params) -> "AsRunModel":
        """The same firmware (every block, the PI gains, the controller) on the plant of ``params``.

        What runs when the robot differs from the one the firmware was designed for: only the
        rolling plant (mass, geometry, gravity, motor) is rebuilt from ``params``.
        """
        import dataclasses

        pm, Phi, Gamma = _plant_frame(params, self.fast_period)
        return dataclasses.replace(self, plant=pm, Phi=Phi, Gamma=Gamma)

    def _sizes(self):
        return [4, 3, self.odometry.size, self.tilt.size, self.controller.size, self.pi.size, 1]

    @property
    def state_size(self) -> int:
        """Size of the frame state: plant, IMU filter, odometry, tilt, controller, PI, last voltage."""
        return int(sum(self._sizes()))

    def _split(self, X):
        out, k = [], 0
        for n in self._sizes():
            out.append(X[k:k + n])
            k += n
        return out

    def frame(self, X: np.ndarray, W: np.ndarray | None = None, cut: str | None = None):
        """One controller frame of the linear loop from frame state ``X``.

        With a ``cut``, the signal at that point is replaced downstream by the
        entries of ``W`` (one per sample of the cut in the frame) and its
        upstream values are returned as ``S``; returns ``(X_next, S)``.
        """
        xp, dl, zo, zt, zc, zp, v_prev = self._split(np.asarray(X, dtype=float))
        pm = self.plant
        S = []
        cut_here = _cutter(cut, W, S)
        for k in range(self.samples_per_frame):  # k = 0 is the controller's sample
            enc = np.full(2, xp[0])
            gyro = pm.gyro_C @ xp
            zo = self.odometry.step(zo, wheel_angle=enc)
            wheel = self.odometry.out("wheel", zo)
            zt = self.tilt.step(zt, imu_accel=dl, imu_gyro=gyro)
            tilt = self.tilt.out("tilt", zt)
            if k == 0:  # the controller's sample
                wheel, tilt = _controller_inputs(cut, wheel, tilt, cut_here)
                zc = self.controller.step(zc, wheel=wheel, tilt=tilt)
                u = self.controller.out("wheel_speed_ref", zc)
                u_held = np.atleast_1d(cut_here("controller output", u))
            # The two PI loops in common mode (the rolling plant has one wheel coordinate).
            zp = self.pi.step(zp, wheel_speed_ref=u_held, wheel_speed=0.5 * (wheel[3:4] + wheel[4:5]))
            v = self.pi.out("motor_voltage", zp)
            if cut == "plant input":
                v = np.array([cut_here(cut, v[0])])
            tau = 2 * pm.torque_per_volt * v[0]
            # The IMU filter samples the specific force at the sample instant, with the
            # acceleration of the voltage held up to it (the previous sample's).
            f = pm.accel_C @ xp + pm.accel_D * (2 * pm.torque_per_volt * v_prev[0])
            dl = self.beta * dl + (1 - self.beta) * f
            xp = self.Phi @ xp + self.Gamma[:, 0] * tau
            v_prev = v
        X_next = np.concatenate([xp, dl, zo, zt, zc, zp, v])
        return X_next, np.array(S)

#: The most PI samples a controller sample the lifted model takes: its frame and every cut at
#: the plant input grow with them (the paper's loop has 5; 100 is a 10 Hz law on a 1 kHz PI).
MAX_SAMPLES_PER_FRAME = 100


def samples_per_frame(params: Params, controller_period: float) -> int:
    """PI samples per controller sample; ValueError naming the key when the rates do not nest.

    The lifted model needs the IMU at the PI rate and a controller period that is a whole
    number of PI periods.
    """
    h = 1.0 / params.firmware.pi_rate_hz
    if not math.isclose(h, 1.0 / params.sensors.imu_rate_hz, rel_tol=1e-9):
        raise ValueError("sensors.imu_rate_hz: the as-run model needs the IMU at the PI rate "
                         f"({params.firmware.pi_rate_hz:g} Hz); set both equal")
    n = controller_period / h
    if abs(n - round(n)) > 1e-9 or round(n) < 1:
        raise ValueError(f"controller.rate_hz: the controller period must be a whole number of PI "
                         f"periods ({h * 1e3:g} ms) for the as-run model; use e.g. "
                         f"{params.firmware.pi_rate_hz / max(1, round(n)):g} Hz")
    if round(n) > MAX_SAMPLES_PER_FRAME:
        raise ValueError(f"controller.rate_hz: the as-run model would lift {round(n)} PI samples a "
                         f"controller sample (at most {MAX_SAMPLES_PER_FRAME}); use at least "
                         f"{params.firmware.pi_rate_hz / MAX_SAMPLES_PER_FRAME:g} Hz, or a slower "
                         "firmware.pi_rate_hz")
    return int(round(n))


def _plant_frame(params: Params, h: float):
    """The rolling plant linearized and sampled exactly over one PI period: (model, Phi, Gamma)."""
    from scipy.linalg import expm

    pm = rolling_plant_model(params)
    M = np.zeros((5, 5))
    M[:4, :4], M[:4, 4:] = pm.A * h, pm.B * h
    E = expm(M)
    return pm, E[:4, :4], E[:4, 4:]


def as_run_model(params: Params, controller, pi_gains: tuple[float, float] | None = None) -> AsRunModel:
    """The as-run model of ``params`` with the firmware's ``controller``.

    Parameters
    ----------
    params : Params
    controller : DesignedController
        The controller the firmware runs (:func:`~edubal_drake.controllers.design_controller`).
    pi_gains : (kp, ki), optional
        The wheel-speed PI gains (default: :func:`~edubal_drake.design.motor_pi_gains`).
    """

    from ...design import motor_pi_gains
    from ...systems.estimators import ComplementaryFilter, KalmanTiltFilter, WheelOdometry, kalman_tilt_gain
    from ...systems.pi import WheelSpeedPi

    fw, rp = params.firmware, params.robot
    h = 1.0 / fw.pi_rate_hz
    imu_h = 1.0 / params.sensors.imu_rate_hz
    n_frame = samples_per_frame(params, controller.period)
    kp, ki = motor_pi_gains(params) if pi_gains is None else pi_gains
    code = _FirmwareCode.of(params, controller, (kp, ki))
    pm, Phi, Gamma = _plant_frame(params, h)
    g = rp.g
    theta_eq = rp.equilibrium_tilt
    accel0 = np.array([-g * math.sin(theta_eq), 0.0, g * math.cos(theta_eq)])

    odometry = linear_block(code.block(WheelOdometry(h, fw.speed_filter_hz), "odometry"),
                             {"wheel_angle": np.zeros(2)},
                             {"wheel": lambda x: np.array([np.mean(x[0:2]), np.mean(x[2:4]), x[4],
                                                           x[2], x[3], 0.0])}, eps=code.eps)
    if fw.estimator == "complementary":
        tilt_sys = ComplementaryFilter(h, fw.complementary_time_constant, theta_eq)
    else:
        L = kalman_tilt_gain(h, fw.kalman_gyro_noise, fw.kalman_bias_walk, fw.kalman_accel_angle_noise)
        tilt_sys = KalmanTiltFilter(h, L, theta_eq)
    n_tilt = tilt_sys.block_state_size - 2
    tilt = linear_block(code.block(tilt_sys, "tilt"),
                         {"imu_accel": accel0, "imu_gyro": np.zeros(3)},
                         {"tilt": lambda x: x[n_tilt:]}, eps=code.eps)
    chain = _controller_block(params, controller, code)
    pi = _common_mode(linear_block(
        code.block(WheelSpeedPi(kp, ki, h, params.motor.voltage_limit), "pi"),
        {"wheel_speed_ref": np.zeros(2), "wheel_speed": np.zeros(2), "enable": np.ones(1)},
        {"motor_voltage": lambda x: x[2:4]}, fixed=("enable",), eps=code.eps))
    beta = math.exp(-2 * math.pi * params.sensors.accel_filter_hz * imu_h)
    return AsRunModel(pm, h, n_frame, Phi, Gamma, beta, odometry, tilt, chain, pi,
                      info={"pi_gains": (kp, ki), "delay_samples": controller.delay_samples,
                            "firmware_code": code.code})


@dataclass
class IdealLimitModel(_LiftedLoop):
    """The as-run frame with the PI loop, the motors, the filters and the 1 kHz pipeline made ideal.

    The plant is the paper's servo model (first-order servo, paper coordinates), the controller
    reads the exact states, the same lifted frame and the same linearized controller block as
    :class:`AsRunModel`. Its loops must equal those of the ideal model
    (:func:`~edubal_drake.analysis.margins.ideal_loops`): ``controller output`` is the ideal
    model's plant input.
    """

    fast_period: float
    samples_per_frame: int
    Phi: np.ndarray
    Gamma: np.ndarray
    controller: LinearBlock
    points: tuple = ("controller output", *_SENSOR_INDEX)

    @property
    def frame_period(self) -> float:
        return self.fast_period * self.samples_per_frame

    @property
    def state_size(self) -> int:
        return 4 + self.controller.size

    def frame(self, X: np.ndarray, W: np.ndarray | None = None, cut: str | None = None):
        """One controller frame (see :meth:`AsRunModel.frame`)."""
        X = np.asarray(X, dtype=float)
        x, zc = X[:4], X[4:]
        S = []
        cut_here = _cutter(cut, W, S)
        for k in range(self.samples_per_frame):  # k = 0 is the controller's sample
            if k == 0:
                wheel = np.array([x[0], x[1], 0.0, x[1], x[1], 0.0])
                wheel, tilt = _controller_inputs(cut, wheel, x[2:4], cut_here)
                zc = self.controller.step(zc, wheel=wheel, tilt=tilt)
                u_held = np.atleast_1d(cut_here("controller output",
                                                self.controller.out("wheel_speed_ref", zc)))
            x = self.Phi @ x + self.Gamma[:, 0] * u_held[0]
        return np.concatenate([x, zc]), np.array(S)


def ideal_limit_model(params: Params, controller) -> IdealLimitModel:
    """:class:`IdealLimitModel` of ``params`` and the ``controller`` (same frame as as-run)."""
    from scipy.linalg import expm

    from ...linearize import linearize_servo_plant

    h = 1.0 / params.firmware.pi_rate_hz
    n_frame = int(round(controller.period / h))
    model = linearize_servo_plant(params)
    M = np.zeros((5, 5))
    M[:4, :4], M[:4, 4:] = model.A * h, model.B * h
    E = expm(M)
    return IdealLimitModel(h, n_frame, E[:4, :4], E[:4, 4:], _controller_block(params, controller))


class _ControllerChain:
    """The firmware's controller chain linearized: inputs -> law -> delay (step/out like a block)."""

    def __init__(self, inputs: LinearBlock, law: LinearBlock, delay: LinearBlock):
        self.inputs, self.law, self.delay = inputs, law, delay

    @property
    def size(self) -> int:
        return self.inputs.size + self.law.size + self.delay.size

    def _split(self, x):
        a, b = self.inputs.size, self.inputs.size + self.law.size
        return x[:a], x[a:b], x[b:]

    def step(self, x, wheel, tilt):
        xi, xl, xd = self._split(np.asarray(x, dtype=float))
        xi = self.inputs.step(xi, wheel=wheel, tilt=tilt)
        xl = self.law.step(xl, y=self.inputs.out("y", xi))
        xd = self.delay.step(xd, u=self.law.out("wheel_speed_ref", xl))
        return np.concatenate([xi, xl, xd])

    def out(self, name, x):
        xi, _xl, xd = self._split(np.asarray(x, dtype=float))
        if name == "wheel_speed_ref":
            return self.delay.out(name, xd)
        return self.inputs.out(name, xi)


class _FirmwareCode:
    """Which code the as-run model linearizes (``params.firmware.code``): the Python blocks as
    they are, or each block's sample done by the C firmware (:class:`CSampledBlock`, the
    configuration of the whole C firmware built for ``params``)."""

    def __init__(self, code: str = "python", firmware=None):
        self.code = code
        self.eps = 2.0**-4 if code == "c" else 1e-6
        self._firmware = firmware

    @classmethod
    def of(cls, params: Params, controller, pi_gains) -> "_FirmwareCode":
        """The code ``params.firmware.code`` names, its firmware built for ``params``."""
        if params.firmware.code == "python":
            return cls()
        from ...firmware import make_firmware

        built = make_firmware(params, controller, pi_gains)
        return cls(params.firmware.code, built.diagram.GetSubsystemByName("fused_firmware"))

    def block(self, python_block, name: str):
        """``python_block``, or the C firmware's block ``name`` with its ports."""
        if self._firmware is None:
            return python_block
        from ...systems.c_firmware import CSampledBlock

        return CSampledBlock(python_block, name, self._firmware)


#: The Python blocks as they are.
_PYTHON = _FirmwareCode()


def _law_block(controller, code: _FirmwareCode = _PYTHON) -> LinearBlock:
    """The law as a linear block (inputs y; output u of the sample's new state).

    A law with a declared linear model (every LTI type; tested equal to the linearized
    sample function of the block the firmware runs) enters with it, exactly as the ideal model
    has it; a SampledBlock without one by its sample function; a user's system by
    :func:`~edubal_drake.controllers.linearization.linearize_law`.
    """
    from ...systems.sampled import SampledBlock

    if code.code != "python":  # the C firmware's own law
        return sampled_law_block(code.block(controller.make_law(), "law"), code.eps)
    if controller.linear is None:
        system = controller.make_law()
        if isinstance(system, SampledBlock):
            return sampled_law_block(system)
    law = controller.linear_law().on_y()
    n = law.states
    # z = (xc, u): z+ = [[A, 0], [C, 0]] z + [[B], [D]] y; u = [0 1] z+.
    A = np.zeros((n + 1, n + 1))
    A[:n, :n], A[n, :n] = law.A, law.C[0]
    B = np.vstack([law.B, law.D])
    S = np.zeros((1, n + 1))
    S[0, n] = 1.0
    return LinearBlock(A, {"y": B}, {"wheel_speed_ref": S})


def _controller_block(params: Params, controller,
                      code: _FirmwareCode = _PYTHON) -> _ControllerChain:
    """The firmware's controller chain, linearized while enabled, at rest at the equilibrium
    tilt; ``code``: the C firmware's blocks instead of the Python ones."""
    from ...systems.controllers import ControlDelay, ControllerInputs

    theta_eq = params.robot.equilibrium_tilt
    inputs = linear_block(
        code.block(ControllerInputs(controller.period, theta_eq, params.robot.r), "inputs"),
        {"wheel": np.zeros(6), "tilt": np.array([theta_eq, 0.0]), "command": np.zeros(4),
         "enable": np.ones(1)},
        {"y": lambda s: s[0:4], "estimated_state": lambda s: s[4:8]}, fixed=("command", "enable"),
        eps=code.eps)
    law = _law_block(controller, code)
    delay = linear_block(code.block(ControlDelay(controller.delay_samples, controller.period),
                                     "delay"),
                          {"u": np.zeros(1), "enable": np.ones(1)},
                          {"wheel_speed_ref": lambda s: s[0:1]}, fixed=("enable",), eps=code.eps)
    return _ControllerChain(inputs, law, delay)


@dataclass
class IdealModel(_LiftedLoop):
    """The ideal loop: the paper's linear plant (first-order servo, exact states) and a linear law.

    The plant ``x_dot = A x + B v`` is sampled by ZOH at the law's period
    (continuous when the law is), the law reads y = x - x_ref, and its output
    reaches the plant ``delay_samples`` samples later. Points: ``plant input``
    (v), ``controller output`` (u, before the delay), the four sensors (each y_i)
    and :data:`MULTILOOP_CUT` (all four y at once).
    """

    A: np.ndarray
    B: np.ndarray
    law: object
    delay_samples: int = 0
    wheel_radius: float = 0.04
    points: tuple = ("plant input", "controller output", *_SENSOR_INDEX)

    def __post_init__(self):
        from scipy.linalg import expm

        dt = self.law.dt
        if not dt and self.delay_samples:
            raise ValueError("controller.delay_samples: a continuous loop has no sample delay")
        if dt:
            M = np.zeros((5, 5))
            M[:4, :4], M[:4, 4:] = self.A * dt, self.B * dt
            E = expm(M)
            self.Phi, self.Gamma = E[:4, :4], E[:4, 4:]

    fast_period = property(lambda self: self.law.dt)
    frame_period = property(lambda self: self.law.dt)
    samples_per_frame = 1

    @property
    def state_size(self) -> int:
        return 4 + self.law.states + self.delay_samples

    def frame(self, X: np.ndarray, W: np.ndarray | None = None, cut: str | None = None,
              command: np.ndarray | None = None):
        """One sample (or the derivative, continuous) from ``X``; see :meth:`AsRunModel.frame`.

        ``command`` (theta_ref, position_ref, velocity_ref, yaw_rate) sets the reference
        state x_ref = (position_ref / r, velocity_ref / r, theta_ref, 0).
        """
        X = np.asarray(X, dtype=float)
        nc = self.law.states
        x, xc, q = X[:4], X[4:4 + nc], X[4 + nc:]
        S = []
        cut_here = _cutter(cut, W, S)
        cmd = np.zeros(4) if command is None else np.asarray(command, dtype=float)
        x_ref = np.array([cmd[1] / self.wheel_radius, cmd[2] / self.wheel_radius, cmd[0], 0.0])
        y = x - x_ref
        for name, i in _SENSOR_INDEX.items():
            if cut in (name, MULTILOOP_CUT):
                y[i] = cut_here(cut, y[i])
        y_law = np.concatenate([y, cmd]) if self.law.inputs == 8 else y
        u = float((self.law.C @ xc + self.law.D @ y_law)[0])
        xc_next = self.law.A @ xc + self.law.B @ y_law
        u = cut_here("controller output", u)
        if self.delay_samples:
            v, q_next = q[0], np.append(q[1:], u)
        else:
            v, q_next = u, q
        v = cut_here("plant input", v)
        if self.law.dt:
            x_next = self.Phi @ x + self.Gamma[:, 0] * v
        else:
            x_next = self.A @ x + self.B[:, 0] * v
        return np.concatenate([x_next, xc_next, q_next]), np.array(S)

    def response(self, x0, t: np.ndarray, command=None) -> np.ndarray:
        """States x at the times ``t`` from x0 (controller at rest) under a constant ``command``.

        Sampled loops are held between samples (the plant state at the last
        sample before each t, exact at the sample instants). The reference state is
        x_ref = (position_ref / r, velocity_ref / r, theta_ref, 0): the firmware also
        integrates velocity_ref into the position target, which this response does not (use
        it for position and tilt references).
        """
        from scipy.linalg import expm

        X = np.concatenate([np.asarray(x0, dtype=float), np.zeros(self.state_size - 4)])
        if not self.law.dt:
            F = self.closed_loop()
            g = self.frame(np.zeros(self.state_size), command=command)[0]
            # X_dot = F X + g: X(t) = e^{Ft} X0 + int e^{F s} g ds (augmented exponential).
            n = self.state_size
            M = np.zeros((n + 1, n + 1))
            M[:n, :n], M[:n, n] = F, g
            return np.array([(expm(M * ti) @ np.append(X, 1.0))[:4] for ti in t])
        out, k, samples = [], 0, np.floor(np.asarray(t) / self.law.dt + 1e-9).astype(int)
        for target in samples:
            while k < target:
                X = self.frame(X, command=command)[0]
                k += 1
            out.append(X[:4].copy())
        return np.array(out)


def ideal_model(params_or_model, controller) -> IdealModel:
    """The :class:`IdealModel` of the paper's linear model and a designed ``controller``.

    ``params_or_model``: Params (linearized with Drake) or a LinearModel.
    """
    from ...linearize import LinearModel, linearize_servo_plant

    if isinstance(params_or_model, LinearModel):
        model, r = params_or_model, 0.04
    else:
        model, r = linearize_servo_plant(params_or_model), params_or_model.robot.r
    law = controller.linear_law() if hasattr(controller, "linear_law") else controller
    delay = controller.delay_samples if hasattr(controller, "delay_samples") else 0
    return IdealModel(np.asarray(model.A), np.asarray(model.B), law, delay, r)
