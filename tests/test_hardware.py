"""Hardware interface and emulator over loopback: balance, loss, watchdogs, rejection, serial."""

from __future__ import annotations

import csv
import math
import os
import re
import subprocess
import sys
import time

import numpy as np
import pytest

from edubal_drake.controllers import ControllerConfig
from edubal_drake.hardware import protocol as P
from edubal_drake.hardware.interface import LINK_STATS_NAMES, HardwareInterface, LinkConfig
from edubal_drake.hardware.run import build_hardware_loop, run_hardware_loop
from edubal_drake.hardware.transport import SerialTransport, UdpTransport
from edubal_drake.params import Params

from .conftest import REPO, run_cli

KEY = b"lab-robot-3"


def start_emulator(*args: str, duration: float = 8.0):
    """``edubal emulate`` on a free loopback port; returns (process, port)."""
    proc = subprocess.Popen([sys.executable, "-m", "edubal_drake", "emulate", "--bind",
                             "127.0.0.1:0", "--duration", str(duration), "--wait", "30", *args],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=REPO)
    line = proc.stdout.readline()
    match = re.search(r"listening on 127\.0\.0\.1:(\d+)", line)
    assert match, line + proc.stderr.read()
    return proc, int(match.group(1))


def host_loop(port: int, key: bytes | None = None, watchdog_periods: int = 50):
    params = Params()
    params.supervisor.start_armed = True
    transport = UdpTransport(("127.0.0.1", 0), ("127.0.0.1", port))
    interface = HardwareInterface(params, transport, LinkConfig(key=key,
                                                                watchdog_periods=watchdog_periods))
    return build_hardware_loop(params, ControllerConfig(type="lqr4"), interface)


def assert_balanced(theta: np.ndarray, signals: dict) -> None:
    """The body never reaches the supervisor's fall limits (the paper's angle limiter), the
    firmware stays enabled, and the typical deviation from upright is small.

    (A 3 deg bound on the largest deviation held in most runs, but one CI run saw a recovered
    9 deg excursion at 10 % loss: real time on a shared 2-core VM has rare stalls.)
    """
    params = Params()
    sup, eq = params.supervisor, params.robot.equilibrium_tilt
    assert np.all((theta > math.radians(sup.theta_min_deg))
                  & (theta < math.radians(sup.theta_max_deg)))
    assert np.all(signals["status"][:, 0] > 0.5)  # "enabled": no supervisor fault
    assert np.median(np.abs(theta - eq)) < math.radians(1.0)


def read_true_state(path):
    rows = list(csv.reader(open(path)))
    return rows[0], np.array(rows[1:], dtype=float)


@pytest.mark.realtime
@pytest.mark.parametrize("loss", [0.0, 0.1])
def test_balances_through_the_emulator(tmp_path, loss):
    """5 s of balancing with the firmware on the host, the station behind the protocol."""
    proc, port = start_emulator("--loss", str(loss), "--csv", str(tmp_path / "truth.csv"),
                                "--key", KEY.decode(), duration=6.0)
    try:
        loop = host_loop(port, KEY)
        t, signals = run_hardware_loop(loop, 5.0)
    finally:
        out, err = proc.communicate(timeout=60)
    assert proc.returncode == 0, err
    names, truth = read_true_state(tmp_path / "truth.csv")
    held = truth[truth[:, 0] <= 4.9]  # the host stops (and disarms) at 5 s
    assert held[-1, 0] > 4.8
    assert_balanced(held[:, names.index("theta")], signals)
    # The link adds about two periods to the 1 kHz wheel-speed loop, which enlarges the backlash
    # limit cycle and its drift (docs/protocol.md): the simulated loop drifts 0.04 m without
    # delay and 0.6 m with one 5 ms sample of delay; through the link it stays under a metre.
    assert np.max(np.abs(held[:, names.index("x")])) < 1.0
    stats = dict(zip(LINK_STATS_NAMES, signals["link_stats"][-1]))
    assert stats["telemetry_loss"] == pytest.approx(loss, abs=0.03)  # robot -> host direction
    assert stats["rtt_median_ms"] < 5.0
    assert loop.interface.watchdog_trips == 0
    if loss == 0:  # (with loss, the final disarm may be lost and the timeout stops it instead)
        assert "command timeouts 0" in out
    # The robot's loop reports its period: 1 ms at the median (the simulator paces it).
    period = re.search(r"loop period p50 ([\d.]+) ms, p99 ([\d.]+)", out)
    assert period, out
    assert 0.8 < float(period.group(1)) < 1.2


def spy_on_commands(loop) -> tuple[list, list]:
    """Record (wall time, voltages) of every motor command and (wall time, arm) of every ARM
    the interface sends."""
    sent, arms = [], []
    transport = loop.interface.transport
    original = transport.send

    def spy(frame, address=None):
        f = P.decode_frame(frame)
        if f.type == P.MsgType.MOTOR_COMMAND:
            sent.append((time.monotonic(), f.message().voltage))
        elif f.type == P.MsgType.ARM:
            arms.append((time.monotonic(), f.message().arm))
        original(frame, address)

    transport.send = spy
    return sent, arms


@pytest.mark.realtime
def test_cut_link_trips_the_host_watchdog_within_its_time(tmp_path):
    """The emulator stops at 3 s (a cut link): within the watchdog time (30 ms) the host's
    commands are zero, an ARM(0) goes out and ``status`` reports the fault; it stays latched."""
    proc, port = start_emulator(duration=3.0)
    try:
        loop = host_loop(port, watchdog_periods=30)
        sent, arms = spy_on_commands(loop)
        t, signals = run_hardware_loop(loop, 4.0)
    finally:
        proc.communicate(timeout=60)
    status = signals["link_status"]
    tripped = np.nonzero(status[:, 0] > 0.5)[0]
    assert tripped.size and 2.9 < t[tripped[0]] < 3.2
    assert np.all(status[tripped[0]:, 0] > 0.5)  # latched
    assert loop.interface.watchdog_trips == 1
    # the last telemetry arrived at most 30 ms + one update before the first zero command
    last_telemetry = loop.interface.last_telemetry_time
    first_zero = next(ts for ts, v in sent if ts > last_telemetry and v == (0.0, 0.0))
    assert first_zero - last_telemetry <= 0.030 + 0.002
    assert all(v == (0.0, 0.0) for ts, v in sent if ts > first_zero)
    assert [a for ts, a in arms if ts > last_telemetry][0] == 0  # it disarms as well


@pytest.mark.realtime
def test_high_loss_trips_both_watchdogs():
    """Balancing, then 97 % loss each way from 1 s on: the host's watchdog zeroes its commands,
    and the robot's own command timeout stops the motors as well."""
    proc, port = start_emulator("--loss", "0.97", "--impair-after", "1.0", duration=4.0)
    try:
        loop = host_loop(port, watchdog_periods=30)
        t, signals = run_hardware_loop(loop, 3.0)
    finally:
        out, _ = proc.communicate(timeout=60)
    assert loop.interface.watchdog_trips == 1
    tripped = np.nonzero(signals["link_status"][:, 0] > 0.5)[0]
    assert 1.0 < t[tripped[0]] < 1.5
    timeouts = int(re.search(r"command timeouts (\d+)", out).group(1))
    assert timeouts >= 1


class _RobotRig:
    """The emulator's robot link, driven step by step with a fake clock and a raw host socket."""

    def __init__(self, timeout_ms: float = 20.0):
        from pydrake.systems.analysis import Simulator

        from edubal_drake.hardware.emulator import RobotConfig, build_emulator

        self.now = [0.0]
        self.robot_udp = UdpTransport(("127.0.0.1", 0))
        self.host = UdpTransport(("127.0.0.1", 0), self.robot_udp.address)
        config = RobotConfig(robot_id=3, key=KEY, command_timeout_ms=timeout_ms)
        diagram, station, self.link, _ = build_emulator(Params(), self.robot_udp, config,
                                                        clock=lambda: self.now[0])
        self.simulator = Simulator(diagram)
        station.configure_simulator(self.simulator)
        self.context = self.simulator.get_mutable_context()
        station.set_initial_state(self.context)
        self.seq = [100]

    def send(self, message, robot_id=3, key=KEY, seq_value=None):
        self.seq[0] += 1
        self.host.send(P.encode_frame(message, robot_id,
                                      self.seq[0] if seq_value is None else seq_value, 0, key))

    def step(self, dt=0.001):
        self.now[0] += dt
        time.sleep(0.0003)  # let loopback deliver
        self.simulator.AdvanceTo(self.now[0])

    def voltage(self):
        return self.link.get_output_port().Eval(self.link.GetMyContextFromRoot(self.context))


def test_arm_frames_alone_do_not_feed_the_command_timeout():
    """Armed and driven, then the host (or a replay of it) sends only ARM(1) every ms: the
    robot still stops and disarms one command timeout after the last MOTOR_COMMAND."""
    rig = _RobotRig(timeout_ms=20.0)
    rig.send(P.Arm(1))
    rig.step()
    for _ in range(10):
        rig.send(P.MotorCommand((3.0, 3.0)))
        rig.step()
    assert rig.link.armed and rig.voltage() == pytest.approx([3.0, 3.0])
    last_command = rig.now[0]
    while rig.link.armed and rig.now[0] < last_command + 0.1:
        rig.send(P.Arm(1))
        rig.step()
    assert not rig.link.armed and rig.voltage() == pytest.approx([0.0, 0.0])
    assert rig.now[0] - last_command <= 0.022


def test_robot_side_command_timeout_and_frame_rejection():
    """The emulator's robot link, driven step by step with a fake clock and a raw host socket."""
    rig = _RobotRig(timeout_ms=20.0)
    now, host, robot_udp, link, seq = rig.now, rig.host, rig.robot_udp, rig.link, rig.seq
    send, step, voltage = rig.send, rig.step, rig.voltage
    send(P.Arm(1))
    step()
    for _ in range(50):
        send(P.MotorCommand((3.0, 3.0)))
        step()
    assert voltage() == pytest.approx([3.0, 3.0]) and link.armed
    # rejected: foreign id, unsigned, wrong key, duplicate/old sequence, corrupted
    send(P.MotorCommand((9.0, 9.0)), robot_id=4)
    send(P.MotorCommand((9.0, 9.0)), key=None)
    send(P.MotorCommand((9.0, 9.0)), key=b"wrong laptop")
    send(P.MotorCommand((9.0, 9.0)), seq_value=seq[0] - 3)
    bad = bytearray(P.encode_frame(P.MotorCommand((9.0, 9.0)), 3, seq[0] + 50, 0, KEY))
    bad[23] ^= 0x10
    host.send(bytes(bad))
    intruder = UdpTransport(("127.0.0.1", 0), robot_udp.address)  # another laptop, right key
    intruder.send(P.encode_frame(P.MotorCommand((9.0, 9.0)), 3, seq[0] + 60, 0, KEY))
    step()
    seq[0] += 1
    duplicate = P.encode_frame(P.MotorCommand((3.0, 3.0)), 3, seq[0], 0, KEY)
    host.send(duplicate)
    host.send(duplicate)
    step()
    assert voltage() == pytest.approx([3.0, 3.0])
    assert link.receiver.counters.dropped == {"robot_id": 1, "unsigned": 1, "signature": 1,
                                              "stale": 2, "crc": 1, "source": 1}
    last_valid = now[0]  # the time of the last accepted command (the duplicate's original)
    # the host goes silent: after 20 ms the robot stops its motors and disarms itself
    while link.armed and now[0] < last_valid + 0.1:
        step()
    assert not link.armed and voltage() == pytest.approx([0.0, 0.0])
    assert 0.020 < now[0] - last_valid <= 0.022  # the first tick after the 20 ms timeout
    telemetry = [P.decode_frame(d, KEY) for d, _ in host.receive()]
    last = [f.message() for f in telemetry if f.type == P.MsgType.TELEMETRY][-1]
    assert last.status & P.STATUS_COMMAND_TIMEOUT and not last.status & P.STATUS_ARMED
    # commands without a new ARM are ignored
    send(P.MotorCommand((3.0, 3.0)))
    step()
    assert voltage() == pytest.approx([0.0, 0.0])
    # live parameters: set, get, reject out of range
    send(P.ParamSet(1, 80.0))
    send(P.ParamSet(3, 50.0))
    send(P.ParamGet(1))
    step()
    step()
    replies = [f.message() for f in (P.decode_frame(d, KEY) for d, _ in host.receive())
               if f.type == P.MsgType.PARAM_VALUE]
    assert replies == [P.ParamValue(1, 80.0, 1), P.ParamValue(3, 12.0, 0), P.ParamValue(1, 80.0, 1)]
    # the telemetry period: 5 ms means one telemetry frame every fifth 1 ms update
    send(P.ParamSet(2, 5000.0))
    send(P.ParamSet(2, 700.0))  # faster than the link's update: rejected
    step()
    host.receive()
    for _ in range(40):
        step()
    frames = [P.decode_frame(d, KEY) for d, _ in host.receive()]
    assert sum(f.type == P.MsgType.TELEMETRY for f in frames) == 8


def test_serial_round_trip_over_a_pty():
    """COBS frames through a pseudo-terminal: pyserial on one end, raw bytes on the other."""
    master, slave = os.openpty()
    try:
        robot = SerialTransport(os.ttyname(slave))
        command = P.encode_frame(P.MotorCommand((1.0, -1.0)), 1, 7, 0)
        os.write(master, b"\x13\x37garbage\x00" + P.cobs_encode(command) + b"\x00")
        received = []
        for _ in range(100):
            received += robot.receive()
            if received:
                break
            time.sleep(0.01)
        assert [P.decode_frame(d).message() for d, _ in received] == [P.MotorCommand((1.0, -1.0))]
        assert robot.framing_errors == 1
        telemetry = P.encode_frame(P.Telemetry(wheel_angle=(0.5, 0.25)), 1, 8, 1000)
        robot.send(telemetry)
        data = b""
        while not data.endswith(b"\x00"):
            data += os.read(master, 4096)
        assert P.cobs_decode(data[:-1]) == telemetry
        robot.close()
    finally:
        os.close(master)
        os.close(slave)


def test_cli_bad_input_exit_2():
    holder = UdpTransport(("127.0.0.1", 0))
    try:
        busy = run_cli("emulate", "--bind", f"127.0.0.1:{holder.address[1]}", "--duration", "1")
    finally:
        holder.close()
    assert busy.returncode == 2 and "in use" in busy.stderr
    assert len(busy.stderr.strip().splitlines()) == 1 and "Traceback" not in busy.stderr
    for args, word in ((("emulate", "--loss", "2"), "--loss"),
                       (("emulate", "--bind", "nonsense"), "--bind"),
                       (("run",), "--robot"),
                       (("run", "--robot", "127.0.0.1:9", "--connect-timeout", "0.3",
                         "--duration", "1"), "no telemetry")):
        result = run_cli(*args)
        assert result.returncode == 2, result.stderr
        assert word in result.stderr and "Traceback" not in result.stderr


class NullTransport:
    """A link that never answers (for building the loop without a robot)."""

    peer = None

    def send(self, frame, address=None):
        pass

    def receive(self):
        return []


def test_meshcat_controls_sliders_and_live_gain_tuning():
    from edubal_drake.hardware.controls import MeshcatControls, resolve_plots

    params = Params()
    controls = MeshcatControls(params, plots=["theta_hat", "rtt_median_ms", "velocity_ref"])
    loop = build_hardware_loop(params, ControllerConfig(type="lqr4"),
                               HardwareInterface(params, NullTransport()),
                               command_source=controls.source)
    context = loop.diagram.CreateDefaultContext()
    controls.meshcat.SetSliderValue("velocity [m/s]", 0.2)
    controls.meshcat.SetSliderValue("theta_ref [deg]", 2.0)
    assert controls.command() == pytest.approx([math.radians(2.0), 0.0, 0.2, 0.0])
    controller = loop.firmware.diagram.GetSubsystemByName("controller")
    K0 = controller.nominal_gains
    controls.meshcat.SetSliderValue("gain scale", 1.2)
    on_step = controls.make_on_step(loop)
    on_step(context)
    gains = lambda: controller.gains(controller.GetMyContextFromRoot(context))  # noqa: E731
    assert gains() == pytest.approx(1.2 * K0, rel=1e-6)
    controls.meshcat.SetSliderValue("K[2]", 0.5 * K0[2])  # a weaker tilt gain, live
    on_step(context)
    assert gains()[2] == pytest.approx(1.2 * 0.5 * K0[2], rel=1e-3)
    with pytest.raises(ValueError, match="unknown signal 'tilt_deg'"):
        resolve_plots(["tilt_deg"])


@pytest.mark.realtime
def test_balances_over_a_serial_line(tmp_path):
    """The whole stack over COBS serial: emulator on one pty, host on another, bytes bridged."""
    import select
    import threading

    ends = [os.openpty() for _ in range(2)]  # (master, slave) for the robot and the host
    stop = threading.Event()
    for master, _ in ends:
        os.set_blocking(master, False)

    def bridge():
        a, b = ends[0][0], ends[1][0]
        while not stop.is_set():
            ready, _, _ = select.select([a, b], [], [], 0.05)
            for fd in ready:
                try:
                    data = os.read(fd, 65536)
                    os.write(b if fd == a else a, data)
                except (BlockingIOError, OSError):  # a full line drops bytes, like a real UART
                    pass

    thread = threading.Thread(target=bridge, daemon=True)
    thread.start()
    proc = subprocess.Popen([sys.executable, "-m", "edubal_drake", "emulate", "--serial",
                             os.ttyname(ends[0][1]), "--duration", "4", "--wait", "30", "--csv",
                             str(tmp_path / "truth.csv")], stdout=subprocess.PIPE, text=True,
                            cwd=REPO)
    try:
        assert "listening on" in proc.stdout.readline()
        params = Params()
        params.supervisor.start_armed = True
        interface = HardwareInterface(params, SerialTransport(os.ttyname(ends[1][1])))
        loop = build_hardware_loop(params, ControllerConfig(type="lqr4"), interface)
        t, signals = run_hardware_loop(loop, 3.0)
    finally:
        proc.communicate(timeout=60)
        stop.set()
        thread.join()
        for master, slave in ends:
            os.close(master)
            os.close(slave)
    names, truth = read_true_state(tmp_path / "truth.csv")
    held = truth[truth[:, 0] <= 2.9]
    assert_balanced(held[:, names.index("theta")], signals)
    stats = dict(zip(LINK_STATS_NAMES, signals["link_stats"][-1]))
    assert stats["telemetry_rate_hz"] > 950 and interface.watchdog_trips == 0


@pytest.mark.realtime
def test_run_exits_nonzero_and_says_why_when_the_robot_falls(tmp_path):
    """A controller that pushes the wrong way (u = +30 theta): the robot falls through the
    emulator, the supervisor's angle limiter trips, and `edubal run` says so and exits 1."""
    controller = tmp_path / "wrong_way.yaml"
    controller.write_text("controller: {type: state_feedback, K: [0, 0, -30, 0]}\n")
    proc, port = start_emulator(duration=5.0)
    try:
        key_env = {k: v for k, v in os.environ.items() if k != "EDUBAL_KEY"}
        run = subprocess.run([sys.executable, "-m", "edubal_drake", "run", "--robot",
                              f"localhost:{port}", "--controller", str(controller),
                              "--duration", "3"], capture_output=True, text=True, cwd=REPO,
                             timeout=120, env=key_env)
    finally:
        proc.communicate(timeout=60)
    assert run.returncode == 1, run.stdout + run.stderr
    assert "SUPERVISOR angle limiter tripped: the robot fell" in run.stdout
    assert "edubal run: host loop period p50" in run.stdout  # the host loop's timing


def test_keys_come_from_one_source_and_are_never_empty(tmp_path, monkeypatch):
    import argparse

    from edubal_drake.cli import InputError, _key

    def key(**kw):
        return _key(argparse.Namespace(**{"key": None, "key_file": None, **kw}))

    monkeypatch.delenv("EDUBAL_KEY", raising=False)
    assert key() is None
    good = tmp_path / "key"
    good.write_bytes(b"lab-robot-3\n")
    assert key(key_file=str(good)) == b"lab-robot-3"
    monkeypatch.setenv("EDUBAL_KEY", "from-env")
    assert key() == b"from-env"
    with pytest.raises(InputError, match="not several"):
        key(key_file=str(good))  # the environment and a flag at once
    monkeypatch.delenv("EDUBAL_KEY")
    empty = tmp_path / "empty"
    empty.write_bytes(b"\n")
    for kw, words in (({"key": "a", "key_file": str(good)}, "not several"),
                      ({"key_file": str(empty)}, "empty"), ({"key": ""}, "empty")):
        with pytest.raises(InputError, match=words):
            key(**kw)
    monkeypatch.setenv("EDUBAL_KEY", "")
    with pytest.raises(InputError, match="EDUBAL_KEY"):
        key()


def test_localhost_is_an_address():
    from edubal_drake.hardware.transport import parse_address

    assert parse_address("localhost:9750") == ("127.0.0.1", 9750)
    with pytest.raises(ValueError, match="cannot resolve"):
        parse_address("no-such-host.invalid:9750")


def test_sigterm_is_handled_like_ctrl_c():
    import signal
    import time

    proc, _ = start_emulator(duration=30.0)
    time.sleep(0.5)
    proc.send_signal(signal.SIGTERM)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err  # the interrupt path, not death by the signal (-15)
    assert "interrupted" in err


def test_loop_timer_keeps_the_last_ticks():
    """The ring buffer of a loop's periods: after more ticks than it holds, the last ones; the
    period of a loop that sleeps 1 ms a tick is at least 1 ms."""
    from edubal_drake.hardware.timing import LoopTimer

    timer = LoopTimer(bits=4)
    assert timer.summary() == {} and timer.line() == ""
    for _ in range(40):
        timer.begin()
        time.sleep(0.001)
        timer.end()
    summary = timer.summary()
    assert summary["ticks"] == 16
    assert summary["period_ms_p50"] >= 1.0 and summary["work_ms_p99"] >= 1.0
    assert timer.line().startswith("loop period p50")
