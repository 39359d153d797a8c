"""The robot over loopback: both loops, External mode, attacks on the link, real time under load.

Real-time tests (marker ``realtime``) keep both cores busy with two bounded load processes
(``busy_machine``) and check at the end that the load really ran. A monitor above the loops'
priority on each CPU records the times that CPU ran nothing at user level (the hypervisor or
the kernel); a test that fails during one of 20 ms or more is run again, at most four times,
and reported NOT VERIFIED when every attempt failed so (tests/conftest.py); every other
failure fails.
"""

from __future__ import annotations

import csv
import math
import os
import re
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from edubal_drake.controllers import ControllerConfig
from edubal_drake.hardware import protocol as P
from edubal_drake.hardware.host_link import HostLink
from edubal_drake.hardware.interface import (
    LINK_STATS_NAMES,
    LINK_STATUS_NAMES,
    HardwareInterface,
    LinkConfig,
)
from edubal_drake.hardware.remote_firmware import RemoteFirmware
from edubal_drake.hardware.run import build_hardware_loop, build_remote_loop, run_hardware_loop
from edubal_drake.hardware.transport import SerialTransport, UdpTransport
from edubal_drake.params import Params

from .conftest import REPO, run_cli

KEY = b"lab-robot-3-key-0123"
# Busy until the time is up or the test process is gone.
BURN = ("import os, time\nparent, end = os.getppid(), time.monotonic() + {seconds}\n"
        "while time.monotonic() < end and os.getppid() == parent:\n"
        "    for _ in range(100000): pass\n")


# The machine monitor of one CPU, until stdin closes: one process per CPU, pinned to it
# (argv[2]), at SCHED_FIFO priority 50 (above the loops' 10) where permitted. (1) It asks to
# wake every 1 ms and appends every wake-up later than 10 ms to the file argv[1] as
# "stall CPU START SECONDS" (time.monotonic, system-wide): at that priority on its own CPU no
# process here can hold it off, so such a gap is that CPU running nothing at user level (the
# hypervisor ran something else, whether or not its steal accounting shows it, or the kernel
# was in a long non-preemptible stretch, e.g. tearing down an exiting process), and for that
# long the code under test did not run there either, whichever process it was. (2) Its CPU's
# steal time (/proc/stat) every 5 ms: it prints the total and the most lost in any 0.1 s [ms],
# and appends "steal CPU START SECONDS" when over 20 ms were lost within 0.1 s. Seen here: on
# 2026-12-20 the hypervisor's bursts of 50-70 ms on one CPU made the External-mode test miss
# 50 ms of telemetry without any whole-machine stall; on 2026-12-21 CI saw a robot tick 54 ms
# late while steal accounting showed at most 20 ms of one CPU in 0.1 s (the reason for (1)
# being per CPU). (3) Its CPU's speed: every 0.1 s it times a fixed loop (about 0.1 ms; at its
# priority nothing here preempts it) and appends "slow CPU START SECONDS" when three probes in
# a row took over twice the fastest one of the test: the hypervisor ran that CPU at under half
# speed (a busy neighbour, throttling) without taking it away, and the code under test ran as
# slowly. Seen on 2026-12-21: the robot's median work per tick at 1.0-1.2 ms in some runs and
# 0.5-0.7 ms in others of the same code, with no stall or steal at all.
MACHINE_MONITOR = ("import os, sys, threading, time\n"
                   "cpu = int(sys.argv[2])\n"
                   "log = open(sys.argv[1], 'a', buffering=1)\n"
                   "try:\n"
                   "    os.sched_setaffinity(0, {cpu})\n"
                   "    os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(50))\n"
                   "    log.write(f'policy fifo {cpu}\\n')\n"
                   "except OSError:\n"
                   "    log.write(f'policy normal {cpu}\\n')\n"
                   "ms = 1000.0 / os.sysconf('SC_CLK_TCK')\n"
                   "def steal():\n"
                   "    for l in open('/proc/stat'):\n"
                   "        if l.startswith(f'cpu{cpu} '):\n"
                   "            return int(l.split()[8]) * ms\n"
                   "done = threading.Event()\n"
                   "threading.Thread(target=lambda: (sys.stdin.read(), done.set()), daemon=True).start()\n"
                   "last = time.monotonic()\n"
                   "samples = [(last, steal())]\n"
                   "k, logged = 0, 0.0\n"
                   "probes, fastest, slow_since, slow_count, probe_at = 0, 1e9, 0.0, 0, last\n"
                   "while not done.is_set():\n"
                   "    time.sleep(0.001)\n"
                   "    now = time.monotonic()\n"
                   "    if now - last > 0.010:\n"
                   "        log.write(f'stall {cpu} {last:.6f} {now - last:.6f}\\n')\n"
                   "    if now - samples[-1][0] >= 0.005:\n"
                   "        samples.append((now, steal()))\n"
                   "        while samples[k][0] < now - 0.1:\n"
                   "            k += 1\n"
                   "        burst = samples[-1][1] - samples[k][1]\n"
                   "        if burst > 20.0 and now - logged > 0.05:\n"
                   "            log.write(f'steal {cpu} {samples[k][0]:.6f} {burst / 1000:.6f}\\n')\n"
                   "            logged = now\n"
                   "    if now - probe_at >= 0.1:\n"
                   "        probe_at, t0 = now, time.perf_counter()\n"
                   "        for _ in range(3000): pass\n"
                   "        took = time.perf_counter() - t0\n"
                   "        probes += 1\n"
                   "        fastest = min(fastest, took)\n"
                   "        if probes > 10 and took > 2.0 * fastest:\n"
                   "            slow_since = slow_since if slow_count else now - 0.1\n"
                   "            slow_count += 1\n"
                   "            if slow_count == 3:\n"
                   "                log.write(f'slow {cpu} {slow_since:.6f} {now - slow_since:.6f}\\n')\n"
                   "        else:\n"
                   "            slow_count = 0\n"
                   "    last = now\n"
                   "samples.append((time.monotonic(), steal()))\n"
                   "worst, j = 0.0, 0\n"
                   "for t, s in samples:\n"
                   "    while samples[j][0] < t - 0.1:\n"
                   "        j += 1\n"
                   "    worst = max(worst, s - samples[j][1])\n"
                   "print(samples[-1][1] - samples[0][1], worst)\n")


class BusyMachine:
    """The load processes of a real-time test and what the machine monitors saw."""

    def __init__(self, procs: list, monitor_log: Path, cpus: int):
        self.procs = procs
        self.monitor_log = monitor_log
        self.cpus = cpus

    def stalls(self, start: float, end: float, longer_than: float) -> list[tuple[float, float]]:
        """(start, seconds) of the times one CPU ran nothing at user level, lost that much to
        the hypervisor within 0.1 s, or ran at under half speed, longer than ``longer_than``
        seconds, that overlap [start, end] (time.monotonic); none unless every CPU's monitor
        ran at a real-time priority (else a gap may be the load)."""
        lines = self.monitor_log.read_text().splitlines() if self.monitor_log.exists() else []
        if sum(line.startswith("policy fifo") for line in lines) < self.cpus:
            return []
        found = []
        for line in lines:
            if line.startswith(("stall ", "steal ", "slow ")):
                t, gap = (float(v) for v in line.split()[2:])
                if gap > longer_than and t < end and t + gap > start:
                    found.append((t, gap))
        return sorted(found)


def _cpu_times() -> tuple[int, int]:
    """(idle, total) jiffies of all CPUs since boot (/proc/stat)."""
    values = [int(v) for v in open("/proc/stat").readline().split()[1:]]
    return values[3] + values[4], sum(values[:8])


@pytest.fixture
def busy_machine(tmp_path_factory):
    """Two CPU-bound processes (one per core) for the length of the test, at most 240 s each.
    Afterwards the proof that the machine was busy: its CPUs were idle less than 10 % of the
    time, and each load process got at least a quarter of a core. A failure while a CPU ran
    nothing at user level (``BusyMachine.stalls``) is retried (tests/conftest.py)."""
    idle0, total0 = _cpu_times()
    cpus = sorted(os.sched_getaffinity(0))
    monitor_log = tmp_path_factory.mktemp("machine") / "monitor.log"
    monitors = [subprocess.Popen([sys.executable, "-c", MACHINE_MONITOR, str(monitor_log),
                                  str(cpu)], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                 text=True) for cpu in cpus]
    procs = [subprocess.Popen([sys.executable, "-c", BURN.format(seconds=240)])
             for _ in range(os.cpu_count() or 2)]
    start = time.monotonic()
    try:
        yield BusyMachine(procs, monitor_log, len(cpus))
        wall = time.monotonic() - start
        reports = [m.communicate("", timeout=30)[0].split() for m in monitors]
        # shown with a failure (captured output of the teardown)
        stalls = BusyMachine(procs, monitor_log, len(cpus)).stalls(start, math.inf, 0.010)
        if all(len(r) == 2 for r in reports):
            policies = sorted(line for line in monitor_log.read_text().splitlines()
                              if line.startswith("policy"))
            print(f"hypervisor steal during the test: "
                  f"{sum(float(r[0]) for r in reports):.0f} ms (all CPUs) in {wall:.1f} s, at "
                  f"most {max(float(r[1]) for r in reports):.0f} ms of one CPU in 0.1 s; a CPU "
                  f"running nothing at user level, stolen or at under half speed for over 10 ms: "
                  f"{', '.join(f'{g * 1e3:.0f} ms at +{t - start:.2f} s' for t, g in stalls) or 'never'}"
                  f" ({'; '.join(policies)})")
        else:
            print(f"machine monitor: no reading ({reports!r})")
        idle1, total1 = _cpu_times()
        assert (idle1 - idle0) < 0.1 * (total1 - total0), "the machine was not kept busy"
        ticks = os.sysconf("SC_CLK_TCK")
        for proc in procs:
            fields = open(f"/proc/{proc.pid}/stat").read().rsplit(")", 1)[1].split()
            cpu = (int(fields[11]) + int(fields[12])) / ticks  # utime + stime
            assert cpu > 0.25 * wall, f"a load process used {cpu:.1f} s of {wall:.1f} s"
    finally:
        for proc in [*procs, *monitors]:
            proc.kill()
            proc.wait()


def start_emulator(*args: str, duration: float = 8.0):
    """``edubal emulate`` on a free loopback port; returns (process, port)."""
    proc = subprocess.Popen([sys.executable, "-m", "edubal_drake", "emulate", "--bind",
                             "127.0.0.1:0", "--duration", str(duration), "--wait", "60", *args],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=REPO)
    line = proc.stdout.readline()
    match = re.search(r"listening on 127\.0\.0\.1:(\d+)", line)
    assert match, line + proc.stderr.read()
    return proc, int(match.group(1))


def host_loop(port: int, key: bytes | None = None, watchdog_periods: int = 50):
    """The firmware on the host (``--loop host``)."""
    params = Params()
    params.supervisor.start_armed = True
    transport = UdpTransport(("127.0.0.1", 0), ("127.0.0.1", port))
    interface = HardwareInterface(params, transport, LinkConfig(key=key,
                                                                watchdog_periods=watchdog_periods))
    return build_hardware_loop(params, ControllerConfig(type="lqr4"), interface)


def remote_loop(port: int, key: bytes | None = None, watchdog_periods: int = 10):
    """External mode: the firmware on the robot, this host at 200 Hz."""
    transport = UdpTransport(("127.0.0.1", 0), ("127.0.0.1", port))
    remote = RemoteFirmware(transport, LinkConfig(key=key, period=0.005,
                                                  watchdog_periods=watchdog_periods))
    return build_remote_loop(remote)


def assert_balanced(theta: np.ndarray, signals: dict, context: str = "") -> None:
    """The body never reaches the supervisor's fall limits (the paper's angle limiter), the
    firmware stays enabled, and the typical deviation from upright is small. ``context``
    (the emulator's summary, say) is shown when it fails."""
    params = Params()
    sup, eq = params.supervisor, params.robot.equilibrium_tilt
    status = signals["link_status"]
    why = (f"max telemetry age {np.max(status[:, 1]):.3f} s, link faults at "
           f"{np.nonzero(status[:, 0] > 0.5)[0][:5]}, host period max "
           f"{np.max(status[:, 6]):.2f} ms; {context[-900:]}")
    assert np.all((theta > math.radians(sup.theta_min_deg))
                  & (theta < math.radians(sup.theta_max_deg))), f"the robot fell: {why}"
    assert np.all(signals["status"][:, 0] > 0.5), f"supervisor fault: {why}"
    assert np.median(np.abs(theta - eq)) < math.radians(1.0), why


def read_true_state(path):
    rows = list(csv.reader(open(path)))
    return rows[0], np.array(rows[1:], dtype=float)


def robot_period(out: str) -> tuple[float, float]:
    """The emulator's loop period p50 and p99 [ms] from its summary."""
    match = re.search(r"loop period p50 ([\d.]+) ms, p99 ([\d.]+)", out)
    assert match, out
    return float(match.group(1)), float(match.group(2))


# ---------------------------------------------------------------------------- real time
@pytest.mark.realtime
@pytest.mark.parametrize("loss,code", [(0.0, "python"), (0.1, "python"), (0.1, "c")])
def test_firmware_on_the_robot_balances_and_is_tuned_live(tmp_path, busy_machine, loss, code):
    """External mode on a busy machine: the robot runs its firmware, the host sends setpoints,
    writes a PI gain (acknowledged, in force) and logs the firmware's signals. Code c: the C
    firmware with its own link (edubal_link.c) behind the emulated ESP8266 bridge."""
    proc, port = start_emulator("--loss", str(loss), "--csv", str(tmp_path / "truth.csv"),
                                "--key", KEY.decode(), "--firmware", code, duration=6.0)
    try:
        loop = remote_loop(port, KEY)

        def write(loop):
            reply = loop.interface.link.request_parameter(32, 0.35)  # pi.kp
            assert reply is not None and reply.result == 0 and reply.value == pytest.approx(0.35)
            refused = loop.interface.link.request_parameter(32, 500.0)
            assert refused.result == 2 and refused.value == pytest.approx(0.35)

        t, signals = run_hardware_loop(loop, 4.0, on_connect=write)
    finally:
        out, err = proc.communicate(timeout=60)
    assert proc.returncode == 0, err
    names, truth = read_true_state(tmp_path / "truth.csv")
    assert truth[-1, 0] > 5.9  # the robot ran its whole time
    held = truth[truth[:, 0] <= 3.8]  # the host stops at 4 s and disarms: motors off
    assert_balanced(held[:, names.index("theta")], signals, out)
    stale = signals["link_status"][:, 0] > 0.5
    assert not np.any(stale), (  # the link never went stale
        f"stale at t = {t[stale][:5]}, telemetry age {signals['link_status'][stale, 1][:5]}, "
        f"host period {signals['link_status'][stale, 6][:5]} ms; robot: {out[-600:]}")
    stats = dict(zip(LINK_STATS_NAMES, signals["link_stats"][-1]))
    assert stats["telemetry_loss"] == pytest.approx(loss, abs=0.03)
    assert "parameter writes" in out
    # the loop timing of both ends is in the log (edubal run --csv): robot work, host period.
    # The robot's work is logged, not judged here: it is the emulator's own simulation of the
    # robot's physics, whose speed is this machine's (0.5-1.2 ms median on 2026-12-21, run to
    # run, same code); whether the 1 ms loop keeps time is the period check below.
    status = dict(zip(LINK_STATUS_NAMES, signals["link_status"].T))
    work = status["robot_work_ms"][1:]  # before the first STATE: 0
    assert np.all(np.isfinite(work)) and np.median(work) > 0.0
    assert np.median(status["host_period_ms"]) == pytest.approx(5.0, abs=0.5)
    p50, p99 = robot_period(out)
    assert 0.9 < p50 < 1.1 and p99 < 3.0, out[-300:]  # the robot's 1 ms loop, on a busy machine


@pytest.mark.realtime
@pytest.mark.parametrize("loss", [0.0, 0.1])
def test_firmware_on_the_host_balances_through_the_emulator(tmp_path, busy_machine, loss):
    """``--loop host``: the firmware here, the station behind the protocol, a busy machine."""
    proc, port = start_emulator("--loop", "host", "--loss", str(loss), "--csv",
                                str(tmp_path / "truth.csv"), "--key", KEY.decode(), duration=6.0)
    try:
        loop = host_loop(port, KEY)
        t, signals = run_hardware_loop(loop, 5.0)
    finally:
        out, err = proc.communicate(timeout=60)
    assert proc.returncode == 0, err
    names, truth = read_true_state(tmp_path / "truth.csv")
    held = truth[truth[:, 0] <= 4.9]  # the host stops (and disarms) at 5 s
    assert held[-1, 0] > 4.8
    assert_balanced(held[:, names.index("theta")], signals,
                    f"{out} | host {loop.interface.timer.line()}")
    # The link adds about two periods to the 1 kHz wheel-speed loop, which enlarges the backlash
    # limit cycle and its drift (docs/protocol.md): it stays under a metre.
    assert np.max(np.abs(held[:, names.index("x")])) < 1.0
    stats = dict(zip(LINK_STATS_NAMES, signals["link_stats"][-1]))
    assert stats["telemetry_loss"] == pytest.approx(loss, abs=0.03)  # robot -> host direction
    assert stats["rtt_median_ms"] < 5.0
    assert loop.interface.watchdog_trips == 0
    if loss == 0:  # (with loss, the final disarm may be lost and the timeout stops it instead)
        assert "command timeouts 0" in out
    assert 0.9 < robot_period(out)[0] < 1.1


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
def test_cut_link_trips_the_host_watchdog_within_its_time(busy_machine):
    """Host loop; the emulator stops at 3 s (a cut link): within the watchdog time (30 ms) the
    host's commands are zero, an ARM(0) goes out and ``status`` reports the fault; it latches.
    The emulator's 3 s count from the session; the host's clock starts after its connection
    and its simulator's start-up (0.1-0.25 s on a busy machine: CI saw the trip at 2.80 s of
    the host's time), so the trip is placed by the telemetry's age, not by the host's clock."""
    proc, port = start_emulator("--loop", "host", duration=3.0)
    try:
        loop = host_loop(port, watchdog_periods=30)
        sent, arms = spy_on_commands(loop)
        t, signals = run_hardware_loop(loop, 4.0)
    finally:
        out, _ = proc.communicate(timeout=60)
    status = signals["link_status"]
    tripped = np.nonzero(status[:, 0] > 0.5)[0]
    why = (f"tripped at {t[tripped[0]] if tripped.size else None} s | {out} | host "
           f"{loop.interface.timer.line()}")
    # tripped near the end, and because the telemetry stopped: its age then over 30 ms
    assert tripped.size and 2.5 < t[tripped[0]] < 3.3, why
    assert status[tripped[0], 1] >= 0.030 - 0.002, why
    assert np.all(status[tripped[0]:, 0] > 0.5)  # latched
    assert loop.interface.watchdog_trips == 1
    last_telemetry = loop.interface.last_telemetry_time
    first_zero = next(ts for ts, v in sent if ts > last_telemetry and v == (0.0, 0.0))
    assert first_zero - last_telemetry <= 0.030 + 0.005
    assert all(v == (0.0, 0.0) for ts, v in sent if ts > first_zero)
    assert [a for ts, a in arms if ts > last_telemetry][0] == 0  # it disarms as well


@pytest.mark.realtime
def test_high_loss_trips_both_watchdogs(busy_machine):
    """Host loop, balancing, then 97 % loss each way from 1 s on: the host's watchdog zeroes its
    commands, and the robot's own command timeout stops the motors as well."""
    proc, port = start_emulator("--loop", "host", "--loss", "0.97", "--impair-after", "1.0",
                                duration=4.0)
    try:
        loop = host_loop(port, watchdog_periods=30)
        t, signals = run_hardware_loop(loop, 3.0)
    finally:
        out, _ = proc.communicate(timeout=60)
    assert loop.interface.watchdog_trips == 1
    tripped = np.nonzero(signals["link_status"][:, 0] > 0.5)[0]
    assert 1.0 < t[tripped[0]] < 1.5
    assert int(re.search(r"command timeouts (\d+)", out).group(1)) >= 1


@pytest.mark.realtime
def test_reordering_jitter_is_not_loss_and_the_robot_stays_up(tmp_path, busy_machine):
    """40 +- 20 ms of one-way delay each way (20 ms + up to 40 ms, uniform): frames arrive far out
    of order. The reorder window takes them (the v1 link called 72 % of them lost and the robot
    fell); the robot, running its own firmware, balances; nothing is reported lost."""
    proc, port = start_emulator("--delay", "20", "--jitter", "40", "--key", KEY.decode(),
                                "--csv", str(tmp_path / "truth.csv"), duration=5.0)
    try:
        loop = remote_loop(port, KEY, watchdog_periods=40)
        t, signals = run_hardware_loop(loop, 4.0)
    finally:
        out, _ = proc.communicate(timeout=60)
    names, truth = read_true_state(tmp_path / "truth.csv")
    held = truth[truth[:, 0] <= 3.8]  # the host stops at 4 s and disarms
    assert_balanced(held[:, names.index("theta")], signals, out)
    stats = dict(zip(LINK_STATS_NAMES, signals["link_stats"][-1]))
    assert stats["telemetry_loss"] < 0.02
    assert 40.0 < stats["rtt_median_ms"] < 140.0  # the delay is real
    dropped = re.search(r"dropped (.*?); sessions", out).group(1)
    assert "stale" not in dropped  # nothing fell out of the window


FLOOD = """
import random, socket, struct, sys, time, zlib
port, session, version = int(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3])
rng = random.Random(7)
frames = []
for i in range(20000):
    if i % 2:
        frames.append(rng.randbytes(rng.randint(1, 120)))
    else:  # a well-formed ARM(1) of the live session, CRC recomputed, the tag guessed
        body = (struct.pack("<HBBBHIIQH", 0xBAED, version, 8, 1, 1, session, 10**6 + i, 0, 1)
                + b"\\x01" + rng.randbytes(8))
        frames.append(body + struct.pack("<I", zlib.crc32(body)))
sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
start = time.monotonic()
for i, frame in enumerate(frames):
    sock.sendto(frame, ("127.0.0.1", port))
    if i % 2000 == 1999:  # 20 000 in 0.1 s: 2 000 every 10 ms
        time.sleep(max(0.0, start + 0.01 * (i + 1) / 2000 - time.monotonic()))
print(time.monotonic() - start)
"""


RECORDED_HELLOS = """
import socket, sys, time
port, path, seconds = int(sys.argv[1]), sys.argv[2], float(sys.argv[3])
frames = [bytes.fromhex(line) for line in open(path).read().split()]
sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
start, i = time.monotonic(), 0
while time.monotonic() < start + seconds:
    for _ in range(200):  # 200 every 10 ms: 20 000 a second
        sock.sendto(frames[i % len(frames)], ("127.0.0.1", port))
        i += 1
    time.sleep(max(0.0, start + 0.01 * i / 200 - time.monotonic()))
print(i, time.monotonic() - start)
"""


def _external_mode_under_attack(tmp_path, at: float, attack):
    """The emulator (signed, 6 s, its true state in tmp_path/truth.csv) in External mode with
    this host for 4 s; at ``at`` s of the host's clock another process starts:
    ``python -c *attack(port, loop)``. Returns (time, signals, the emulator's output, what
    the attacker printed, or None if it never started)."""
    proc, port = start_emulator("--key", KEY.decode(), "--csv", str(tmp_path / "truth.csv"),
                                duration=6.0)
    attacker = []
    try:
        loop = remote_loop(port, KEY)

        def start_attack(context):
            if not attacker and context.get_time() >= at:
                attacker.append(subprocess.Popen([sys.executable, "-c", *attack(port, loop)],
                                                 stdout=subprocess.PIPE, text=True))

        t, signals = run_hardware_loop(loop, 4.0, on_step=start_attack, step=0.05)
    finally:
        out, _ = proc.communicate(timeout=60)
        said = attacker[0].communicate(timeout=60)[0] if attacker else None
    return t, signals, out, said


@pytest.mark.realtime
def test_recorded_hellos_at_20k_a_second_leave_the_robot_loop_on_time(tmp_path, busy_machine):
    """Issue 22: 300 HELLOs a host sent while the robot was off (valid tags, nonces never seen)
    replayed at 20 000 a second for 2 s by another process while the host runs External mode
    on a busy machine. Each would cost a COOKIE (about 15 us); the robot answers at most
    ``cookies_per_tick`` a tick, so its 1 ms loop keeps time, the host's telemetry never goes
    stale, the robot balances and nobody else gets a session."""
    from edubal_drake.hardware.emulator import RobotConfig

    earlier = P.HostEndpoint(RobotConfig().robot_id, KEY)
    recorded = tmp_path / "hellos.txt"
    recorded.write_text("\n".join(earlier.hello(0).hex() for _ in range(300)))
    t, signals, out, said = _external_mode_under_attack(
        tmp_path, 1.5, lambda port, loop: [RECORDED_HELLOS, str(port), str(recorded), "2.0"])
    sent = said.split() if said is not None else ["0", "inf"]
    assert int(sent[0]) >= 30000 and float(sent[1]) < 2.5  # the replay ran at about 20k/s
    names, truth = read_true_state(tmp_path / "truth.csv")
    held = truth[truth[:, 0] <= 3.8]
    assert_balanced(held[:, names.index("theta")], signals, out)
    assert np.all(signals["link_status"][:, 0] < 0.5), out[-400:]  # never stale (50 ms)
    p50, p99 = robot_period(out)
    assert 0.9 < p50 < 1.1 and p99 < 3.0, out[-400:]
    dropped = re.search(r"dropped \{(.*?)\}; sessions", out).group(1)
    assert "hello_budget" in dropped, out[-400:]  # the replay was seen, beyond the budget
    assert "sessions 1;" in out


@pytest.mark.realtime
def test_a_flood_of_datagrams_leaves_the_robot_loop_and_the_link_alone(tmp_path, busy_machine):
    """20 000 datagrams in 0.1 s from a process without the key (half random bytes, half
    well-formed frames of the live session with a recomputed CRC and a guessed tag) while the
    host runs External mode: the robot keeps its 1 ms loop, the host's telemetry never goes
    stale (v1: gaps of 52-242 ms and a tripped watchdog), the robot balances."""
    t, signals, out, said = _external_mode_under_attack(
        tmp_path, 2.0, lambda port, loop: [  # the session id sniffed from the air
            FLOOD, str(port), str(loop.interface.link.endpoint.session.id), str(P.VERSION)])
    flood_seconds = float(said) if said is not None else math.inf
    assert flood_seconds < 0.25
    names, truth = read_true_state(tmp_path / "truth.csv")
    held = truth[truth[:, 0] <= 3.8]  # the host stops at 4 s and disarms
    assert_balanced(held[:, names.index("theta")], signals, out)
    age = signals["link_status"][:, 1]
    assert np.all(signals["link_status"][:, 0] < 0.5)  # never stale (50 ms)
    assert np.max(age[t > 2.0]) < 0.03  # telemetry gaps during and after the flood [s]
    p50, p99 = robot_period(out)
    assert 0.9 < p50 < 1.1 and p99 < 3.0
    dropped = re.search(r"dropped \{(.*?)\}; sessions", out).group(1)
    assert "signature" in dropped and "magic" in dropped  # the flood was seen and refused
    assert "sessions 1;" in out  # nobody else got a session


# ---------------------------------------------------------------------------- the robot side
class _Rig:
    """An emulated robot ticked by hand with a fake clock, a host (HostLink) and an attacker
    (a raw socket that records everything the host sends) on loopback."""

    def __init__(self, loop: str = "host", timeout_ms: float = 20.0, key: bytes | None = KEY,
                 code: str = "python", impairments=None, modular: bool = False, nonce=None):
        from edubal_drake.hardware.emulator import EmulatedRobot, RobotConfig
        from edubal_drake.hardware.impairment import Impairments

        self.now = [0.0]
        self.clock = lambda: self.now[0]
        self.robot_udp = UdpTransport(("127.0.0.1", 0))
        self.config = RobotConfig(robot_id=3, key=key, loop=loop, command_timeout_ms=timeout_ms,
                                  impairments=impairments or Impairments())
        params = Params()
        params.supervisor.start_armed = True
        params.firmware.code = code  # "c": the C firmware and its own link (edubal_link.c)
        self.robot = EmulatedRobot(params, self.robot_udp, self.config, clock=self.clock,
                                   modular=modular, nonce=nonce)
        self.recorded: list[bytes] = []
        self.host = self.new_host(key)

    def new_host(self, key=KEY):
        transport = UdpTransport(("127.0.0.1", 0), self.robot_udp.address)
        original = transport.send

        def recording(frame, address=None):
            self.recorded.append(frame)
            original(frame, address)

        transport.send = recording
        kind = P.MsgType.TELEMETRY if self.config.loop == "host" else P.MsgType.STATE
        mode = P.LOOP_HOST if self.config.loop == "host" else P.LOOP_ROBOT
        return HostLink(transport, 3, key, mode, kind, clock=self.clock)

    def step(self, n: int = 1):
        for _ in range(n):
            self.now[0] += 0.001
            time.sleep(0.0002)  # let loopback deliver
            self.robot.tick()

    def connect(self, host=None):
        host = host or self.host
        for _ in range(1000):
            host.hello(self.now[0])
            self.step()
            frames = host.receive(self.now[0])
            if host.connected:
                self.step(2)
                host.receive(self.now[0])
                return host
            del frames
        raise AssertionError("no session")

    def send(self, message, host=None):
        (host or self.host).send(message, self.now[0])

    def voltage(self):
        return self.robot._gate.get_output_port().Eval(
            self.robot._gate.GetMyContextFromRoot(self.robot.context))

    def replay(self, frames, source=None):
        attacker = source or UdpTransport(("127.0.0.1", 0), self.robot_udp.address)
        for frame in frames:
            attacker.send(frame)
        return attacker


def test_arm_frames_alone_do_not_feed_the_command_timeout():
    """Host loop, armed and driven, then only ARM(1) every ms: the robot still stops and disarms
    one command timeout after the last MOTOR_COMMAND."""
    rig = _Rig(timeout_ms=20.0)
    rig.connect()
    rig.send(P.Arm(1))
    rig.step()
    for _ in range(10):
        rig.send(P.MotorCommand((3.0, 3.0)))
        rig.step()
    assert rig.robot.link.armed and rig.voltage() == pytest.approx([3.0, 3.0])
    last_command = rig.now[0]
    while rig.robot.link.armed and rig.now[0] < last_command + 0.1:
        rig.send(P.Arm(1))
        rig.step()
    assert not rig.robot.link.armed and rig.voltage() == pytest.approx([0.0, 0.0])
    assert rig.now[0] - last_command <= 0.022


def test_robot_side_command_timeout_and_frame_rejection():
    """Host loop: the rules of docs/protocol.md, each broken once."""
    rig = _Rig(timeout_ms=20.0)
    host = rig.connect()
    link = rig.robot.link
    rig.send(P.Arm(1))
    for _ in range(100):
        rig.send(P.MotorCommand((3.0, 3.0)))
        rig.step()
    assert rig.voltage() == pytest.approx([3.0, 3.0]) and link.armed
    before = dict(link.counters.dropped)
    s = host.endpoint.session
    forged = [
        P.encode_frame(P.MotorCommand((9.0, 9.0)), 4, s.id, s.seq + 1, 0, s.mac),  # robot id
        P.encode_frame(P.MotorCommand((9.0, 9.0)), 3, s.id, s.seq + 2, 0),  # unsigned
        P.encode_frame(P.MotorCommand((9.0, 9.0)), 3, s.id, s.seq + 3, 0, KEY),  # long-term key
        P.encode_frame(P.MotorCommand((9.0, 9.0)), 3, s.id + 1, s.seq + 4, 0, s.mac),  # session
        P.encode_frame(P.MotorCommand((9.0, 9.0)), 3, s.id, 1, 0, s.mac),  # far behind: stale
        rig.recorded[-1],  # the host's last command again: a duplicate
    ]
    bad = bytearray(P.encode_frame(P.MotorCommand((9.0, 9.0)), 3, s.id, s.seq + 5, 0, s.mac))
    bad[27] ^= 0x10
    rig.replay(forged + [bytes(bad)])
    rig.step()
    assert rig.voltage() == pytest.approx([3.0, 3.0])
    new = {k: v - before.get(k, 0) for k, v in link.counters.dropped.items()
           if v != before.get(k, 0)}
    assert new == {"robot_id": 1, "unsigned": 1, "signature": 1, "session": 1, "stale": 1,
                   "duplicate": 1, "crc": 1}
    last_valid = rig.now[0]
    while link.armed and rig.now[0] < last_valid + 0.1:  # the host goes silent
        rig.step()
    assert not link.armed and rig.voltage() == pytest.approx([0.0, 0.0])
    assert 0.019 < rig.now[0] - last_valid <= 0.022
    frames = host.receive(rig.now[0])
    last = [f.message() for f in frames if f.type == P.MsgType.TELEMETRY][-1]
    assert last.status & P.STATUS_COMMAND_TIMEOUT and not last.status & P.STATUS_ARMED
    rig.send(P.MotorCommand((3.0, 3.0)))  # commands without a new ARM are ignored
    rig.step()
    assert rig.voltage() == pytest.approx([0.0, 0.0])
    # the telemetry period: 5 ms means one telemetry frame every fifth tick
    reply = host.request_parameter(2, 5000.0, sleep=lambda _: rig.step())
    assert reply.result == 0
    host.receive(rig.now[0])
    rig.step(40)
    frames = host.receive(rig.now[0])
    assert sum(f.type == P.MsgType.TELEMETRY for f in frames) == 8


def test_a_new_session_with_the_firmware_on_the_host_stops_the_motors_until_armed():
    """Host loop: a re-connect (another host, or the same after a restart) must not inherit
    the old session's voltage: the motors stop until an ARM(1) of the new session, and the new
    commands apply although their sequence numbers start again at 1."""
    rig = _Rig(timeout_ms=50.0)
    rig.connect()
    rig.send(P.Arm(1))
    for _ in range(100):
        rig.send(P.MotorCommand((3.0, 3.0)))
        rig.step()
    assert rig.voltage() == pytest.approx([3.0, 3.0])
    second = rig.connect(rig.new_host())
    assert not rig.robot.link.armed and rig.voltage() == pytest.approx([0.0, 0.0])
    second.send(P.MotorCommand((1.0, 1.0)), rig.now[0])  # not armed in this session yet
    rig.step()
    assert rig.voltage() == pytest.approx([0.0, 0.0])
    second.send(P.Arm(1), rig.now[0])
    second.send(P.MotorCommand((1.5, -1.5)), rig.now[0])
    rig.step()
    assert rig.voltage() == pytest.approx([1.5, -1.5])


def test_replay_after_host_silence_does_not_rearm_or_drive():
    """v1 finding: after 1.2 s of host silence, recorded ARM(1) and motor commands re-armed the
    robot and drove it. Now every recorded frame is a duplicate or stale in its session."""
    rig = _Rig(timeout_ms=20.0)
    rig.connect()
    rig.send(P.Arm(1))
    for _ in range(30):
        rig.send(P.MotorCommand((4.0, 4.0)))
        rig.step()
    assert rig.voltage() == pytest.approx([4.0, 4.0])
    recorded = list(rig.recorded)
    rig.step(1200)  # 1.2 s of silence: the robot timed out and disarmed
    assert not rig.robot.link.armed
    accepted = rig.robot.link.counters.accepted
    for chunk in range(0, len(recorded), 10):  # replayed as they were sent
        rig.replay(recorded[chunk:chunk + 10])
        rig.step()
        assert rig.voltage() == pytest.approx([0.0, 0.0]) and not rig.robot.link.armed
    assert rig.robot.link.counters.accepted == accepted  # not one frame


def test_replay_after_a_robot_restart_neither_arms_nor_locks_out_the_host():
    """v1 finding: frames of the previous session armed a restarted robot and locked it onto
    the attacker's address. Now they belong to another session; the real host connects."""
    from edubal_drake.hardware.emulator import EmulatedRobot

    rig = _Rig(timeout_ms=50.0)
    rig.connect()
    rig.send(P.Arm(1))
    for _ in range(20):
        rig.send(P.MotorCommand((2.0, 2.0)))
        rig.step()
    recorded = list(rig.recorded)
    # the robot restarts on the same address
    address = rig.robot_udp.address
    rig.robot_udp.close()
    rig.robot_udp = UdpTransport(address)
    params = Params()
    params.supervisor.start_armed = True
    rig.robot = EmulatedRobot(params, rig.robot_udp, rig.config, clock=rig.clock)
    attacker = rig.replay(recorded)
    rig.step(5)
    link = rig.robot.link
    assert not link.armed and link.host is None
    assert rig.voltage() == pytest.approx([0.0, 0.0])
    # the recorded first HELLO got a COOKIE (to the attacker), which only a key holder can use
    assert len([d for d, _ in attacker.receive()]) <= 1
    # the real host notices the silence and opens a new session
    host = rig.new_host()
    rig.connect(host)
    assert link.host == host.transport.address and link.endpoint.sessions_confirmed == 1
    host.send(P.Arm(1), rig.now[0])
    host.send(P.MotorCommand((1.0, 1.0)), rig.now[0])
    rig.step()
    assert link.armed and rig.voltage() == pytest.approx([1.0, 1.0])


@pytest.mark.parametrize("code", ["python", "c"])
def test_a_new_host_takes_over_after_a_crash_and_a_stranger_cannot(code):
    """v1: the source lock never expired. Now a host with the key re-connects from any address
    and the session (and the telemetry) moves to it; without the key, no session. The same
    for the C firmware's own link (code c)."""
    rig = _Rig(loop="robot", code=code)
    rig.connect()
    rig.send(P.Arm(1))
    rig.step(5)
    assert rig.robot.link.armed
    for _ in range(30):  # driving: 0.3 m/s
        rig.send(P.Setpoint(0.0, 0.0, 0.3, 0.0))
        rig.step()
    # the first laptop crashes; a second one with the key connects from another port
    second = rig.new_host()
    rig.connect(second)
    assert rig.robot.link.host == second.transport.address
    # the old session's setpoint is gone; the new host's (sequence numbers from 1 again) apply
    assert list(rig.robot.link.setpoint) == [0.0, 0.0, 0.0, 0.0]
    second.send(P.Setpoint(0.0, 0.0, -0.1, 0.5), rig.now[0])
    rig.step(3)
    states = [f.message() for f in second.receive(rig.now[0]) if f.type == P.MsgType.STATE]
    assert states and states[-1].command == pytest.approx((0.0, 0.0, -0.1, 0.5))
    assert rig.robot.link.armed  # the robot kept balancing through the change
    stranger = rig.new_host(key=b"guessed-key-but-wrong")
    for _ in range(50):
        stranger.hello(rig.now[0], force=True)
        rig.step()
        stranger.receive(rig.now[0])
    assert not stranger.connected and rig.robot.link.host == second.transport.address
    assert rig.robot.link.counters.dropped["signature"] == 50  # and no budget used up:
    third = rig.new_host()  # a host with the key still connects at once
    rig.connect(third)
    assert rig.robot.link.host == third.transport.address


@pytest.mark.parametrize("crowd", ["recordings", "forgeries", "junk"])
def test_first_hellos_beyond_the_tick_budget_go_unanswered_and_a_host_still_gets_in(crowd):
    """Issue 22 (the Python robot's tick under recorded HELLOs, session 12's review): each
    first HELLO with a valid tag is answered with a COOKIE (two HMACs, an encoding and a send,
    about 15 us here), and 64 a tick (the read budget) took the emulator's tick past 1 ms.
    Now a tick's first HELLOs are taken in random order, at most ``hello_checks_per_tick``
    tag-checked and ``cookies_per_tick`` answered. 64 a tick pushed ahead of the host's HELLO
    (a first-come budget would never answer it): recordings of a host with the key (valid
    tags: they take the answers), forgeries (another key: they take only tag checks), junk of
    a HELLO's length (zeros: dropped for their magic, not budgeted). Three hosts one after
    another each get their session within 1 s at 100 HELLOs a second (against recordings 8 in
    65 a try: none of them in 1 s, 2e-6); never more COOKIEs a tick than the budget, never one
    for a forgery; the robot's random source seeded, so the same choices every run."""
    import random

    crowd_of = {"recordings": P.HostEndpoint(3, KEY),
                "forgeries": P.HostEndpoint(3, b"another key, 16 bytes or more")}
    if crowd == "junk":
        hellos = [bytes(len(P.HostEndpoint(3, KEY).hello(0)))] * 300
    else:
        hellos = [crowd_of[crowd].hello(0) for _ in range(300)]
    seeded = random.Random(5)
    rig = _Rig(loop="robot", nonce=seeded.randbytes)
    link = rig.robot.link
    budget = rig.config.cookies_per_tick
    assert budget < rig.config.hello_checks_per_tick < 64
    cookies, to_crowd = [], [0]
    original = link.transport.send

    def counting(data, dest):
        if P.decode_frame(data).type == P.MsgType.COOKIE:
            cookies[-1] += 1
            to_crowd[0] += dest[0] == "127.0.0.2"
        original(data, dest)

    link.transport.send = counting
    k, waits = 0, []
    for _ in range(3):
        host, start = rig.new_host(), rig.now[0]
        while not host.connected and rig.now[0] < start + 1.0:
            for _ in range(64):  # pushed ahead of what the socket brings this tick
                link.inbound.push(hellos[k % len(hellos)], ("127.0.0.2", 40000 + k % 500),
                                  rig.now[0])
                k += 1
            if len(cookies) % 10 == 0:
                host.hello(rig.now[0], force=True)
            cookies.append(0)
            rig.step()
            host.receive(rig.now[0])
        waits.append(rig.now[0] - start)
        assert host.connected, f"no session in 1 s; COOKIEs a tick: {max(cookies)}; {waits}"
    dropped = link.counters.dropped
    assert max(cookies) <= budget  # never more answers than the budget
    if crowd == "recordings":
        assert sum(cookies) >= 0.9 * budget * len(cookies)  # and the budget was used
        assert dropped["hello_budget"] >= (64 - rig.config.hello_checks_per_tick) * len(cookies)
    else:
        assert to_crowd[0] == 0  # no answer for a forgery or junk
    if crowd == "forgeries":
        assert rig.config.hello_checks_per_tick * len(cookies) >= dropped["signature"] \
            >= 0.9 * rig.config.hello_checks_per_tick * len(cookies)
    if crowd == "junk":
        assert "hello_budget" not in dropped and dropped["magic"] == 64 * len(cookies)
        assert max(waits) < 0.013  # its first HELLO (sent within 10 ticks) answered at once


@pytest.mark.parametrize("spoof", ["attacker", "host", "few-beyond", "many", "many-beyond"])
@pytest.mark.parametrize("code", ["python", "c"])
def test_recorded_hellos_at_20k_a_second_leave_the_robot_reachable(code, spoof):
    """Issue 22.1: every HELLO a host sent while the robot was off (valid tags, nonces the robot never
    saw) and everything the host sent to connect, replayed at 20 000 datagrams a second (20 a
    millisecond). v2 charged its session budget to each and a new host needed 10 s to connect;
    the first v3 answered them with COOKIEs, rate-limited per address and in all, which
    recordings sent from the host's own address or from many forged ones used up (session 11's
    review: 0 of 30 cookies). Sent from the attacker's address, from the host's (``host``), from
    8 forged ones and from 500 (``few-beyond``, ``many``; ``-beyond``: 3000 recordings, more
    than the C robot's bridge remembers): the connected host's telemetry never pauses and its
    own frames keep reaching the robot, a re-connecting host (a new laptop, another address) has
    its session within 1 s, and the attacker never gets one. Code c: the C firmware's link
    behind the emulated bridge and its serial line; with ``many-beyond`` every datagram is new
    to the bridge and its 64 tags stay busy with forged addresses, so a new address gets none
    while the flood lasts (docs/protocol.md: the serial line's limit): the new host connects
    within 1 s of its end, 1.5 s in, and the connected host is served throughout."""
    earlier = P.HostEndpoint(3, KEY)  # a host's attempts while the robot was off
    before = [earlier.hello(0) for _ in range(3000 if spoof.endswith("beyond") else 300)]
    flood_ends = 1.5 if (code, spoof) == ("c", "many-beyond") else math.inf
    rig = _Rig(loop="robot", code=code)
    first = rig.connect()
    recorded = list(rig.recorded) + before
    attacker = UdpTransport(("127.0.0.1", 0), rig.robot_udp.address)
    link = rig.robot.link

    def send(data, i):
        if spoof == "attacker":
            attacker.send(data)
        else:  # forged source addresses: straight onto the robot's network input
            port = first.transport.address[1] if spoof == "host" else \
                40000 + i % (8 if spoof == "few-beyond" else 500)
            if rig.now[0] >= start + flood_ends:
                return
            link.inbound.push(data, ("127.0.0.1", port), rig.now[0])

    second, connected_at, last_state, gap = None, None, rig.now[0], 0.0
    beats, echoes = 0, 0
    start = rig.now[0]
    k = 0
    while rig.now[0] < start + 3.0:
        for _ in range(20):  # 20 000 a second
            send(recorded[k % len(recorded)], k)
            k += 1
        if second is None and rig.now[0] >= start + 0.5:
            second = rig.new_host()  # the laptop restarted: a new address, fresh nonces
            asked_at = rig.now[0]
        if second is not None and not second.connected:
            second.hello(rig.now[0])
        elif second is not None and connected_at is None:
            connected_at = rig.now[0]
        if (second is None or not second.connected) and round(rig.now[0] * 1000) % 10 == 0:
            # the connected host's own traffic at 100 Hz (as a setpoint stream): at 1 kHz it
            # alone would take 65 % of the C robot's serial line, and the robot's echoes of
            # its backlog, released at once, would crowd the telemetry out
            first.send(P.Heartbeat(int(rig.now[0] * 1e6)), rig.now[0])
            beats += 1
        rig.step()
        if second is not None:
            second.receive(rig.now[0])
        frames = first.receive(rig.now[0])
        echoes += sum(f.type == P.MsgType.HEARTBEAT for f in frames)
        if any(f.type == P.MsgType.STATE for f in frames):
            gap, last_state = max(gap, rig.now[0] - last_state), rig.now[0]
        if connected_at is not None:
            break
    assert k >= 20 * 500  # the attack ran
    assert gap < 0.05  # the connected host was never cut off while it had the session
    assert echoes >= beats - 3, (echoes, beats)  # and its frames reached the robot
    waited = rig.now[0] - max(asked_at, start + min(flood_ends, 3.0))
    assert connected_at is not None and connected_at - max(
        asked_at, start + min(flood_ends, 3.0)) < 1.0, f"the new host waited {waited:.2f} s"
    for _ in range(100):  # the new session's first frame on its way (the C robot's line,
        if link.host == second.transport.address:  # shared with the flood's addresses)
            break
        rig.step()
        second.receive(rig.now[0])
    assert link.host == second.transport.address
    assert link.endpoint.sessions_confirmed == 2  # the two hosts, nobody else
    if code == "python":  # every recorded first HELLO was answered: no budget refused one
        assert link.endpoint.cookies_sent >= 300 and "rate" not in link.counters.dropped


def test_the_bridge_drops_a_datagram_it_took_in_lately_and_nothing_else():
    """The C robot's bridge drops repeats before they take a tag or the line: every frame the
    protocol makes is new to it (whole frames end in their own CRC, so a CRC of the datagram
    would call them all equal), one flipped bit makes a new datagram, and it forgets after
    RECENT_FRAMES others."""
    from edubal_drake.hardware.c_link import RECENT_FRAMES, Bridge

    bridge = Bridge()
    host = P.HostEndpoint(3, KEY)
    frames = [host.hello(0) for _ in range(500)]
    assert not any(bridge.repeated(f) for f in frames)
    assert all(bridge.repeated(f) for f in frames)
    flipped = bytearray(frames[0])
    flipped[30] ^= 1
    assert not bridge.repeated(bytes(flipped))
    for i in range(RECENT_FRAMES):
        bridge.repeated(i.to_bytes(4, "little"))
    assert not bridge.repeated(frames[0])


def test_a_flood_of_the_current_hosts_own_recordings_leaves_it_served_on_the_c_robot():
    """Issue 22 (session 12's review, open until session 16): more distinct datagrams than the
    bridge remembers (2048), sent from the C robot's current host's own address, filled that
    host's queue on the bridge, so its own frames waited or were dropped while the flood
    lasted. The bridge now reads, from the robot's own frames, its current session, the
    sessions it offered and the newest sequence number it acknowledged, and drops before
    any tag or the line what the robot would refuse for that alone. Here: an earlier host's
    session and the current host's own, 1500 setpoints each (3000 recordings, every one new
    to the bridge's memory when it comes round again), replayed at 20 000 a second from the
    current host's address for 2 s: its telemetry never pauses 50 ms, every heartbeat it
    sends is answered (the last few may still be on their way when the run stops; before
    this change none of 200 was), and the recordings are dropped as stale, not as
    overflow."""
    rig = _Rig(loop="robot", code="c")
    link = rig.robot.link
    earlier = rig.connect(rig.new_host())
    for i in range(1500):
        earlier.send(P.Setpoint(0.0, 0.0, 0.0, 0.0), rig.now[0])
        rig.step()
        earlier.receive(rig.now[0])
    host = rig.connect()  # the current host takes over: the earlier session is refused now
    assert link.host == host.transport.address
    for i in range(1500):
        host.send(P.Setpoint(0.0, 0.0, 0.0, 0.0), rig.now[0])
        rig.step()
        host.receive(rig.now[0])
    recorded = [f for f in rig.recorded if P.decode_frame(f).session != 0]
    assert len(recorded) >= 3000 > 2048  # more than the bridge remembers
    before = dict(link.counters.dropped)
    start, last_state, gap, beats, echoes, k = rig.now[0], rig.now[0], 0.0, 0, 0, 0
    while rig.now[0] < start + 2.0:
        for _ in range(20):  # 20 000 a second, from the host's own address
            link.inbound.push(recorded[k % len(recorded)], host.transport.address, rig.now[0])
            k += 1
        if round(rig.now[0] * 1000) % 10 == 0:
            host.send(P.Heartbeat(int(rig.now[0] * 1e6)), rig.now[0])
            beats += 1
        rig.step()
        frames = host.receive(rig.now[0])
        echoes += sum(f.type == P.MsgType.HEARTBEAT for f in frames)
        if any(f.type == P.MsgType.STATE for f in frames):
            gap, last_state = max(gap, rig.now[0] - last_state), rig.now[0]
    dropped = {key: n - before.get(key, 0) for key, n in link.counters.dropped.items()}
    assert k >= 39000
    assert gap < 0.05, (gap, dropped)
    assert echoes >= beats - 3, (echoes, beats, dropped)
    assert link.host == host.transport.address
    # nearly all the flood refused for its session or its age (the newest 64 of the host's
    # own pass as fresh to the bridge; the robot drops them as duplicates)
    assert dropped.get("bridge_stale", 0) >= 0.95 * k, dropped
    assert dropped.get("bridge_overflow", 0) < 0.01 * k, dropped


def test_the_bridge_refuses_only_what_the_robot_would():
    """The bridge's rules case by case (the C link's against them: the next test): before
    it has heard the robot it passes every well-formed datagram; then a frame of an
    offered session, of the current one within the replay window and a first HELLO pass, and
    a frame of another session or 64 sequence numbers behind the acknowledged one does not
    (edubal_window_check: an offset of 64 is stale); malformed datagrams never pass. When an
    offer becomes the session the offers before it go (the robot drops its pending offers
    then); later ones are kept, 16 deep, beyond the robot's 4: an offer the robot may still
    hold is never refused (the flood test above runs the real exchange)."""
    from edubal_drake.hardware.c_link import REPLAY_WINDOW, ROBOT_OFFERS, Bridge

    bridge = Bridge()
    host = P.HostEndpoint(3, KEY)
    hello = host.hello(0)

    def frame(session, seq):
        return P.encode_frame(P.Heartbeat(0), 3, session, seq, 0, KEY)

    assert bridge.refused(frame(7, 1)) is None  # nothing heard yet: the robot decides
    assert bridge.refused(b"\x00" * 40) == "malformed"
    assert bridge.refused(hello[:10]) == "malformed"
    bridge.learn(P.encode_frame(P.Welcome(bytes(16), bytes(16), 1), 3, 7, 0, 0, KEY))
    assert bridge.refused(frame(7, 1)) is None  # offered
    state = P.RobotState(ack_seq=500)
    bridge.learn(P.encode_frame(state, 3, 7, 1, 0, KEY))  # 7 is current, 500 acknowledged
    assert bridge.refused(frame(7, 500 - REPLAY_WINDOW + 1)) is None
    assert bridge.refused(frame(7, 501)) is None
    assert bridge.refused(frame(7, 500 - REPLAY_WINDOW)) == "stale"
    assert bridge.refused(frame(7, 0)) == "stale"
    assert bridge.refused(frame(8, 1000)) == "stale"  # never offered
    assert bridge.refused(hello) is None  # a first HELLO: no session yet
    assert bridge.refused(P.encode_frame(P.Heartbeat(0), 4, 7, 900, 0, KEY)) == "malformed"
    bridge.learn(P.encode_frame(P.Welcome(bytes(16), bytes(16), 1), 3, 9, 0, 0, KEY))
    assert bridge.refused(frame(9, 1)) is None  # a new offer while 7 runs
    bridge.learn(P.encode_frame(P.Welcome(bytes(16), bytes(16), 1), 3, 10, 0, 0, KEY))
    bridge.learn(P.encode_frame(P.RobotState(ack_seq=3), 3, 9, 1, 0, KEY))  # 9 confirmed
    assert bridge.refused(frame(7, 5000)) == "stale"  # the session before
    assert bridge.refused(frame(9, 2)) is None
    assert bridge.refused(frame(10, 1)) is None  # offered after 9's WELCOME: may be pending
    for session in range(100, 115):  # 15 newer offers: 10 is still one of the last 16
        bridge.learn(P.encode_frame(P.Welcome(bytes(16), bytes(16), 1), 3, session, 0, 0, KEY))
    assert bridge.refused(frame(10, 1)) is None
    bridge.learn(P.encode_frame(P.Welcome(bytes(16), bytes(16), 1), 3, 115, 0, 0, KEY))
    assert bridge.refused(frame(10, 1)) == "stale"  # the 17th pushed it out
    assert bridge.refused(frame(115, 1)) is None
    # a bridge restarted while the robot runs session 7 with an offer it made before: it
    # passes unknown sessions until it has seen a confirmation or ROBOT_OFFERS WELCOMEs
    restarted = Bridge()
    restarted.learn(P.encode_frame(P.RobotState(ack_seq=500), 3, 7, 1, 0, KEY))
    assert restarted.refused(frame(8, 1)) is None  # may be the robot's earlier offer
    for session in range(200, 200 + ROBOT_OFFERS):
        restarted.learn(P.encode_frame(P.Welcome(bytes(16), bytes(16), 1), 3, session, 0, 0, KEY))
    assert restarted.refused(frame(8, 1)) == "stale"
    # a robot given another id: its HELLOs pass, its answers teach the bridge the new id
    assert restarted.refused(P.HostEndpoint(5, KEY).hello(0)) is None
    restarted.learn(P.encode_frame(P.Welcome(bytes(16), bytes(16), 1), 5, 300, 0, 0, KEY))
    assert restarted.refused(P.encode_frame(P.Heartbeat(0), 5, 300, 1, 0, KEY)) is None
    assert ROBOT_OFFERS == int(re.search(r"#define EDUBAL_PENDING (\d+)", (
        Path(__file__).parents[1] / "firmware" / "edubal_protocol.h").read_text()).group(1))


def test_what_the_bridge_refuses_the_c_robot_drops_for_that_reason():
    """The bridge against the robot behind it (its filters off, so every datagram reaches
    the C link): through hosts connecting, taking over and sending, a handshake left open (its
    offer pending), a host's confirming frame, recordings of everything sent, frames of
    another robot, truncated and foreign datagrams and forgeries of old sequence numbers,
    each datagram the bridge would refuse is one the robot drops, for the bridge's reason
    (length, magic, version, robot id; session, stale), and none the robot accepts is
    refused."""
    rig = _Rig(loop="robot", code="c")
    link = rig.robot.link
    link.bridge_filters = False
    # ("bridge": the C link's own verdict on a serial frame too short to hold a frame)
    reasons = {"malformed": {"bridge", "length", "magic", "version", "robot_id"},
               "stale": {"session", "stale"}}
    checked = {"malformed": 0, "stale": 0, None: 0}

    def judge(datagram, source):
        verdict = link.bridge.refused(datagram)
        accepted, dropped = link.counters.accepted, dict(link.counters.dropped)
        link.inbound.push(datagram, source, rig.now[0])
        rig.step()
        new = {k for k, n in link.counters.dropped.items() if n > dropped.get(k, 0)}
        if verdict is not None:
            assert link.counters.accepted == accepted, (verdict, P.decode_frame(datagram))
            assert new and new <= reasons[verdict], (verdict, new)
        checked[verdict] += 1

    def exchange(host, n):
        for _ in range(n):
            host.send(P.Setpoint(0.0, 0.0, 0.0, 0.0), rig.now[0])
            rig.step()
            host.receive(rig.now[0])

    a = rig.connect(rig.new_host())
    exchange(a, 150)
    b = rig.connect()
    exchange(b, 150)
    # a third host's handshake, left open: its WELCOME sent, the offer pending
    c = rig.new_host()
    c.send = lambda message, now: None  # (HostLink confirms a WELCOME at once: not here)
    for _ in range(50):
        c.hello(rig.now[0])
        rig.step()
        c.receive(rig.now[0])
        if c.endpoint.session is not None:
            break
    assert c.endpoint.session is not None
    pending = c.endpoint.session
    confirm = P.encode_frame(P.Heartbeat(1), 3, pending.id, pending.seq + 1, 0, pending.mac)
    s = b.endpoint.session
    candidates = list(rig.recorded) + [
        P.encode_frame(P.Heartbeat(0), 4, s.id, s.seq + 1, 0, s.mac),  # another robot's
        P.encode_frame(P.Heartbeat(0), 3, s.id, 1, 0, s.mac)[:20],  # truncated
        bytes(60),  # foreign
        P.encode_frame(P.Heartbeat(0), 3, s.id, 2, 0, s.mac),  # old, forged anew
        P.encode_frame(P.Heartbeat(0), 3, s.id ^ 0x5A5A, 9, 0, s.mac),  # no such session
    ]
    for datagram in candidates:
        judge(datagram, b.transport.address)
    judge(confirm, c.transport.address)  # the open handshake's first frame: accepted
    assert link.host == c.transport.address
    for datagram in list(rig.recorded)[-400:]:  # and everything again, the session changed
        judge(datagram, c.transport.address)
    assert checked["stale"] >= 300 and checked["malformed"] >= 3 and checked[None] >= 5, checked


class _FirmwareValues:
    """What the running firmware holds: the Python firmware's contexts (modular: its blocks'
    parameters; fused: the block's tunable parts by FusedFirmware.tuned, read by their layout
    here) or the C firmware's configuration (in its app: the configuration is the app's first
    field)."""

    def __init__(self, rig):
        from edubal_drake.systems import fused_firmware as F
        from edubal_drake.systems import supervisor as S

        self.rig = rig
        #: values read by name: the C configuration, or the fused block's parameter vectors
        self.by_name = rig.robot.fused_firmware
        ctx = rig.robot.context
        firmware = rig.robot.firmware.diagram
        if rig.robot._c:
            block = firmware.GetSubsystemByName("fused_firmware")
            self.get = lambda name: block.library.config_get(block._app, name)[1]
        elif rig.robot.fused_firmware:
            block = firmware.GetSubsystemByName("fused_firmware")

            def value(i):
                return block.tuned(block.GetMyContextFromRoot(ctx))[i]

            table = {"pi_kp": lambda: value(0)[F._KP:F._KP + 1],
                     "pi_ki": lambda: value(0)[F._KI:F._KI + 1],
                     "law_d": lambda: value(1),
                     "supervisor.theta_max": lambda: value(3)[S._C_HI:S._C_HI + 1]}
            self.get = lambda name: table[name]()
        else:
            self.pi = firmware.GetSubsystemByName("wheel_speed_pi")
            self.law = firmware.GetSubsystemByName("controller")
            self.sup = firmware.GetSubsystemByName("supervisor")
            self.ctx = ctx

    def pi_gains(self):
        if self.by_name:
            return float(self.get("pi_kp")[0]), float(self.get("pi_ki")[0])
        return tuple(self.pi.gains(self.pi.GetMyContextFromRoot(self.ctx)))

    def gains(self):
        if self.by_name:
            return -self.get("law_d")[:4]
        return self.law.gains(self.law.GetMyContextFromRoot(self.ctx))

    def theta_max(self):
        if self.by_name:
            return float(self.get("supervisor.theta_max")[0])
        c = self.sup.GetMyContextFromRoot(self.ctx).get_numeric_parameter(0).get_value()
        from edubal_drake.systems import supervisor as S

        return float(c[S._C_HI])


@pytest.mark.parametrize("code", ["python", "python-modular", "c"])
def test_parameters_are_range_checked_on_the_robot_and_applied_at_a_tick(code):
    """External mode parameter table: each write is checked on the robot, answered with the
    value in force, and changes the running firmware at the next tick (the Python firmware's
    context, fused as the emulator runs it or modular, or the C firmware's configuration
    through its own link)."""
    rig = _Rig(loop="robot", code=code.split("-")[0], modular=code.endswith("modular"))
    assert rig.robot.fused_firmware != code.endswith("modular")
    host = rig.connect()
    values = _FirmwareValues(rig)

    def request(pid, value=None):
        return host.request_parameter(pid, value, sleep=lambda _: rig.step())

    from edubal_drake.controllers import Lqr, design_controller
    from edubal_drake.design import motor_pi_gains

    # the firmware's gains as designed (independent of what either firmware holds)
    kp0, ki0 = motor_pi_gains(Params())
    assert values.pi_gains() == pytest.approx((kp0, ki0), rel=1e-6)
    assert request(32).value == pytest.approx(kp0, rel=1e-6)
    assert request(32, 0.25).result == 0
    assert values.pi_gains() == pytest.approx((0.25, ki0), rel=1e-6)
    K0 = design_controller(Lqr(type="lqr4"), Params()).state_feedback
    assert values.gains() == pytest.approx(K0, rel=1e-6)
    assert request(18).value == pytest.approx(K0[2], rel=1e-6)  # K[2]
    assert request(18, 0.5 * K0[2]).result == 0
    assert values.gains()[2] == pytest.approx(0.5 * K0[2], rel=1e-6)
    limit = request(49, 25.0)  # supervisor.theta_max_deg
    assert limit.result == 0 and limit.value == pytest.approx(25.0, rel=1e-6)
    assert values.theta_max() == pytest.approx(math.radians(25.0), rel=1e-6)
    # refusals: out of range, below the equilibrium tilt (Params' own rule), NaN, unknown,
    # a gain index the law does not have
    assert (request(32, 1000.0).result, request(32, 1000.0).value) == (2, pytest.approx(0.25))
    assert request(49, 5.0).result == 2
    assert request(32, math.nan).result == 3
    assert request(999, 1.0).result == 1
    assert request(16 + 7, 1.0).result == 4
    assert rig.robot.link.param_writes == 3


def test_the_host_loop_has_no_firmware_parameters():
    rig = _Rig(loop="host")
    host = rig.connect()
    reply = host.request_parameter(32, 0.3, sleep=lambda _: rig.step())
    assert reply.result == 4
    assert host.request_parameter(3, 6.0, sleep=lambda _: rig.step()).result == 0  # link: ok


@pytest.mark.parametrize("code", ["python", "c"])
def test_a_host_for_the_wrong_loop_is_told_so(code):
    from edubal_drake.hardware.host_link import WrongLoopMode

    rig = _Rig(loop="robot", code=code)
    host = HostLink(UdpTransport(("127.0.0.1", 0), rig.robot_udp.address), 3, KEY, P.LOOP_HOST,
                    P.MsgType.TELEMETRY, clock=rig.clock)
    with pytest.raises(WrongLoopMode, match="--loop robot"):
        rig.connect(host)


@pytest.mark.parametrize("code", ["python", "c"])
def test_remote_firmware_gain_sliders_become_parameter_writes(code):
    """Meshcat's gain sliders in External mode: changed gains go out as PARAM_SETs."""
    from edubal_drake.hardware.controls import MeshcatControls

    rig = _Rig(loop="robot", code=code)
    transport = UdpTransport(("127.0.0.1", 0), rig.robot_udp.address)
    remote = RemoteFirmware(transport, LinkConfig(key=KEY, robot_id=3, period=0.005),
                            clock=rig.clock)
    rig.connect(remote.link)
    remote.nominal_gains = np.array([1.0, 2.0, 3.0, 4.0])
    controls = MeshcatControls(Params())
    loop = build_remote_loop(remote, command_source=controls.source)
    on_step = controls.make_on_step(loop)
    controls.meshcat.SetSliderValue("K[1]", 2.5)
    on_step(loop.diagram.CreateDefaultContext())
    assert remote._outbox == [P.ParamSet(17, 2.5)]


def test_serial_round_trip_over_a_pty():
    """COBS frames through a pseudo-terminal: pyserial on one end, raw bytes on the other."""
    master, slave = os.openpty()
    try:
        robot = SerialTransport(os.ttyname(slave))
        command = P.encode_frame(P.MotorCommand((1.0, -1.0)), 1, 5, 7, 0)
        os.write(master, b"\x13\x37garbage\x00" + P.cobs_encode(command) + b"\x00")
        received = []
        for _ in range(100):
            received += robot.receive()
            if received:
                break
            time.sleep(0.01)
        assert [P.decode_frame(d).message() for d, _ in received] == [P.MotorCommand((1.0, -1.0))]
        assert robot.framing_errors == 1
        telemetry = P.encode_frame(P.Telemetry(wheel_angle=(0.5, 0.25)), 1, 5, 8, 1000)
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

    def receive(self, limit=0):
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


SERIAL_BRIDGE = """
import os, select, sys
from edubal_drake.hardware.timing import realtime_priority
a, b = int(sys.argv[1]), int(sys.argv[2])
parent = os.getppid()
with realtime_priority():
    while os.getppid() == parent:
        ready, _, _ = select.select([a, b], [], [], 0.05)
        for fd in ready:
            try:
                os.write(b if fd == a else a, os.read(fd, 65536))
            except (BlockingIOError, OSError):  # a full line drops bytes, like a real UART
                pass
"""


@pytest.mark.realtime
def test_balances_over_a_serial_line(tmp_path, busy_machine):
    """The whole stack over COBS serial: emulator on one pty, host on another, bytes bridged by
    a process of its own at real-time priority (the wire: on a busy machine a bridge thread
    in this process starved, and the robot fell once in ten runs)."""
    ends = [os.openpty() for _ in range(2)]  # (master, slave) for the robot and the host
    for master, _ in ends:
        os.set_blocking(master, False)
    bridge = subprocess.Popen([sys.executable, "-c", SERIAL_BRIDGE, str(ends[0][0]),
                               str(ends[1][0])], pass_fds=(ends[0][0], ends[1][0]), cwd=REPO)
    proc = subprocess.Popen([sys.executable, "-m", "edubal_drake", "emulate", "--serial",
                             os.ttyname(ends[0][1]), "--loop", "host", "--duration", "4",
                             "--wait", "30", "--csv",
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
        out, _ = proc.communicate(timeout=60)
        bridge.kill()
        bridge.wait()
        for master, slave in ends:
            os.close(master)
            os.close(slave)
    names, truth = read_true_state(tmp_path / "truth.csv")
    held = truth[truth[:, 0] <= 2.9]
    assert_balanced(held[:, names.index("theta")], signals, out)
    stats = dict(zip(LINK_STATS_NAMES, signals["link_stats"][-1]))
    assert stats["telemetry_rate_hz"] > 950 and interface.watchdog_trips == 0


@pytest.mark.realtime
@pytest.mark.parametrize("loop", ["robot", "host"])
def test_run_exits_nonzero_and_says_why_when_the_robot_falls(tmp_path, busy_machine, loop):
    """A controller that pushes the wrong way (u = +30 theta), on the robot or on the host: the
    robot falls, the supervisor's angle limiter trips, and `edubal run` says so and exits 1."""
    controller = tmp_path / "wrong_way.yaml"
    controller.write_text("controller: {type: state_feedback, K: [0, 0, -30, 0]}\n")
    on_robot = ["--controller", str(controller)] if loop == "robot" else []
    proc, port = start_emulator("--loop", loop, *on_robot, duration=5.0)
    try:
        key_env = {k: v for k, v in os.environ.items() if k != "EDUBAL_KEY"}
        on_host = ["--controller", str(controller)] if loop == "host" else []
        run = subprocess.run([sys.executable, "-m", "edubal_drake", "run", "--robot",
                              f"localhost:{port}", "--loop", loop, *on_host, "--duration", "3"],
                             capture_output=True, text=True, cwd=REPO, timeout=120, env=key_env)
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
    good.write_bytes(b"lab-robot-3-key-0123\n")
    assert key(key_file=str(good)) == b"lab-robot-3-key-0123"
    monkeypatch.setenv("EDUBAL_KEY", "from-the-environment")
    assert key() == b"from-the-environment"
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


@pytest.mark.parametrize("code", ["python", "c"])
def test_forged_and_flipped_arm_frames_never_arm_the_robot(code):
    """Loop robot: a genuine ARM(1) with any one bit flipped, signed with the wrong key, for
    another robot or session, unsigned, stale or replayed: none arms the robot (the C
    firmware's own link as the Python one), each dropped for its reason (by the C robot's
    bridge for another robot or session); the genuine one arms it."""
    rig = _Rig(loop="robot", code=code)
    host = rig.connect()
    link = rig.robot.link
    s = host.endpoint.session
    genuine = P.encode_frame(P.Arm(1), 3, s.id, s.seq + 1, 0, s.mac)
    attacker = UdpTransport(("127.0.0.1", 0), rig.robot_udp.address)
    for i in range(len(genuine)):
        for bit in (0x01, 0x80):
            bad = bytearray(genuine)
            bad[i] ^= bit
            attacker.send(bytes(bad))
        rig.step()
        assert not link.armed, f"byte {i} flipped armed the robot"
    forged = [
        P.encode_frame(P.Arm(1), 4, s.id, s.seq + 2, 0, s.mac),  # another robot
        P.encode_frame(P.Arm(1), 3, s.id, s.seq + 3, 0),  # unsigned
        P.encode_frame(P.Arm(1), 3, s.id, s.seq + 4, 0, KEY),  # the long-term key
        P.encode_frame(P.Arm(1), 3, s.id ^ 0x5A5A, s.seq + 5, 0, s.mac),  # another session
        P.encode_frame(P.Arm(1), 3, s.id, 1, 0, s.mac),  # seq 1 again (the session's first)
    ]
    flipped = dict(link.counters.dropped)  # (the flips' drops: crc above all)
    for frame in forged:
        attacker.send(frame)
        rig.step()
    assert not link.armed
    dropped = {k: n - flipped.get(k, 0) for k, n in link.counters.dropped.items()}
    dropped["crc"] = flipped.get("crc", 0)
    # (the C robot's bridge drops another robot's frames and another session's before the
    # robot: it knows the robot's id and session from the robot's own frames)
    first = {"robot_id": "bridge_malformed", "session": "bridge_stale"} if code == "c" else {}
    for reason in ("robot_id", "unsigned", "signature", "session", "duplicate", "crc"):
        assert dropped.get(first.get(reason, reason), 0) >= 1, (reason, dropped)
    attacker.send(genuine)  # the genuine frame, from anywhere (signed: the tag proves it)
    rig.step(2)
    assert link.armed
    def repeats():  # the robot's window, or before it the C robot's bridge, drops a repeat
        return link.counters.dropped.get("duplicate", 0) + link.counters.dropped.get(
            "bridge_repeat", 0)

    accepted, duplicates = link.counters.accepted, repeats()
    attacker.send(genuine)  # once only
    rig.step(2)
    assert link.counters.accepted == accepted
    assert repeats() == duplicates + 1


def test_short_keys_are_refused_and_edubal_key_writes_a_good_one(tmp_path, monkeypatch):
    """Issue 22.3: a 15-byte key (from a file, the environment, the flag; at the endpoints and
    in the C link) is refused in one line naming how to make one; edubal key writes 64 hex
    digits (256 random bits) only its owner can read, never over a file; a key file others can
    read is used with a warning."""
    import argparse
    import stat

    from edubal_drake.cli import InputError, _key

    monkeypatch.delenv("EDUBAL_KEY", raising=False)
    short = tmp_path / "short.key"
    short.write_bytes(b"x" * 15 + b"\n")
    os.chmod(short, 0o600)

    def key(**kw):
        return _key(argparse.Namespace(**{"key": None, "key_file": None, **kw}))

    for kw in ({"key_file": str(short)}, {"key": "y" * 15}):
        with pytest.raises(InputError, match="15 bytes.*at least 16.*edubal key") as err:
            key(**kw)
        assert "\n" not in str(err.value)
    monkeypatch.setenv("EDUBAL_KEY", "z" * 15)
    with pytest.raises(InputError, match="EDUBAL_KEY: 15 bytes"):
        key()
    monkeypatch.delenv("EDUBAL_KEY")
    with pytest.raises(ValueError, match="at least 16"):
        P.HostEndpoint(3, b"q" * 15)
    with pytest.raises(ValueError, match="at least 16"):
        P.RobotEndpoint(3, b"q" * 15)
    from edubal_drake.hardware.emulator import EmulatedRobot, RobotConfig

    params = Params()
    params.firmware.code = "c"
    with pytest.raises(ValueError, match="at least 16"):  # the C link's own refusal (-3)
        EmulatedRobot(params, UdpTransport(("127.0.0.1", 0)), RobotConfig(key=b"q" * 15))
    # edubal key
    made = tmp_path / "robot.key"
    run = run_cli("key", str(made))
    assert run.returncode == 0, run.stderr
    text = made.read_text()
    assert re.fullmatch(r"[0-9a-f]{64}\n", text)
    assert stat.S_IMODE(os.stat(made).st_mode) == 0o600
    assert key(key_file=str(made)) == text.strip().encode()
    assert run_cli("key", str(tmp_path / "other.key")).returncode == 0
    assert (tmp_path / "other.key").read_text() != text  # random, not derived
    again = run_cli("key", str(made))
    assert again.returncode == 2 and "never overwritten" in again.stderr
    assert made.read_text() == text
    # readable by others: used, with a warning naming the fix
    os.chmod(made, 0o644)
    result = run_cli("emulate", "--key-file", str(made), "--bind", "127.0.0.1:0",
                     "--duration", "0.01", "--wait", "0.01")
    assert "can be read by group or others; chmod 600" in result.stderr


class _ScriptedLink:
    """A host's transport wired to a Python robot endpoint: what the host sends is accepted by
    the robot at once; what the host receives is what the test releases, in its order."""

    def __init__(self, robot):
        self.robot, self.inbox, self.peer = robot, [], "robot"

    def send(self, data, address=None):
        self.robot.accept(data, "host", 0)
        self.inbox.extend((d, "robot") for d, _ in self.robot.outbox)  # COOKIEs, WELCOMEs
        self.robot.outbox.clear()

    def receive(self, limit=0):
        out, self.inbox = self.inbox, []
        return out


def _tick(system, context):
    values = context.get_discrete_state().Clone()
    system._update(context, values)
    context.SetDiscreteState(values)


@pytest.mark.parametrize("loop", ["robot", "host"])
def test_telemetry_is_taken_in_sequence_order_across_ticks(loop):
    """Issue 22.4: a late, older frame (reordering, jitter) arriving a tick after a newer one
    never overrides it, on both host paths: a stale 'armed' STATE after a 'disarmed' one
    (RemoteFirmware), stale wheel angles after fresh ones (HardwareInterface)."""
    mode = P.LOOP_ROBOT if loop == "robot" else P.LOOP_HOST
    robot = P.RobotEndpoint(3, KEY, mode)
    transport = _ScriptedLink(robot)
    now = [1.0]
    config = LinkConfig(key=KEY, robot_id=3, period=0.005)
    system = (RemoteFirmware(transport, config, clock=lambda: now[0]) if loop == "robot" else
              HardwareInterface(Params(), transport, config, clock=lambda: now[0]))
    link = system.link
    link.hello(now[0], force=True)
    link.receive(now[0])  # the COOKIE: the second HELLO goes out
    link.receive(now[0])  # the WELCOME; the host's first frame of the session switches the robot
    assert link.connected and robot.session is not None
    context = system.CreateDefaultContext()
    system.get_input_port(0).FixValue(context, np.zeros(system.get_input_port(0).size()))
    if loop == "robot":
        old = robot.frame(P.RobotState(status=P.STATUS_ARMED, mode=1, supervisor_flags=1), 0)
        new = robot.frame(P.RobotState(status=0, mode=0), 1000)

        def reading():
            return context.get_discrete_state().get_value()[system._n + 2]  # robot status
        expected = 0
    else:
        old = robot.frame(P.Telemetry(wheel_angle=(1.0, 1.0), status=P.STATUS_ARMED), 0)
        new = robot.frame(P.Telemetry(wheel_angle=(2.0, 2.0), status=P.STATUS_ARMED), 1000)

        def reading():
            return system.GetOutputPort("wheel_angle").Eval(context)[0]
        expected = 2.0
    transport.inbox.append((new, "robot"))
    now[0] += 0.005
    _tick(system, context)
    assert reading() == expected
    transport.inbox.append((old, "robot"))  # the older frame, a tick late
    now[0] += 0.005
    _tick(system, context)
    assert reading() == expected, "a late older frame overrode a newer one"


def test_under_the_emulators_jitter_and_reordering_the_host_never_sees_a_false_disarm():
    """Issue 22.4 end to end: External mode (RemoteFirmware, what ``edubal run`` runs) against
    the emulated robot with 20 ms + up to 40 ms of delay and 5 % reordering each way. STATE
    frames overtake each other all the time, and the 'disarmed' ones sent before the ARM(1)
    took effect arrive after 'armed' ones; the host reads the robot's state in sequence order,
    so it never reports that the robot disarmed itself (v2 host: ``edubal run`` exited 1 in 1
    of 6 runs), and the robot really stayed armed throughout."""
    from edubal_drake.hardware.impairment import Impairments

    rig = _Rig(loop="robot", impairments=Impairments(delay_ms=20.0, jitter_ms=40.0,
                                                     reorder=0.05))
    transport = UdpTransport(("127.0.0.1", 0), rig.robot_udp.address)
    remote = RemoteFirmware(transport, LinkConfig(key=KEY, robot_id=3, period=0.005,
                                                  watchdog_periods=40), clock=rig.clock)
    rig.connect(remote.link)
    context = remote.CreateDefaultContext()
    remote.get_input_port(0).FixValue(context, np.zeros(remote.get_input_port(0).size()))
    armed_at, armed_ticks = None, 0
    for k in range(3000):  # 3 s; the host's update every 5 ms
        if k % 5 == 0:
            _tick(remote, context)
        rig.step()
        if rig.robot.link.armed:
            armed_at = rig.now[0] if armed_at is None else armed_at
            armed_ticks += 1
        else:
            assert armed_at is None, "the robot disarmed"
    assert armed_at is not None and armed_ticks > 2500
    reordered = rig.robot.link.outbound.stats["reordered"]
    assert reordered > 10  # the robot's frames really came out of order
    assert remote.robot_disarms == [], f"false disarms at {remote.robot_disarms}"


@pytest.mark.parametrize("code", ["python", "c"])
def test_an_arm_older_than_the_one_in_force_is_ignored(code):
    """Issue 22.2: an ARM(1) held back inside the reorder window and delivered after the
    host's ARM(0) must not re-arm the robot (newest wins), on both robots."""
    rig = _Rig(loop="robot", code=code)
    host = rig.connect()
    link = rig.robot.link
    host.send(P.Arm(1), rig.now[0])
    rig.step(3)
    assert link.armed
    held = host.endpoint.frame(P.Arm(1), 0)  # an ARM(1) the attacker keeps back
    disarm = host.endpoint.frame(P.Arm(0), 0)  # the host's next frame: ARM(0)
    attacker = UdpTransport(("127.0.0.1", 0), rig.robot_udp.address)
    attacker.send(disarm)
    rig.step(3)
    assert not link.armed
    attacker.send(held)  # delivered late, still inside the replay window
    rig.step(3)
    assert not link.armed, "an ARM(1) older than the ARM(0) in force re-armed the robot"
    host.send(P.Arm(1), rig.now[0])  # a new ARM(1) arms again
    rig.step(3)
    assert link.armed


@pytest.mark.parametrize("code", ["python", "c"])
def test_a_disarm_counts_only_when_telemetry_acknowledges_the_arm0(code):
    """Issue 22.2: someone on the path drops the host's ARM(0)s and releases a 'disarmed'
    state frame it held back from before the arming: no confirmation (HostLink.disarm is
    False, the robot still armed); with the ARM(0)s delivered, a frame acknowledging one
    confirms it."""
    rig = _Rig(loop="robot", code=code)
    host = rig.connect()
    link = rig.robot.link
    transport = host.transport
    receive, send = transport.receive, transport.send
    held = []
    transport.receive = lambda limit=10000: held.extend(receive(limit)) or []  # held back
    rig.step(2)
    host.receive(rig.now[0])
    transport.receive = receive
    assert held and not link.armed  # state frames of the disarmed robot, never delivered
    host.send(P.Arm(1), rig.now[0])
    rig.step(3)
    host.receive(rig.now[0])
    assert link.armed
    transport.send = lambda frame, address=None: (  # the path drops ARM frames
        None if frame[3] == int(P.MsgType.ARM) else send(frame, address))
    release = [held]
    transport.receive = lambda limit=10000: (release.pop() if release else []) + receive(limit)
    assert host.disarm(timeout=0.1, sleep=lambda _: rig.step()) is False
    assert link.armed  # no ARM(0) arrived
    transport.send, transport.receive = send, receive
    assert host.disarm(timeout=0.2, sleep=lambda _: rig.step()) is True
    assert not link.armed
