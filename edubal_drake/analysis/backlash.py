"""Gearbox backlash: describing functions and the limit cycles of the PI wheel-speed loop.

* Dead zone of half-width ``delta`` (slope 1 outside): real
  N(A) = 1 - (2/pi) [asin(delta/A) + (delta/A) sqrt(1 - (delta/A)^2)], A > delta.
* Backlash (play operator: the output y stays within +-b of the input, slope 1):
  N(A) = (1/pi) [pi/2 + asin(1 - 2b/A) + 2 (1 - 2b/A) sqrt((b/A)(1 - b/A))]
  - j (4 b / (pi A)) (1 - b/A), A > b (Gelb & Vander Velde).

Both are tested against the first harmonic of the simulated nonlinearity.

The gear loop (:class:`GearLoop`, :func:`gear_loop`): one wheel's PI speed
loop as a rotor and a load coupled through the gap; harmonic balance with the
dead-zone describing function (:func:`predict_limit_cycles`) against a Drake
simulation with the firmware's own odometry and PI (:func:`simulate_gear_loop`).
See docs/verification.md for the model, the numbers and what it leaves out.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..params import Params

__all__ = ["deadzone_df", "backlash_df", "GearLoop", "gear_loop", "sampled_loop_matrix",
           "loop_eigenvalues", "LimitCycle", "predict_limit_cycles", "GearLoopRun",
           "simulate_gear_loop"]


def deadzone_df(A: float, delta: float) -> complex:
    """Describing function of a unit-slope dead zone of half-width ``delta``."""
    if A <= delta:
        return 0.0 + 0.0j
    x = delta / A
    return complex(1 - (2 / math.pi) * (math.asin(x) + x * math.sqrt(1 - x * x)))


def backlash_df(A: float, b: float) -> complex:
    """Describing function of unit-slope backlash of total width ``2 b``."""
    if A <= b:
        return 0.0 + 0.0j
    x = b / A
    re = (math.pi / 2 + math.asin(1 - 2 * x) + 2 * (1 - 2 * x) * math.sqrt(x * (1 - x))) / math.pi
    im = -(4 * x / math.pi) * (1 - x)
    return complex(re, im)


# --------------------------------------------------------------------------- the gear loop
@dataclass
class GearLoop:
    """One wheel's PI speed loop with gearbox backlash, as a two-inertia system.

    Wheel-side quantities. The rotor (reflected inertia ``J_motor``, torque
    ``k (U - k w_m) / R``) drives the load (``J_load``: the wheel and its share
    of the robot, seen by the wheel torque with the body free) through a gap
    of half-width ``half_gap``; in contact the flanks act as a stiff spring
    ``contact_stiffness`` (the dead zone of the twist, whose describing
    function is :func:`deadzone_df`). The encoder is on the motor side; the
    firmware's odometry (difference, first-order low-pass ``beta``) and PI
    (``kp``, ``ki``) run at ``period`` with the station's timing: each reads
    the other's previous output. ``encoder = "load"`` moves the encoder to the
    wheel side of the gap (a non-collocated variant).
    """

    J_motor: float
    J_load: float
    k: float
    R: float
    kp: float
    ki: float
    period: float
    speed_filter_hz: float
    half_gap: float
    contact_stiffness: float
    encoder: str = "motor"

    @property
    def beta(self) -> float:
        """Pole of the odometry's speed filter (the firmware's formula)."""
        return math.exp(-2 * math.pi * self.speed_filter_hz * self.period)


def gear_loop(params: Params, contact_frequency_hz: float = 300.0,
              encoder: str = "motor") -> GearLoop:
    """The :class:`GearLoop` of the station's parameters.

    The contact stiffness is chosen so that the engaged two-inertia
    resonance is at ``contact_frequency_hz`` (an assumption: the station's
    gap model re-engages inelastically, i.e. infinitely stiff).
    """
    from ..design import motor_pi_for
    from ..plant import add_planar_plant
    from ..systems.motor import motor_constants

    rp = params.robot
    wheel_inertia = rp.wheel_inertia
    c = motor_constants(params.motor, wheel_inertia)
    planar = add_planar_plant(params)
    M = np.array(planar.plant.CalcMassMatrix(planar.plant.CreateDefaultContext()))
    M[0, 0] += 2 * (rp.wheel_mass + wheel_inertia / rp.r**2)  # both wheels roll with p
    b = np.array([1 / rp.r, -1.0])  # generalized force of a wheel torque on (p, theta)
    J_load = 1.0 / (2.0 * b @ np.linalg.solve(M, b))  # per wheel, the other pushing alike
    J_motor = params.motor.reflected_inertia
    pi = motor_pi_for(params)
    h = 1.0 / params.firmware.pi_rate_hz
    w = 2 * math.pi * contact_frequency_hz
    stiffness = w**2 / (1 / J_motor + 1 / J_load)
    if encoder not in ("motor", "load"):
        raise ValueError(f"encoder: got {encoder!r}, use 'motor' (the station's) or 'load'")
    return GearLoop(J_motor=J_motor, J_load=J_load, k=c.k, R=c.R, kp=pi.kp, ki=pi.ki, period=h,
                    speed_filter_hz=params.firmware.speed_filter_hz,
                    half_gap=0.5 * params.motor.backlash, contact_stiffness=stiffness,
                    encoder=encoder)


def _plant_matrices(loop: GearLoop, stiffness: float):
    """Continuous x = (theta_m, w_m, theta_L, w_L), input U, twist spring ``stiffness``."""
    Jm, JL, k, R = loop.J_motor, loop.J_load, loop.k, loop.R
    A = np.array([[0, 1, 0, 0],
                  [-stiffness / Jm, -k * k / (R * Jm), stiffness / Jm, 0],
                  [0, 0, 0, 1],
                  [stiffness / JL, 0, -stiffness / JL, 0]])
    B = np.array([[0], [k / (R * Jm)], [0], [0]])
    return A, B


def sampled_loop_matrix(loop: GearLoop, stiffness: float) -> np.ndarray:
    """One-period map of the sampled-data loop with a linear twist spring (8 states).

    X = (x (4), last angle, filtered speed, integrator, held voltage); the
    controller updates as the firmware's WheelOdometry and WheelSpeedPi do,
    within the sample (zero-latency sampled blocks): the voltage computed
    from the sample drives the plant over the following period.
    """
    from ..design import zoh_discretize

    A, B = _plant_matrices(loop, stiffness)
    Ad, Bd = zoh_discretize(A, B, loop.period)
    h, beta, kp, ki = loop.period, loop.beta, loop.kp, loop.ki
    T = np.zeros((8, 8))
    # y = theta_m, or theta_L for a load encoder; within the sample:
    # s+ = beta s + (1 - beta)(y - last)/h ; v = kp (-s+) + zi ; zi+ = zi + ki h (-s+) ; last+ = y
    y = 0 if loop.encoder == "motor" else 2
    T[4, y] = 1.0
    T[5, 5], T[5, y], T[5, 4] = beta, (1 - beta) / h, -(1 - beta) / h
    T[6] = -ki * h * T[5]
    T[6, 6] += 1.0
    T[7] = -kp * T[5]
    T[7, 6] += 1.0
    # plant over the period with the new voltage v+
    T[0:4, 0:4] = Ad
    T[0:4, :] += Bd @ T[7:8, :]
    return T


@dataclass
class LimitCycle:
    """A describing-function limit cycle of the gear loop.

    Attributes
    ----------
    frequency_hz : float
        Oscillation frequency (angle of the critical eigenvalue / (2 pi h)).
    twist_amplitude : float
        Amplitude A of the twist theta_m - theta_L [rad] (A > half gap).
    gain : float
        Describing-function value N(A) = k_eff / contact stiffness.
    stable : bool
        Whether the cycle attracts nearby amplitudes (the equivalent loop is
        stable for slightly larger A and unstable for slightly smaller).
    """

    frequency_hz: float
    twist_amplitude: float
    gain: float
    stable: bool


def loop_eigenvalues(loop: GearLoop, stiffness: float) -> np.ndarray:
    """Eigenvalues of the sampled loop without its rigid-body mode.

    Shifting every angle (rotor, load, the odometry's last angle) by the same
    amount changes nothing (the PI controls speed), so ``e = (1,0,1,0,1,0,0,0)``
    is an eigenvector with eigenvalue 1; the other seven are those of the map
    on the quotient space.
    """
    T = sampled_loop_matrix(loop, stiffness)
    e = np.array([1.0, 0, 1, 0, 1, 0, 0, 0])
    W = np.column_stack([e, np.linalg.svd(e.reshape(1, -1))[2][1:].T])
    Tq = np.linalg.solve(W, T @ W)
    return np.linalg.eigvals(Tq[1:, 1:])


def _radius(loop: GearLoop, stiffness: float) -> float:
    return float(np.max(np.abs(loop_eigenvalues(loop, stiffness))))


def _invert_deadzone_df(N: float, delta: float) -> float:
    """The amplitude A > delta with deadzone_df(A, delta) = N (N in (0, 1); monotonic)."""
    lo, hi = delta, delta * 2.0
    while deadzone_df(hi, delta).real < N:
        hi *= 2.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if deadzone_df(mid, delta).real < N:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def predict_limit_cycles(loop: GearLoop, points: int = 400) -> list[LimitCycle]:
    """Harmonic balance of the gear loop: 1 + N(A) L(jw) = 0 with the dead-zone N(A) real.

    For a real describing function, the balance holds where the loop with
    the equivalent linear spring N(A) k_contact is marginally stable: scan the
    equivalent stiffness over (0, k_contact] (log grid), refine each change of
    stability by bisection on the sampled-data loop's spectral radius, and
    read the frequency from the critical eigenvalue.
    """
    ks = loop.contact_stiffness * np.geomspace(1e-6, 1.0, points)
    radius = np.array([_radius(loop, k) for k in ks])
    cycles = []
    for i in np.nonzero(np.diff(np.sign(radius - 1.0)))[0]:
        lo, hi = ks[i], ks[i + 1]
        unstable_below = radius[i] > 1.0
        for _ in range(60):
            mid = math.sqrt(lo * hi)
            if (_radius(loop, mid) > 1.0) == unstable_below:
                lo = mid
            else:
                hi = mid
        k_star = math.sqrt(lo * hi)
        eig = loop_eigenvalues(loop, k_star)
        crit = eig[np.argmin(np.abs(np.abs(eig) - 1.0) + 1e-9 * (np.angle(eig) < 0))]
        N = k_star / loop.contact_stiffness
        cycles.append(LimitCycle(frequency_hz=abs(np.angle(crit)) / (2 * math.pi * loop.period),
                                 twist_amplitude=_invert_deadzone_df(N, loop.half_gap), gain=N,
                                 stable=bool(unstable_below)))
    return cycles


@dataclass
class GearLoopRun:
    """A hybrid simulation of the gear loop and its measured oscillation.

    ``twist_amplitude`` is half the peak-to-peak twist and ``frequency_hz``
    the mean zero-crossing rate of the mean-free twist over the last
    ``window`` seconds; ``t``, ``twist``, ``motor_speed``, ``load_speed`` are
    the logged signals [s, rad, rad/s, rad/s].
    """

    t: np.ndarray
    twist: np.ndarray
    motor_speed: np.ndarray
    load_speed: np.ndarray
    twist_amplitude: float
    frequency_hz: float


def simulate_gear_loop(loop: GearLoop, duration: float = 3.0, load_speed0: float = 2.0,
                       window: float = 1.0, log_period: float = 1e-4) -> GearLoopRun:
    """Simulate the gear loop in Drake: continuous two-inertia plant with the dead-zone contact,
    the firmware's own ``WheelOdometry`` and ``WheelSpeedPi`` at the PI rate (speed reference 0).

    Starts engaged at rest except for the load speed ``load_speed0`` [rad/s] (a kick).
    """
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import DiagramBuilder, LeafSystem
    from pydrake.systems.primitives import ConstantVectorSource, MatrixGain, VectorLogSink

    from ..systems.estimators import WheelOdometry
    from ..systems.pi import WheelSpeedPi

    Jm, JL, k, R, ks, d = (loop.J_motor, loop.J_load, loop.k, loop.R, loop.contact_stiffness,
                           loop.half_gap)
    y_index = 0 if loop.encoder == "motor" else 2

    class TwoInertiaGap(LeafSystem):
        def __init__(self):
            super().__init__()
            self.DeclareContinuousState(4)
            self._u = self.DeclareVectorInputPort("voltage", 1)
            self.DeclareVectorOutputPort("encoders", 2, self._encoders,
                                         prerequisites_of_calc={self.xc_ticket()})
            self.DeclareVectorOutputPort("signals", 3, self._signals,
                                         prerequisites_of_calc={self.xc_ticket()})

        def DoCalcTimeDerivatives(self, context, derivatives):
            th_m, w_m, th_l, w_l = context.get_continuous_state_vector().CopyToVector()
            U = self._u.Eval(context)[0]
            twist = th_m - th_l
            T = ks * (twist - np.clip(twist, -d, d))  # dead-zone contact spring
            derivatives.get_mutable_vector().SetFromVector(
                [w_m, (k * (U - k * w_m) / R - T) / Jm, w_l, T / JL])

        def _encoders(self, context, output):
            x = context.get_continuous_state_vector().CopyToVector()
            output.SetFromVector([x[y_index], x[y_index]])

        def _signals(self, context, output):
            x = context.get_continuous_state_vector().CopyToVector()
            output.SetFromVector([x[0] - x[2], x[1], x[3]])

    builder = DiagramBuilder()
    plant = builder.AddSystem(TwoInertiaGap())
    odometry = builder.AddSystem(WheelOdometry(loop.period, loop.speed_filter_hz))
    pi = builder.AddSystem(WheelSpeedPi(loop.kp, loop.ki, loop.period, voltage_limit=1e9))
    ref = builder.AddSystem(ConstantVectorSource(np.zeros(2)))
    enable = builder.AddSystem(ConstantVectorSource(np.ones(1)))
    speeds = builder.AddSystem(MatrixGain(np.hstack([np.zeros((2, 3)), np.eye(2), np.zeros((2, 1))])))
    first = builder.AddSystem(MatrixGain(np.array([[1.0, 0.0]])))
    builder.Connect(plant.get_output_port(0), odometry.get_input_port(0))
    builder.Connect(odometry.get_output_port(0), speeds.get_input_port(0))
    builder.Connect(speeds.get_output_port(0), pi.GetInputPort("wheel_speed"))
    builder.Connect(ref.get_output_port(0), pi.GetInputPort("wheel_speed_ref"))
    builder.Connect(enable.get_output_port(0), pi.GetInputPort("enable"))
    builder.Connect(pi.get_output_port(0), first.get_input_port(0))
    builder.Connect(first.get_output_port(0), plant.get_input_port(0))
    log = builder.AddSystem(VectorLogSink(3, log_period))
    builder.Connect(plant.get_output_port(1), log.get_input_port(0))
    diagram = builder.Build()
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    plant_context = plant.GetMyMutableContextFromRoot(context)
    plant_context.SetContinuousState([d, 0.0, 0.0, load_speed0])
    simulator.get_mutable_integrator().set_target_accuracy(1e-6)
    simulator.AdvanceTo(duration)
    data = log.FindLog(context)
    t, sig = data.sample_times(), data.data()
    last = t >= duration - window
    tw = sig[0, last] - np.mean(sig[0, last])
    crossings = np.count_nonzero(np.diff(np.sign(tw)) != 0)
    return GearLoopRun(t=t, twist=sig[0], motor_speed=sig[1], load_speed=sig[2],
                       twist_amplitude=0.5 * float(np.ptp(sig[0, last])),
                       frequency_hz=crossings / (2.0 * window))
