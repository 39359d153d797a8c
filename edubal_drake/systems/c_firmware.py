"""The C firmware in the loop: ``firmware/`` built for the host, loaded with ctypes, run by Drake.

Software in the loop (docs/firmware.md): the robot's C firmware (``edubal_fw.c``, the
interrupt body ``edubal_app.c``) with the emulator's HAL (``sil/edubal_sil.c``) is compiled
by the host's C compiler into a shared library, once per source version, into a cache folder
(``$EDUBAL_CACHE`` or ``~/.cache/edubal-drake``), and loaded with :mod:`ctypes`.

:class:`CFirmware` is the :class:`~edubal_drake.systems.fused_firmware.FusedFirmware` block with
its tick done by the C code: the same ports, the same state layout in the context, the same
output timing, so it drops into every loop the Python firmware runs in. The C state is kept in
the context as doubles; a float value converts to double and back exactly, so the context
holds the firmware's float32 state to the bit.

Two builds of the one source: ``"float"`` (``edubal_real`` = float, what the robot computes)
and ``"double"`` (``-DEDUBAL_REAL=double``), which must reproduce the Python firmware to
rounding.
"""

from __future__ import annotations

import contextlib
import ctypes
import functools
import hashlib
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

import numpy as np

from .fused_firmware import (
    _BETA_ODO,
    _CTRL_EVERY,
    _CTRL_PERIOD,
    _H,
    _IMU_EVERY,
    _KALMAN,
    _KI,
    _KP,
    _L0,
    _L1,
    _LAW,
    _R,
    _THETA_EQ,
    _TILT_A,
    _TILT_H,
    _VLIMIT,
    _YAW,
    BLOCK_ORDER,
    LAW_PID,
    FusedFirmware,
)
from .sampled import SampledBlock

__all__ = ["CFirmware", "CSampledBlock", "FirmwareBuildError", "FirmwareLibrary", "firmware_library",
           "PRECISIONS", "C_FLAGS", "BLOCKS", "CORE_SOURCES", "CORE_HEADERS", "cached_build",
           "recorded_ticks"]

#: The builds of the C source: name -> the macro that selects the real type.
PRECISIONS = {"float": (), "double": ("-DEDUBAL_REAL=double",)}
#: The warnings and language of every build (host, cross, tests): docs/firmware.md.
C_FLAGS = ("-std=c99", "-Wall", "-Wextra", "-Wdouble-promotion", "-Werror", "-pedantic",
           "-ffp-contract=off")
#: The blocks of ``edubal_sil_block_step`` by name.
BLOCKS = {"odometry": 0, "tilt": 1, "inputs": 2, "law": 3, "delay": 4, "pi": 5, "supervisor": 6}
#: The robot's firmware (what runs on the robot and in every loop here).
CORE_SOURCES = ("edubal_fw.c", "edubal_math.c", "edubal_app.c", "edubal_link.c")
CORE_HEADERS = ("edubal_fw.h", "edubal_math.h", "edubal_app.h", "edubal_hal.h", "edubal_link.h",
                "edubal_protocol.h")
_SOURCES = (*CORE_SOURCES, "sil/edubal_sil.c")
_HEADERS = CORE_HEADERS
_ABI = 1


class FirmwareBuildError(RuntimeError):
    """The C firmware could not be built or loaded (the message says what to install or fix)."""


def _compiler() -> str:
    wanted = os.environ.get("CC")
    cc = (shutil.which(wanted) if wanted else
          shutil.which("cc") or shutil.which("gcc") or shutil.which("clang"))
    if not cc:
        raise FirmwareBuildError("the C firmware needs a C compiler"
                                 + (f" (CC={wanted} is not one)" if wanted else "")
                                 + ": install one (Debian: apt-get install gcc) or run the "
                                 "Python firmware (--firmware python)")
    return cc


def _cache_dir() -> Path:
    root = os.environ.get("EDUBAL_CACHE") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.expanduser("~/.cache"), "edubal-drake")
    return Path(root) / "firmware"


def cached_build(compiler: str, flags: tuple, sources: tuple, inputs: tuple, name: str,
                 what: str, libraries: tuple = ("-lm",)) -> Path:
    """``compiler flags -o name sources libraries`` into the cache folder, unless built already.

    The folder is keyed by the content of ``inputs`` (paths of every file the build reads) and
    the command, so a changed source builds anew; the output is written beside its place and
    renamed onto it (parallel workers never load half a file). FirmwareBuildError with the
    compiler's first line if it fails (``what`` names the build).
    """
    digest = hashlib.sha256()
    for path in inputs:
        digest.update(Path(path).name.encode() + b"\0" + Path(path).read_bytes())
    digest.update(" ".join((compiler, *flags, *libraries)).encode())
    target = _cache_dir() / digest.hexdigest()[:20] / name
    if target.exists():
        return target
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(suffix=Path(name).suffix, dir=target.parent)
    os.close(fd)
    try:
        run = subprocess.run([compiler, *flags, "-o", tmp, *map(str, sources), *libraries],
                             capture_output=True, text=True)
        if run.returncode != 0:
            first = (run.stderr.strip().splitlines() or ["no message"])[0]
            raise FirmwareBuildError(f"{what} did not compile with {compiler}: {first}")
        os.replace(tmp, target)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return target


def _build(precision: str) -> Path:
    """The shared library of ``precision``, built into the cache unless it is there already."""
    from ..shipped import firmware_source_path

    src = firmware_source_path()
    flags = (*C_FLAGS, "-O2", "-fPIC", "-shared", *PRECISIONS[precision])
    return cached_build(_compiler(), flags, tuple(src / s for s in _SOURCES),
                        tuple(src / s for s in (*_SOURCES, *_HEADERS)),
                        f"libedubal_fw_{precision}.so", f"the C firmware ({precision})")


#: The most values a configuration field holds (law_a: 16 x 16).
EDUBAL_MAX_FIELD = 256
_DOUBLES = np.ctypeslib.ndpointer(dtype=np.float64, flags="C_CONTIGUOUS")


class FirmwareLibrary:
    """The loaded C firmware of one precision (:data:`PRECISIONS`): configurations, ticks and
    block samples on numpy vectors.

    ``path``: a library built elsewhere (an exported controller's ``make host``) instead of the
    package's sources, built into the cache.
    """

    def __init__(self, precision: str = "float", path: Path | None = None):
        if precision not in PRECISIONS:
            raise ValueError(f"precision: {precision!r}, use one of {', '.join(PRECISIONS)}")
        self.precision = precision
        self.path = Path(path) if path is not None else _build(precision)
        lib = ctypes.CDLL(str(self.path))
        real_bytes = 4 if precision == "float" else 8
        if lib.edubal_sil_abi() != 100 * _ABI + real_bytes:
            raise FirmwareBuildError(f"{self.path}: not the firmware this package expects "
                                     "(remove the cache folder and run again)")
        voidp, i32 = ctypes.c_void_p, ctypes.c_int32
        lib.edubal_sil_config_set.argtypes = [voidp, ctypes.c_char_p, _DOUBLES, i32]
        lib.edubal_sil_config_set.restype = i32
        lib.edubal_sil_config_get.argtypes = [voidp, ctypes.c_char_p, _DOUBLES, i32,
                                              ctypes.POINTER(i32)]
        lib.edubal_sil_config_get.restype = i32
        lib.edubal_sil_config_check.argtypes = [voidp]
        lib.edubal_sil_state_size.argtypes = [voidp]
        lib.edubal_sil_initial_state.argtypes = [voidp, _DOUBLES]
        lib.edubal_sil_initial_state.restype = None
        lib.edubal_sil_app_init.argtypes = [voidp, voidp, voidp]
        lib.edubal_sil_app_tick.argtypes = [voidp, _DOUBLES, _DOUBLES, _DOUBLES, _DOUBLES]
        lib.edubal_sil_app_tick.restype = None
        lib.edubal_sil_block_step.argtypes = [voidp, i32, _DOUBLES, _DOUBLES, _DOUBLES]
        lib.edubal_sil_block_step.restype = i32
        self.lib = lib
        self.exported = hasattr(lib, "edubal_sil_exported_config")
        if self.exported:
            lib.edubal_sil_exported_config.argtypes = [voidp]
            lib.edubal_sil_exported_config.restype = i32
        u8p, u32p = ctypes.c_char_p, ctypes.POINTER(ctypes.c_uint32)
        lib.edubal_sil_link_bytes.restype = i32
        lib.edubal_sil_link_attach.argtypes = [voidp, voidp, i32, u8p, i32, ctypes.c_double,
                                               ctypes.c_double, ctypes.c_double]
        lib.edubal_sil_link_attach.restype = i32
        lib.edubal_sil_serial_push.argtypes = [voidp, u8p, i32]
        lib.edubal_sil_serial_push.restype = i32
        lib.edubal_sil_serial_pull.argtypes = [voidp, voidp, i32]
        lib.edubal_sil_serial_pull.restype = i32
        lib.edubal_sil_link_inputs.argtypes = [voidp, ctypes.c_uint32, _DOUBLES, ctypes.c_uint32,
                                               ctypes.c_uint32, u8p, i32]
        lib.edubal_sil_link_inputs.restype = None
        lib.edubal_sil_link_state.argtypes = [voidp, u32p, _DOUBLES, _DOUBLES]
        lib.edubal_sil_link_state.restype = i32
        lib.edubal_sil_serial_capacity.argtypes = [voidp, i32, i32]
        lib.edubal_sil_serial_capacity.restype = i32
        lib.edubal_sil_serial_rx_room.argtypes = [voidp]
        lib.edubal_sil_serial_rx_room.restype = i32
        lib.edubal_sil_link_poll.argtypes = [voidp]
        lib.edubal_sil_link_poll.restype = None
        lib.edubal_sil_record_words.restype = i32
        lib.edubal_sil_app_record.argtypes = [voidp, voidp]
        lib.edubal_sil_app_record.restype = None
        self.config_bytes = lib.edubal_sil_config_bytes()
        self.app_bytes = lib.edubal_sil_app_bytes()
        self.hal_bytes = lib.edubal_sil_hal_bytes()

    def config(self, values: dict) -> ctypes.Array:
        """A configuration (``edubal_fw_config_t``) of named values (:func:`config_values`);
        ValueError naming a field the C code does not know or refuses."""
        cfg = ctypes.create_string_buffer(self.config_bytes)
        for name, value in values.items():
            v = np.ascontiguousarray(np.atleast_1d(np.asarray(value, dtype=float)).ravel())
            result = self.lib.edubal_sil_config_set(cfg, name.encode(), v, len(v))
            if result != 0:
                raise ValueError(f"C firmware configuration {name}: " + (
                    "unknown field" if result == -1 else
                    f"{len(v)} values do not fit (the C firmware holds laws of at most "
                    "16 states on 8 inputs and 16 samples of delay: EDUBAL_FW_MAX_* in "
                    "firmware/edubal_fw.h)"))
        check = self.lib.edubal_sil_config_check(cfg)
        if check != 0:
            raise ValueError(f"C firmware configuration refused (edubal_fw_check_config {check}: "
                             "see enum edubal_fw_config_error in firmware/edubal_fw.h)")
        return cfg

    def exported_config(self) -> ctypes.Array:
        """The configuration compiled into an exported build (ValueError if this library has
        none, or the firmware refuses it)."""
        if not self.exported:
            raise ValueError(f"{self.path}: not an exported controller's build")
        cfg = ctypes.create_string_buffer(self.config_bytes)
        check = self.lib.edubal_sil_exported_config(cfg)
        if check != 0:
            raise ValueError(f"{self.path}: the compiled-in configuration is refused "
                             f"(edubal_fw_check_config {check})")
        return cfg

    def config_get(self, cfg, name: str) -> tuple[str, np.ndarray]:
        """A configuration field as the firmware holds it (reals rounded to ``edubal_real``):
        its C type ("real", "int32" or "uint32") and its values."""
        values = np.zeros(EDUBAL_MAX_FIELD)
        kind = ctypes.c_int32()
        n = self.lib.edubal_sil_config_get(cfg, name.encode(), values, len(values),
                                           ctypes.byref(kind))
        if n < 0:
            raise ValueError(f"C firmware configuration {name}: unknown field")
        return ("real", "int32", "uint32")[kind.value], values[:n].copy()

    def state_size(self, cfg) -> int:
        return int(self.lib.edubal_sil_state_size(cfg))

    def initial_state(self, cfg) -> np.ndarray:
        """The boot state of ``cfg`` as the Python firmware lays it out."""
        x = np.zeros(self.state_size(cfg))
        self.lib.edubal_sil_initial_state(cfg, x)
        return x

    def block_step(self, cfg, block: str, x, u) -> np.ndarray:
        """One sample of one block (:data:`BLOCKS`) in the Python block's layout."""
        x = np.ascontiguousarray(x, dtype=float)
        out = np.zeros(len(x))
        n = self.lib.edubal_sil_block_step(cfg, BLOCKS[block], x,
                                           np.ascontiguousarray(u, dtype=float), out)
        if n != len(x):
            raise ValueError(f"C firmware block {block}: state of {len(x)} values, expected {n}")
        return out


@functools.lru_cache(maxsize=None)
def firmware_library(precision: str = "float") -> FirmwareLibrary:
    """The C firmware of ``precision`` built (once per source version) and loaded (once per
    process). FirmwareBuildError saying what to install when there is no C compiler."""
    return FirmwareLibrary(precision)


def config_values(constants, law: tuple, pid_constants, supervisor_constants, cells: int,
                  delay_samples: int, start_armed: bool) -> dict:
    """The C configuration's named values from the fused firmware's constant vectors (the one
    place that maps the Python layouts onto ``edubal_fw_config_t``)."""
    from . import supervisor as S

    c = np.asarray(constants, dtype=float)
    A, B, C, D = law
    n = A.shape[0]
    values = {
        "h": c[_H], "imu_every": c[_IMU_EVERY], "control_every": c[_CTRL_EVERY],
        "odometry_beta": c[_BETA_ODO], "estimator": 1.0 if c[_KALMAN] != 0.0 else 0.0,
        "tilt_h": c[_TILT_H], "tilt_blend": c[_TILT_A], "kalman_l0": c[_L0], "kalman_l1": c[_L1],
        "control_period": c[_CTRL_PERIOD], "theta_eq": c[_THETA_EQ], "wheel_radius": c[_R],
        "law": c[_LAW], "pi_kp": c[_KP], "pi_ki": c[_KI], "voltage_limit": c[_VLIMIT],
        "yaw_gain": c[_YAW], "cells": float(cells), "delay_samples": float(delay_samples),
    }
    if int(c[_LAW]) == LAW_PID:
        p = np.asarray(pid_constants, dtype=float)
        values.update({"law_states": 3.0, "law_inputs": 4.0})
        for k, name in enumerate(("kp", "ki", "kd", "speed_gain", "kp_position", "wheel_radius",
                                  "u_limit", "derivative_rate", "alpha", "period")):
            values[f"pid.{name}"] = p[k]
    else:
        m = len(np.ravel(D))
        values.update({"law_states": float(n), "law_inputs": float(m),
                       "law_a": np.asarray(A, dtype=float).reshape(n, n).ravel(),
                       "law_b": np.asarray(B, dtype=float).reshape(n, m).ravel(),
                       "law_c": np.ravel(C), "law_d": np.ravel(D)})
    s = np.asarray(supervisor_constants, dtype=float)
    names = {S._C_H: "h", S._C_WARN: "warning_v", S._C_CUT: "cutoff_v",
             S._C_BATT_PERSIST: "battery_persistence", S._C_R: "wheel_radius", S._C_LX: "imu_lx",
             S._C_LZ: "imu_lz", S._C_FULL: "slip_model_full", S._C_BETA_IMU: "beta_imu",
             S._C_BETA: "beta_slip", S._C_LEAK: "slip_leak", S._C_BUTTON: "rearm_button",
             S._C_LO: "theta_min", S._C_HI: "theta_max", S._C_SLIP: "slip_threshold",
             S._C_SLIP_PERSIST: "slip_persistence", S._C_SLIP_SPEED: "slip_speed_threshold",
             S._C_THETA_EQ: "theta_eq", S._C_REARM_ANGLE: "rearm_angle",
             S._C_REARM_RATE: "rearm_rate", S._C_REARM_TIME: "rearm_time",
             S._C_SOFT: "soft_start_time"}
    if len(s) != len(names):
        raise ValueError("supervisor constants: the layout changed; update config_values")
    for index, name in names.items():
        values[f"supervisor.{name}"] = s[index]
    values["supervisor.start_armed"] = 1.0 if start_armed else 0.0
    return values


_recording: list | None = None


@contextlib.contextmanager
def recorded_ticks():
    """Record every tick of the C firmware taken inside the ``with`` block.

    Yields a list that fills with ``(firmware, inputs)`` pairs in the order the ticks ran:
    the :class:`CFirmware` that ticked and its input vector (wheel_angle 2, imu_accel 3,
    imu_gyro 3, cells n, buttons 4, command 4), what processor in the loop replays
    (:mod:`edubal_drake.hardware.pil`). One recording at a time per process.
    """
    global _recording
    outer, _recording = _recording, []
    try:
        yield _recording
    finally:
        _recording = outer


class CFirmware(FusedFirmware):
    """The C firmware as one sampled block (the fused firmware's ports and timing).

    Parameters as :class:`~edubal_drake.systems.fused_firmware.FusedFirmware`, plus
    ``precision`` (:data:`PRECISIONS`).
    The initial state is the C firmware's own boot state (``edubal_fw_init``); each tick is
    ``edubal_app_tick`` with the emulator's HAL.
    """

    def __init__(self, period: float, blocks: dict, constants: np.ndarray, law: tuple,
                 pid_constants: np.ndarray, supervisor_constants: np.ndarray, cells: int,
                 precision: str = "float"):
        self.library = firmware_library(precision)
        start_armed = float(np.asarray(blocks["supervisor"])[0]) != 0.0
        values = config_values(constants, law, pid_constants, supervisor_constants, cells,
                               len(np.asarray(blocks["delay"])) - 1, start_armed)
        #: The configuration's fields set from the Python firmware's constants, by name.
        self.config_names = tuple(values)
        self._cfg = self.library.config(values)
        sizes = [len(np.asarray(blocks[name])) for name in BLOCK_ORDER]
        boot = self.library.initial_state(self._cfg)
        if len(boot) != sum(sizes) + 1:
            raise ValueError(f"C firmware state of {len(boot)} values, the Python layout has "
                             f"{sum(sizes) + 1}")
        parts = np.split(boot[:-1], np.cumsum(sizes)[:-1])
        super().__init__(period, dict(zip(BLOCK_ORDER, parts)), constants, law, pid_constants,
                         supervisor_constants, cells)
        self.precision = precision
        self._app = ctypes.create_string_buffer(self.library.app_bytes)
        self._hal = ctypes.create_string_buffer(self.library.hal_bytes)
        if self.library.lib.edubal_sil_app_init(self._app, self._cfg, self._hal) != 0:
            raise ValueError("C firmware: the robot would refuse this configuration")
        self._voltage = np.zeros(2)
        self._last_tick = None

    def _tick(self, context, x):
        # The same tick asked for twice (its outputs before its update, the fused block's
        # zero-latency outputs): the C tick runs once; with a link attached it has effects
        # (frames read, telemetry sent) that must happen once a tick.
        t = context.get_time()
        last = self._last_tick
        if last is not None and last[0] == t and np.array_equal(last[1], x):
            return last[2].copy()
        x_next = np.empty(len(x))
        inputs = np.ascontiguousarray(self._inputs.Eval(context), dtype=float)
        if _recording is not None:
            _recording.append((self, inputs.copy()))
        self.library.lib.edubal_sil_app_tick(self._app, np.ascontiguousarray(x, dtype=float),
                                             inputs, x_next, self._voltage)
        self._last_tick = (t, np.array(x, dtype=float), x_next.copy())
        return x_next

    def _write(self, context, which: int, values) -> None:
        # The C firmware's numbers are its configuration, written by its own parameter table
        # (edubal_link.c, through the link): the Python block's context parameters are unused.
        raise TypeError("the C firmware is tuned through its own link (PARAM_SET), not here")

    def set_spec_hash(self, spec_hash: str) -> None:
        """Carry an exported controller's hash (16 hex digits; ``edubal firmware``) in the
        configuration: the robot answers it on parameter ids 60-63. Before the first tick."""
        words = (int(spec_hash[:8], 16), int(spec_hash[8:16], 16))
        for name, word in zip(("spec_hash_hi", "spec_hash_lo"), words):
            for cfg in (self._cfg, self._app):  # the app's configuration is its first field
                if self.library.lib.edubal_sil_config_set(cfg, name.encode(),
                                                          np.array([float(word)]), 1) != 0:
                    raise ValueError(f"C firmware configuration {name}: not set")

    def run_exported(self, library: FirmwareLibrary) -> None:
        """Run an exported controller's own build (``make host`` of ``edubal firmware``) in
        place of the package's: its compiled-in configuration must equal this block's, byte
        for byte (hash included), or ValueError says so. One field is the bench's, not the
        export's: ``supervisor.start_armed`` (an emulated robot is switched on held upright;
        a real one boots off and is re-armed by its button). Before the first tick."""
        cfg = library.exported_config()
        armed = self.library.config_get(self._cfg, "supervisor.start_armed")[1]
        if library.lib.edubal_sil_config_set(cfg, b"supervisor.start_armed", armed, 1) != 0:
            raise ValueError(f"{library.path}: supervisor.start_armed not set")
        if bytes(cfg) != bytes(self._cfg):
            same_but_hash = bytes(cfg)[:-8] == bytes(self._cfg)[:-8]
            raise ValueError(f"{library.path}: its compiled-in configuration is not the one "
                             "this controller builds" + (" (another spec hash)" if same_but_hash
                                                          else "; export it again"))
        if not np.array_equal(library.initial_state(cfg), self.library.initial_state(self._cfg)):
            raise ValueError(f"{library.path}: its firmware lays out or boots its state "
                             "differently from this package's (another version): export again")
        self.library = library
        self._cfg = cfg
        self._app = ctypes.create_string_buffer(library.app_bytes)
        self._hal = ctypes.create_string_buffer(library.hal_bytes)
        if library.lib.edubal_sil_app_init(self._app, self._cfg, self._hal) != 0:
            raise ValueError(f"{library.path}: the robot would refuse its configuration")

    @property
    def config_bytes(self) -> bytes:
        """This firmware's configuration, ``edubal_fw_config_t`` as the host lays it out (32-bit
        fields only: the same bytes on a 32-bit little-endian target)."""
        return bytes(self._cfg)

    def block_step(self, block: str, x, u) -> np.ndarray:
        """One sample of one of the C firmware's blocks with this block's configuration."""
        return self.library.block_step(self._cfg, block, x, u)


class CSampledBlock(SampledBlock):
    """A firmware block whose sample is the C firmware's: the ports, period and boot state of
    the Python block ``python_block``, the sample ``edubal_sil_block_step`` of ``block``
    (:data:`BLOCKS`) with the configuration of ``firmware`` (a :class:`CFirmware`).

    The Python blocks' input ports, concatenated in their declared order, are the C block's
    input layout; the analyses linearize these blocks by their sample function, as they do the
    Python ones, so the as-run model is the C code's.
    """

    def __init__(self, python_block, block: str, firmware: CFirmware):
        context = python_block.CreateDefaultContext()
        super().__init__(python_block.period, python_block.stored_state(context))
        self._ports = [self.DeclareVectorInputPort(port.get_name(), port.size()) for port in
                       (python_block.get_input_port(i)
                        for i in range(python_block.num_input_ports()))]
        self._block = block
        self._firmware = firmware

    def _step(self, context, x):
        u = np.concatenate([port.Eval(context) for port in self._ports])
        return self._firmware.block_step(self._block, x, u)
