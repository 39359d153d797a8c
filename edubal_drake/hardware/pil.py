"""Processor in the loop: the robot's firmware cross-compiled for a Cortex-M4F, run in QEMU.

The firmware core (``edubal_fw.c``, ``edubal_math.c``, ``edubal_app.c``, ``edubal_link.c``),
compiled by Debian's ``arm-none-eabi-gcc`` for a Cortex-M4F with its single-precision FPU (the
flags of ``make cross``), is linked with ``firmware/pil/edubal_pil.c`` into a bare-metal image for
QEMU's ``mps2-an386`` board. It is fed, tick by tick, the sensor readings and commands that
the software-in-the-loop simulation gave the host's float build (:func:`record`), and writes
back every tick's state, outputs and motor voltages: :func:`compare` checks them bit for bit
against the host build's (:func:`run_host`). Both run the same source, with the firmware's
own sine, cosine and arc tangent (``edubal_math.h``), so no C library decides a bit.

Cost (:func:`tick_costs`): QEMU with ``-icount shift=0`` advances its virtual clock by one
nanosecond an instruction and the SysTick counts that clock, so the image measures each tick
in instructions (calibrated on a loop of known length, the state copies' own cost taken out,
each tick repeated from the same state to resolve single instructions). These are Cortex-M4
instructions, not C28x cycles: see docs/firmware.md for what they suggest for the F28069M.
"""

from __future__ import annotations

import math
import os
import shutil
import struct
import subprocess
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..systems.c_firmware import (
    C_FLAGS,
    CORE_HEADERS,
    CORE_SOURCES,
    FirmwareBuildError,
    cached_build,
    firmware_library,
    recorded_ticks,
)

__all__ = ["M4F_FLAGS", "F28069M_CLOCK_HZ", "Recording", "PilRun", "TickCosts", "record",
           "record_link_session", "config_field",
           "pil_image", "run_qemu", "run_host", "compare", "tick_costs", "STATE_WORDS",
           "OUTPUT_WORDS"]

#: The Cortex-M4F target (``make cross``).
M4F_FLAGS = ("-mcpu=cortex-m4", "-mthumb", "-mfpu=fpv4-sp-d16", "-mfloat-abi=hard")
#: The robot's processor clock (TI F28069M) [Hz]: 90000 cycles a 1 kHz tick.
F28069M_CLOCK_HZ = 90e6
#: Instructions of pil_calibrate's loop in edubal_pil.c (movw, movt, 65536 x subs + bne).
CALIBRATION_INSTRUCTIONS = 2 * 65536 + 2
_PIL_SOURCES = ("pil/startup_m4.s", *CORE_SOURCES, "pil/edubal_pil.c")
_MAGIC, _VERSION = 0x4C495045, 2
_RANDOM_BYTES = 256
_INSTALL = "apt-get install gcc-arm-none-eabi libnewlib-arm-none-eabi qemu-system-arm"

#: edubal_fw_state_t's 32-bit words by name (firmware/edubal_fw.h), then the outputs'.
STATE_WORDS = (
    "odometry.angle[0]", "odometry.angle[1]", "odometry.speed[0]", "odometry.speed[1]",
    "odometry.accel", "odometry.started", "tilt.theta", "tilt.bias", "tilt.started",
    "tilt.out[0]", "tilt.out[1]", "supervisor.mode",
    *(f"supervisor.fault[{i}]" for i in range(4)), "supervisor.battery_warning",
    "supervisor.run_time", "supervisor.still_time", "supervisor.slip_time",
    "supervisor.battery_time", "supervisor.slip_filtered", "supervisor.button_prev",
    "supervisor.rate_prev", "supervisor.wheel_accel_filtered", "supervisor.slip_speed",
    *(f"inputs.y[{i}]" for i in range(4)), *(f"inputs.x_hat[{i}]" for i in range(4)),
    "inputs.phi_origin", "inputs.v_integral", "law.u", *(f"law.x[{i}]" for i in range(16)),
    *(f"delay[{i}]" for i in range(17)), "pi.z[0]", "pi.z[1]", "pi.v[0]", "pi.v[1]", "tick")
OUTPUT_WORDS = ("motor_voltage[0]", "motor_voltage[1]", *(f"status[{i}]" for i in range(8)),
                *(f"estimated_state[{i}]" for i in range(4)), "tilt[0]", "tilt[1]",
                "wheel_speed_ref", "hal.voltage[0]", "hal.voltage[1]")


@dataclass
class Recording:
    """What a simulation gave the float firmware: its configuration and every tick's inputs.

    ``config`` is ``edubal_fw_config_t`` as bytes; ``inputs`` (ticks x values) the tick's
    wheel angles 2, accel 3, gyro 3, cells n, buttons 4, command 4, as float32 (what the HAL
    hands the firmware); ``control_every`` the ticks per controller sample.
    """

    config: bytes
    inputs: np.ndarray
    control_every: int
    label: str = ""
    #: With the host link (:func:`record_link_session`): its settings {robot_id, key,
    #: timeout_ms, period_us, voltage_limit} and every tick's (time_us, motor current,
    #: work_us, work_max_us, transmit room, serial bytes in, random bytes).
    link: dict | None = None
    link_ticks: list | None = None


@dataclass
class PilRun:
    """Every tick's record (ticks x words: state, outputs, HAL voltages as uint32) and, from
    QEMU, the cost in SysTick counts."""

    words: np.ndarray
    counts: np.ndarray | None = None
    repeats: int = 1
    calibration_counts: int = 0
    copy_counts: int = 0
    where: str = "host"
    #: With a link: the serial bytes the robot wrote, a tick each.
    tx: list | None = None


@dataclass
class TickCosts:
    """Instructions of one 1 kHz tick (``edubal_app_tick``: HAL in, core, HAL out)."""

    controller_mean: float
    controller_max: float
    other_mean: float
    other_max: float
    instructions_per_count: float
    resolution: float  # instructions: one SysTick count / repeats (each tick: two such reads)
    text_bytes: int = 0
    data_bytes: int = 0
    label: str = ""
    per_tick: np.ndarray = field(default_factory=lambda: np.zeros(0))

    @property
    def worst_cycles_fraction(self) -> float:
        """The worst tick's instructions over the F28069M's cycles a tick (90000): a lower
        bound of its load there if each instruction took one cycle."""
        return max(self.controller_max, self.other_max) / (F28069M_CLOCK_HZ / 1000.0)


def _tool(name: str) -> str:
    path = shutil.which(name)
    if not path:
        raise FirmwareBuildError(f"processor in the loop needs {name}: install it (Debian: "
                                 f"{_INSTALL}) or leave PIL out")
    return path


def pil_image(exported_config: Path | None = None) -> Path:
    """The QEMU image (ELF), cross-built into the cache unless it is there already.

    With ``exported_config`` (an ``edubal_config.c`` of ``edubal firmware``) the image runs that
    compiled-in configuration and refuses to start unless it equals, byte for byte, the one in
    its input file.
    """
    from ..shipped import firmware_source_path

    src = firmware_source_path()
    cc = _tool("arm-none-eabi-gcc")
    flags = (*C_FLAGS, "-O2", *M4F_FLAGS, "-ffunction-sections", "-nostartfiles",
             "-T", str(src / "pil" / "mps2_an386.ld"), "-Wl,--gc-sections",
             "--specs=nano.specs", "--specs=nosys.specs")
    sources = [src / s for s in _PIL_SOURCES]
    inputs = [*sources, *(src / h for h in CORE_HEADERS), src / "pil" / "mps2_an386.ld"]
    if exported_config is not None:
        exported_config = Path(exported_config).resolve()
        flags = (*flags, "-DEDUBAL_PIL_EXPORTED_CONFIG", f"-I{exported_config.parent}",
                 f"-I{src}")
        sources.append(exported_config)
        inputs += [exported_config, exported_config.with_suffix(".h")]
    return cached_build(cc, flags, tuple(sources), tuple(inputs), "edubal_pil.elf",
                        "the processor-in-the-loop image")


def image_size(image: Path | None = None) -> tuple[int, int]:
    """(code + read-only bytes, data + bss bytes) of the firmware core: the objects of
    :data:`~edubal_drake.systems.c_firmware.CORE_SOURCES` as ``arm-none-eabi-size`` counts
    them (the harness and its buffers not included)."""
    from ..shipped import firmware_source_path

    src = firmware_source_path()
    cc = _tool("arm-none-eabi-gcc")
    text = data = 0
    with tempfile.TemporaryDirectory() as tmp:
        for name in CORE_SOURCES:
            obj = Path(tmp) / (Path(name).stem + ".o")
            subprocess.run([cc, *C_FLAGS, "-O2", *M4F_FLAGS, "-ffunction-sections", "-c",
                            str(src / name), "-o", str(obj)], check=True, capture_output=True)
            size = subprocess.run([_tool("arm-none-eabi-size"), str(obj)], check=True,
                                  capture_output=True, text=True).stdout.splitlines()[1].split()
            text += int(size[0])
            data += int(size[1]) + int(size[2])
    return text, data


def record(scenario, params, controller=None, duration: float | None = None) -> Recording:
    """Run ``scenario`` with the C float firmware (``params.firmware.code`` is set to "c" on a
    copy) and record its configuration and every tick's inputs."""
    from ..params import copy_params
    from ..scenarios import run_scenario

    params = copy_params(params)
    params.firmware.code = "c"
    with recorded_ticks() as ticks:
        run_scenario(scenario, params, controller, duration=duration)
    if not ticks:
        raise ValueError("the run took no firmware tick")
    firmware = ticks[0][0]
    if any(fw is not firmware for fw, _ in ticks):
        raise ValueError("the run ticked more than one firmware")
    inputs = np.array([values for _, values in ticks]).astype(np.float32)
    return Recording(firmware.config_bytes, inputs, _control_every(firmware.config_bytes),
                     str(scenario))


class _PipeEnd:
    """One end of an in-memory datagram link (a deterministic recording: every datagram is
    there at the other end's next receive)."""

    def __init__(self, inbox: list, outbox: list, address, peer):
        self._inbox, self._outbox = inbox, outbox
        self.address, self.peer = address, peer

    def send(self, data, address=None) -> None:
        self._outbox.append((bytes(data), self.address))

    def receive(self, limit: int = 0) -> list:
        n = len(self._inbox) if limit <= 0 else min(limit, len(self._inbox))
        taken = self._inbox[:n]
        del self._inbox[:n]
        return taken

    def close(self) -> None:
        pass


def record_link_session(params, controller=None, seconds: float = 1.0,
                        key: bytes = b"pil-session-key-0123456789", setpoint_every: int = 5,
                        seed: int = 1) -> Recording:
    """The C firmware with its host link, as the emulated robot runs it behind the bridge: a
    host connects (signed), arms, sends a setpoint every ``setpoint_every`` ticks and reads a
    parameter every 250 ticks while STATE comes at 1 kHz, for ``seconds``; every tick's sensor
    readings and link inputs recorded. Reproducible: a fake clock (one tick a millisecond), an
    in-memory link, seeded nonces (``seed``)."""
    from ..params import copy_params
    from . import protocol as P
    from .emulator import EmulatedRobot, RobotConfig
    from .host_link import HostLink

    params = copy_params(params)
    params.firmware.code = "c"
    params.supervisor.start_armed = True
    now = [0.0]
    to_robot, to_host = [], []
    robot_end = _PipeEnd(to_robot, to_host, "robot", None)
    host_end = _PipeEnd(to_host, to_robot, "host", "robot")
    rng = np.random.default_rng(seed)
    config = RobotConfig(robot_id=5, key=key, loop="robot")
    with recorded_ticks() as ticks:
        robot = EmulatedRobot(params, robot_end, config, controller, clock=lambda: now[0],
                              nonce=lambda n: rng.bytes(n))
        link_ticks = robot.link.recording = []
        host = HostLink(host_end, 5, key, P.LOOP_ROBOT, P.MsgType.STATE, clock=lambda: now[0],
                        nonce=lambda n: rng.bytes(n))

        def step():
            now[0] += 0.001
            robot.tick()
            host.receive(now[0])

        for _ in range(500):
            if host.connected:
                break
            host.hello(now[0])
            step()
        if not host.connected:
            raise RuntimeError("the host did not connect to the emulated robot")
        host.send(P.Heartbeat(int(now[0] * 1e6)), now[0])
        host.send(P.Arm(1), now[0])
        for k in range(int(round(seconds * 1000))):
            if k % setpoint_every == 0:
                host.send(P.Setpoint(0.0, 0.0, 0.1 * math.sin(k * 1e-3), 0.0), now[0])
            if k % 250 == 0:
                host.send(P.ParamGet(32), now[0])
            step()
    block = robot.firmware.diagram.GetSubsystemByName("fused_firmware")
    ticks = [values for fw, values in ticks if fw is block]
    if len(ticks) != len(link_ticks):
        raise RuntimeError(f"{len(ticks)} firmware ticks but {len(link_ticks)} link ticks")
    settings = {"robot_id": 5, "key": key, "timeout_ms": config.command_timeout_ms,
                "period_us": config.telemetry_period_us, "voltage_limit": config.voltage_limit}
    return Recording(block.config_bytes, np.array(ticks).astype(np.float32),
                     _control_every(block.config_bytes), "link session", settings, link_ticks)


def config_field(config: bytes, name: str) -> np.ndarray:
    """A field of a configuration (``edubal_fw_config_t`` bytes) as the firmware reads it."""
    import ctypes

    lib = firmware_library("float")
    return lib.config_get(ctypes.create_string_buffer(config, len(config)), name)[1]


def _control_every(config: bytes) -> int:
    """Ticks per controller sample."""
    return int(config_field(config, "control_every")[0])


def _pad(data: bytes) -> bytes:
    return data + b"\0" * (-len(data) % 4)


def run_qemu(recording: Recording, repeats: int = 1, image: Path | None = None,
             timeout: float = 600.0) -> PilRun:
    """Replay ``recording`` on the Cortex-M4F in QEMU; ``repeats`` runs of each tick from the
    same state for the cost (1: outputs only)."""
    if not 1 <= repeats <= 256:
        raise ValueError(f"repeats: {repeats}, use 1 to 256")
    qemu = _tool("qemu-system-arm")
    image = Path(image or pil_image()).resolve()  # QEMU runs in a scratch folder
    inputs = np.ascontiguousarray(recording.inputs, dtype="<f4")
    link = recording.link
    key = (link or {}).get("key") or b""
    with tempfile.TemporaryDirectory(prefix="edubal-pil-") as tmp:
        with open(os.path.join(tmp, "pil_in.bin"), "wb") as f:
            mode = 0 if link is None else (2 if key else 1)
            f.write(struct.pack("<9I3f", _MAGIC, _VERSION, len(recording.config),
                                inputs.shape[1], inputs.shape[0], repeats, mode, len(key),
                                (link or {}).get("robot_id", 0),
                                (link or {}).get("timeout_ms", 0.0),
                                (link or {}).get("period_us", 0.0),
                                (link or {}).get("voltage_limit", 0.0)))
            f.write(recording.config)
            f.write(_pad(key))
            for k, values in enumerate(inputs):
                f.write(values.tobytes())
                if link is not None:
                    time_us, current, work, work_max, room, rx, random = recording.link_ticks[k]
                    f.write(struct.pack("<I2fIIII", time_us, *current, work, work_max, room,
                                        len(rx)))
                    f.write(_pad(rx))
                    f.write(random[:_RANDOM_BYTES].ljust(_RANDOM_BYTES, b"\0"))
        run = subprocess.run(
            [qemu, "-M", "mps2-an386", "-nographic", "-monitor", "none", "-serial", "none",
             "-semihosting-config", "enable=on,target=native", "-icount", "shift=0,sleep=off",
             "-kernel", str(image)],
            cwd=tmp, capture_output=True, text=True, timeout=timeout)
        if run.returncode != 0:
            raise RuntimeError(f"the processor-in-the-loop image stopped at step {run.returncode} "
                               f"(firmware/pil/edubal_pil.c, sh_exit): {run.stderr.strip()[:200]}")
        out = Path(tmp, "pil_out.bin").read_bytes()
    calibration, copies, state_bytes, output_bytes = struct.unpack_from("<4I", out, 0)
    n_words = (state_bytes + output_bytes) // 4 + 2
    words, counts, tx = [], [], [] if link is not None else None
    at = 16
    for _ in range(len(inputs)):
        words.append(np.frombuffer(out, dtype="<u4", count=n_words, offset=at))
        at += 4 * n_words
        if link is not None:
            (n,) = struct.unpack_from("<I", out, at)
            tx.append(out[at + 4:at + 4 + n])
            at += 4 + n + (-n % 4)
        counts.append(struct.unpack_from("<I", out, at)[0])
        at += 4
    if at != len(out):
        raise RuntimeError(f"the image wrote {len(out)} bytes, the records take {at}")
    return PilRun(np.array(words), np.array(counts, dtype=float), repeats, calibration, copies,
                  "qemu", tx)


def run_host(recording: Recording, library=None) -> PilRun:
    """Replay ``recording`` on the host's float build (software in the loop, no simulation);
    ``library``: a :class:`~edubal_drake.systems.c_firmware.FirmwareLibrary` (an exported
    build: its compiled-in configuration runs) instead of the package's."""
    import ctypes

    lib = library or firmware_library("float")
    if len(recording.config) != lib.config_bytes:
        raise ValueError("the recording's configuration is not this firmware's")
    cfg = (lib.exported_config() if lib.exported else
           ctypes.create_string_buffer(recording.config, len(recording.config)))
    app = ctypes.create_string_buffer(lib.app_bytes)
    hal = ctypes.create_string_buffer(lib.hal_bytes)
    if lib.lib.edubal_sil_app_init(app, cfg, hal) != 0:
        raise ValueError("the recording's configuration is refused by the firmware")
    link = recording.link
    tx = None
    if link is not None:
        tx = []
        memory = ctypes.create_string_buffer(lib.lib.edubal_sil_link_bytes())
        pulled = ctypes.create_string_buffer(65536)
        key = link.get("key") or b""
        if lib.lib.edubal_sil_link_attach(app, memory, link["robot_id"], key, len(key),
                                          link["timeout_ms"], link["period_us"],
                                          link["voltage_limit"]) != 0:
            raise ValueError("the recording's link is refused by the firmware")
    n = lib.lib.edubal_sil_record_words()
    words = np.zeros((len(recording.inputs), n), dtype=np.uint32)
    x = lib.initial_state(cfg)
    x_next, voltage = np.empty(len(x)), np.zeros(2)
    for k, values in enumerate(recording.inputs):
        if link is not None:
            time_us, current, work, work_max, room, rx, random = recording.link_ticks[k]
            # the transmit ring as the recorded tick found it: emptied, then `room` bytes
            while lib.lib.edubal_sil_serial_pull(app, pulled, len(pulled)) > 0:
                pass
            lib.lib.edubal_sil_serial_capacity(app, -1, int(room))
            if rx:
                lib.lib.edubal_sil_serial_push(app, rx, len(rx))
            lib.lib.edubal_sil_link_inputs(app, time_us, np.array(current, dtype=float), work,
                                           work_max, random, len(random))
        lib.lib.edubal_sil_app_tick(app, x, np.ascontiguousarray(values, dtype=float), x_next,
                                    voltage)
        x, x_next = x_next, x
        lib.lib.edubal_sil_app_record(app, words[k].ctypes.data_as(ctypes.c_void_p))
        if link is not None:
            got = lib.lib.edubal_sil_serial_pull(app, pulled, len(pulled))
            tx.append(pulled.raw[:got])
            lib.lib.edubal_sil_serial_capacity(app, -1, 0)
    return PilRun(words, tx=tx)


def compare(a: PilRun, b: PilRun) -> list[str]:
    """The words in which two replays differ, as lines (empty: equal to the bit); at most
    the first ten, with the tick and both values."""
    names = (*STATE_WORDS, *OUTPUT_WORDS)
    if a.words.shape != b.words.shape:
        return [f"records of shape {a.words.shape} and {b.words.shape}"]
    if a.words.shape[1] != len(names):
        return [f"records of {a.words.shape[1]} words, the layout has {len(names)}: update "
                "edubal_drake.hardware.pil.STATE_WORDS"]
    ticks, words = np.nonzero(a.words != b.words)
    fa, fb = a.words.view(np.float32), b.words.view(np.float32)
    lines = [f"tick {t}: {names[w]} {a.where} {fa[t, w]!r} {b.where} {fb[t, w]!r}"
             for t, w in list(zip(ticks, words))[:10]]
    if (a.tx is None) != (b.tx is None):
        lines.append("one replay has the link, the other not")
    elif a.tx is not None:
        for t, (x, y) in enumerate(zip(a.tx, b.tx)):
            if x != y:
                lines.append(f"tick {t}: serial bytes written differ ({len(x)} and {len(y)})")
                break
    return lines[:10]


def tick_costs(run: PilRun, control_every: int, label: str = "") -> TickCosts:
    """Instructions a tick from a QEMU replay with ``repeats`` > 1: the controller's ticks
    (every ``control_every``-th from boot) and the others, mean and worst."""
    if run.counts is None:
        raise ValueError("tick costs need a QEMU replay")
    per_count = CALIBRATION_INSTRUCTIONS / run.calibration_counts
    instructions = (run.counts - run.copy_counts) * per_count / run.repeats
    is_control = np.arange(len(instructions)) % control_every == 0
    return TickCosts(float(instructions[is_control].mean()), float(instructions[is_control].max()),
                     float(instructions[~is_control].mean()) if (~is_control).any() else 0.0,
                     float(instructions[~is_control].max()) if (~is_control).any() else 0.0,
                     per_count, per_count / run.repeats, label=label, per_tick=instructions)
