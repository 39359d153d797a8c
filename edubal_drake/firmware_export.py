"""Controllers exported from their spec: the C firmware's configuration as C source, with its build.

``edubal firmware SPEC_OR_CONTROLLER --out DIR`` (docs/firmware.md) writes a folder that
stands alone:

``edubal_config.c``, ``edubal_config.h``
    The configuration (``edubal_fw_config_t``) of the firmware that ``verify --firmware c``
    judges for this controller, as C99 designated initializers: rates, filters, the law's
    matrices or PID gains, the delay, the estimator, the PI gains and voltage limit, the
    supervisor's limits, and the content hash (spec file and configuration) in
    ``spec_hash_hi/lo`` and ``EDUBAL_SPEC_HASH``. Reals are written as hexadecimal literals, so
    the compiled values are the bits the host ran (a decimal comment beside each).
``firmware/``
    The firmware's sources, as this package ships them.
``Makefile``
    ``make host`` (the emulator's float and double libraries with the configuration compiled
    in), ``make cross`` (the Cortex-M4F archive of the core and the configuration, checked
    free of double-precision calls), ``make pil`` (the QEMU image running the compiled-in
    configuration).
``export.json``, ``README.md``
    What was exported, from what, and how to build it.

Every LTI type of the controller union, PID and the observer export as they are; a ``python``
law exports only when it is linear, as its linearization (said so in ``export.json``), else
one line saying why. :func:`check_export` builds the folder with its own Makefile and checks
that the compiled-in configuration equals, byte for byte, the one the package runs, and that
the exported builds replay a recorded simulation to the bit on the host and in QEMU.
"""

from __future__ import annotations

import hashlib
import json
import shutil
import subprocess
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .params import Params, ParamsError

__all__ = ["ExportSource", "Exported", "load_export_source", "linear_for_export",
           "export_hash", "expected_hash", "export_firmware", "check_export", "config_c_source"]

#: Relative size of a python law's departure from its linearization that still counts as
#: linear (finite differences and rounding).
LINEARITY_TOLERANCE = 1e-6
_HASH_TAG = b"edubal-export-v1\0"


@dataclass
class ExportSource:
    """What is exported: a spec (its robot, its controller) or a controller file."""

    path: Path
    kind: str  # "spec" or "controller"
    name: str
    text: bytes
    params: Params
    designed: object
    verified_firmware: str = ""  # the spec's firmware choice ("" for a controller file)


@dataclass
class Exported:
    """A written export folder."""

    out: Path
    name: str
    spec_hash: str
    config: bytes
    source: ExportSource
    linearized: str = ""
    files: list = field(default_factory=list)


def load_export_source(path: str | Path, params_path: str | Path | None = None) -> ExportSource:
    """A spec or a controller file (a mapping of ``controller:`` alone); ParamsError naming
    the problem. ``params_path``: the robot for a controller file (a spec carries its own)."""
    from .params import _safe_yaml, load_params, read_yaml_file

    path = Path(path)
    text = read_yaml_file(path, "spec or controller file", "check the path")
    data = _safe_yaml(text, str(path))
    if isinstance(data, dict) and set(data) - {"controller"}:
        if params_path is not None:
            raise ParamsError("--params: a spec carries its robot (its params:); drop --params")
        from .verify import load_spec
        from .verify.spec import spec_params

        spec = load_spec(path, firmware="python")  # the C check comes after linearization
        params = spec_params(spec)
        verified = str(data.get("firmware", "") or "")
        return ExportSource(path, "spec", spec.name, text.encode(), params, spec.designed,
                            verified)
    from .controllers import design_controller, load_controller

    config = load_controller(path)
    params = load_params(str(params_path) if params_path else None)
    from .params import check_name

    name = path.stem
    return ExportSource(path, "controller", check_name(name, str(path)), text.encode(), params,
                        design_controller(config, params))


def linear_for_export(designed, params: Params, samples: int = 300, seed: int = 0):
    """The controller as the C firmware runs it: LTI and PID laws as they are; a python law as
    its linearization at rest when it is linear (its response to random measurements and
    commands equals the linearization's within :data:`LINEARITY_TOLERANCE`), else
    ParamsError saying why. Returns (designed, note) with note "" or how it was linearized."""
    from .firmware import fusable
    from .systems.fused_firmware import law_of

    law = designed.make_law()
    if law_of(law) is not None:
        return designed, ""
    if designed.kind != "python":
        reason = fusable(params, designed, law)
        raise ParamsError(f"controller: the C firmware cannot run it ({reason})")
    from .controllers.base import DesignedController
    from .controllers.linearization import (
        _discrete_state,
        _set_discrete_state,
        fix_law_inputs,
        linearize_law,
    )
    from .systems.controllers import LtiController

    lin, method = linearize_law(law, designed.period)
    if lin.inputs != 4:
        raise ParamsError("controller: a python law exports through its linearization on y")
    context = law.CreateDefaultContext()
    fix_law_inputs(law, context)
    rng = np.random.default_rng(seed)
    scale = np.array([1.0, 5.0, 0.1, 1.0])  # phi [rad], phi_dot [rad/s], theta [rad], theta_dot
    x = _discrete_state(context)
    xc = np.zeros(lin.states)
    out = law.GetOutputPort("wheel_speed_ref")
    worst, peak = 0.0, 0.0
    for _ in range(samples):
        y = rng.normal(size=4) * scale
        law.GetInputPort("y").FixValue(context, y)
        if law.HasInputPort("command"):
            law.GetInputPort("command").FixValue(context, rng.normal(size=4) * 0.1)
        _set_discrete_state(context, x)
        u = float(out.Eval(context)[0])
        u_lin = float((lin.C @ xc + lin.D @ y)[0])
        worst, peak = max(worst, abs(u - u_lin)), max(peak, abs(u_lin))
        if len(x):
            values = law.EvalUniquePeriodicDiscreteUpdate(context)
            x = np.concatenate([values.get_vector(i).CopyToVector()
                                for i in range(values.num_groups())])
        xc = lin.A @ xc + lin.B @ y
    if not worst <= LINEARITY_TOLERANCE * max(peak, 1e-9):
        raise ParamsError(
            f"controller: the python law is not linear (over {samples} random samples its "
            f"output departs from its linearization by {worst:.3g} rad/s of {peak:.3g}; a "
            "command input or a nonlinearity), so it cannot be exported; write it as an LTI "
            "type (state_space, transfer_function) or PID")
    note = (f"python law {designed.config.law_class} exported as its linearization at rest "
            f"({method}; linear within {worst / max(peak, 1e-300):.1e} of its output over "
            f"{samples} random samples)")
    A, B, C, D = lin.A, lin.B, lin.C, lin.D
    linear = DesignedController(
        designed.kind, designed.period, designed.delay_samples,
        lambda: LtiController(A, B, C, D, designed.period), lin,
        -D[0, :4] if not lin.states else None, designed.config,
        {**designed.info, "exported_as": note})
    return linear, note


def export_hash(source_text: bytes, config: bytes) -> str:
    """16 hex digits of SHA-256 over the spec (or controller) file's bytes and the
    configuration it builds (its hash fields zero): a changed spec, or a changed build of the
    same spec, changes it. An identification, not a signature."""
    return hashlib.sha256(_HASH_TAG + source_text + b"\0" + config).hexdigest()[:16]


def expected_hash(source: ExportSource) -> str:
    """The hash an export of ``source`` carries (:func:`export_hash` of its file and the
    configuration the package builds for it): what ``edubal run --spec`` compares the robot's
    with. Builds the C firmware (a compiler is needed)."""
    designed, _ = linear_for_export(source.designed, source.params)
    return export_hash(source.text, bytes(_firmware_block(source.params, designed)._cfg))


def _firmware_block(params: Params, designed):
    """The C float firmware the package runs for ``designed`` (what verify judges)."""
    from .design import motor_pi_gains
    from .firmware import make_firmware
    from .params import copy_params

    params = copy_params(params)
    params.firmware.code = "c"
    firmware = make_firmware(params, designed, motor_pi_gains(params))
    return firmware.diagram.GetSubsystemByName("fused_firmware")


def _c_real(value: float) -> str:
    """A C99 hexadecimal literal of ``value`` (exact: the compiled float is the host's bits)."""
    if value == 0.0:
        return "EDUBAL_R(-0.0)" if np.signbit(value) else "EDUBAL_R(0.0)"
    mantissa, exponent = float(value).hex().split("p")
    mantissa = mantissa.rstrip("0").rstrip(".")
    return f"EDUBAL_R({mantissa}p{exponent})"


def config_c_source(library, cfg, names, header: str) -> str:
    """``edubal_config.c``: every field of ``cfg`` in ``names`` as the firmware holds it."""
    lines = [header, '#include "edubal_config.h"', "",
             "const edubal_fw_config_t edubal_exported_config = {"]
    for name in names:
        kind, values = library.config_get(cfg, name)
        if len(values) == 1:
            v = values[0]
            text = (_c_real(v) + f", /* {float(np.float32(v)):.9g} */" if kind == "real" else
                    f"{int(v)}," if kind == "int32" else f"0x{int(v):08x}u,")
            lines.append(f"    .{name} = {text}")
            continue
        used = len(values)
        while used and values[used - 1] == 0.0 and not np.signbit(values[used - 1]):
            used -= 1
        items = [_c_real(v) for v in values[:used]]
        lines.append(f"    .{name} = {{" + ("" if items else "EDUBAL_R(0.0)"))
        for k in range(0, len(items), 3):
            lines.append("        " + ", ".join(items[k:k + 3]) + ",")
        lines.append("    },")
    lines += ["};", ""]
    return "\n".join(lines)


def _header(name: str, spec_hash: str, source: ExportSource) -> str:
    return f"""#ifndef EDUBAL_CONFIG_H
#define EDUBAL_CONFIG_H
/* {name}: generated by edubal firmware from {source.path.name} ({source.kind}); do not edit,
 * export again. */
#include "edubal_fw.h"

#define EDUBAL_SPEC_NAME "{name}"
#define EDUBAL_SPEC_HASH "{spec_hash}"

/* The firmware's configuration: edubal_app_init(&app, &edubal_exported_config, hal). */
extern const edubal_fw_config_t edubal_exported_config;

#endif /* EDUBAL_CONFIG_H */
"""


_MAKEFILE = """# {name}: the exported controller's builds (generated by edubal firmware; docs/firmware.md).
#   make host   - the emulator's libraries (float: what the robot computes; double)
#   make cross  - the Cortex-M4F archive: core + this configuration (no double-precision calls)
#   make pil    - the QEMU (mps2-an386) image running this configuration
OUT    ?= out
CC     ?= cc
CROSS  ?= arm-none-eabi-
FW     := firmware
CFLAGS_STRICT := {flags}
M4F    := {m4f}
CORE   := {core}
SIL    := $(CORE) $(FW)/sil/edubal_sil.c $(FW)/sil/edubal_sil_exported.c edubal_config.c
DEPS   := $(wildcard $(FW)/*.h $(FW)/*.c $(FW)/sil/*.c $(FW)/pil/*) edubal_config.c edubal_config.h

.PHONY: all host cross pil clean
all: host cross pil

host: $(OUT)/libedubal_fw_float.so $(OUT)/libedubal_fw_double.so
$(OUT)/libedubal_fw_float.so: $(DEPS)
\t@mkdir -p $(OUT)
\t$(CC) $(CFLAGS_STRICT) -O2 -fPIC -shared -I. -I$(FW) -o $@ $(SIL) -lm
$(OUT)/libedubal_fw_double.so: $(DEPS)
\t@mkdir -p $(OUT)
\t$(CC) $(CFLAGS_STRICT) -DEDUBAL_REAL=double -O2 -fPIC -shared -I. -I$(FW) -o $@ $(SIL) -lm

cross: $(OUT)/edubal_controller_m4f.a
$(OUT)/edubal_controller_m4f.a: $(DEPS)
\t@mkdir -p $(OUT)/m4f
\tfor f in $(CORE) edubal_config.c; do \\
\t  $(CROSS)gcc $(CFLAGS_STRICT) -O2 $(M4F) -ffunction-sections -I. -I$(FW) -c $$f \\
\t    -o $(OUT)/m4f/$$(basename $$f .c).o || exit 1; done
\t@! $(CROSS)nm $(OUT)/m4f/*.o | grep -E '__aeabi_d|__aeabi_[fi]2d' \\
\t  || {{ echo "the M4F build calls double-precision routines"; exit 1; }}
\t$(CROSS)ar rcs $@ $(OUT)/m4f/*.o
\t$(CROSS)size $(OUT)/m4f/*.o

pil: $(OUT)/edubal_pil.elf
$(OUT)/edubal_pil.elf: $(DEPS)
\t@mkdir -p $(OUT)
\t$(CROSS)gcc $(CFLAGS_STRICT) -O2 $(M4F) -ffunction-sections -nostartfiles \\
\t  -DEDUBAL_PIL_EXPORTED_CONFIG -I. -I$(FW) -T $(FW)/pil/mps2_an386.ld -Wl,--gc-sections \\
\t  --specs=nano.specs --specs=nosys.specs -o $@ $(FW)/pil/startup_m4.s $(CORE) \\
\t  $(FW)/pil/edubal_pil.c edubal_config.c -lm

clean:
\trm -rf $(OUT)
"""


def _readme(exported: Exported, note: str) -> str:
    s = exported.source
    verified = {"spec": f"the spec `{s.path.name}`", "controller":
                f"the controller file `{s.path.name}` (not a spec: nothing was verified)"}[s.kind]
    return f"""# {exported.name}: an exported EduBal controller

Generated by `edubal firmware` from {verified}; content hash `{exported.spec_hash}`
(compiled in: `EDUBAL_SPEC_HASH`, `spec_hash_hi/lo` of the configuration).
{note}
- `edubal_config.c`, `edubal_config.h`: the firmware's configuration (`edubal_exported_config`).
- `firmware/`: the firmware's C sources; `export.json`: what was exported.

```bash
make host     # out/libedubal_fw_{{float,double}}.so: the emulator's builds
make cross    # out/edubal_controller_m4f.a: Cortex-M4F (arm-none-eabi-gcc)
make pil      # out/edubal_pil.elf: the QEMU mps2-an386 image with this configuration
```

On the robot: link `edubal_config.c` with the firmware core and the board's HAL
(`firmware/port/f28069m/`) and call `edubal_app_init(&app, &edubal_exported_config, hal)` at
boot, `edubal_app_tick(&app)` from the 1 kHz timer interrupt.
"""


def export_firmware(source: ExportSource, out: Path, copy_sources: bool = True) -> Exported:
    """Write the export folder for ``source`` into ``out`` (created; files in it replaced)."""
    from .shipped import firmware_source_path

    designed, note = linear_for_export(source.designed, source.params)
    from .firmware import check_firmware_code
    from .params import copy_params

    params = copy_params(source.params)
    params.firmware.code = "c"
    check_firmware_code(params, designed, "controller")
    block = _firmware_block(params, designed)
    library, cfg = block.library, block._cfg
    spec_hash = export_hash(source.text, bytes(cfg))
    for half, digits in (("spec_hash_hi", spec_hash[:8]), ("spec_hash_lo", spec_hash[8:])):
        if library.lib.edubal_sil_config_set(cfg, half.encode(), np.array([float(int(digits, 16))]),
                                             1) != 0:
            raise RuntimeError(f"C firmware configuration {half}: not set")
    names = [*block.config_names, "spec_hash_hi", "spec_hash_lo"]
    out.mkdir(parents=True, exist_ok=True)
    exported = Exported(out, source.name, spec_hash, bytes(cfg), source, note)
    header = (f"/* {source.name}: generated by edubal firmware from {source.path.name}; "
              f"hash {spec_hash}. Do not edit: export again. */")
    files = {
        "edubal_config.h": _header(source.name, spec_hash, source),
        "edubal_config.c": config_c_source(library, cfg, names, header),
    }
    from .hardware.pil import M4F_FLAGS
    from .systems.c_firmware import C_FLAGS, CORE_SOURCES

    files["Makefile"] = _MAKEFILE.format(name=source.name, flags=" ".join(C_FLAGS),
                                         m4f=" ".join(M4F_FLAGS),
                                         core=" ".join(f"$(FW)/{s}" for s in CORE_SOURCES))
    d = designed
    manifest = {
        "name": source.name, "hash": spec_hash, "source": source.path.name, "kind": source.kind,
        "verified_firmware": source.verified_firmware or None,
        "controller": {"type": d.kind, "rate_hz": 1.0 / d.period,
                       "delay_samples": int(d.delay_samples),
                       "law_states": int(library.config_get(cfg, "law_states")[1][0]),
                       "law": "pid" if int(library.config_get(cfg, "law")[1][0]) else "lti",
                       "linearized": note or None},
        "estimator": params.firmware.estimator,
        "supervisor": {"theta_min_rad": float(library.config_get(cfg, "supervisor.theta_min")[1][0]),
                       "theta_max_rad": float(library.config_get(cfg, "supervisor.theta_max")[1][0])},
        "config_bytes": len(bytes(cfg)),
        "package_version": _version(),
    }
    files["export.json"] = json.dumps(manifest, indent=2, allow_nan=False) + "\n"
    files["README.md"] = _readme(exported, f"\n{note}.\n" if note else "")
    for name, text in files.items():
        (out / name).write_text(text)
        exported.files.append(out / name)
    if copy_sources:
        src = firmware_source_path()
        target = out / "firmware"
        if target.exists():
            shutil.rmtree(target)
        shutil.copytree(src, target, ignore=shutil.ignore_patterns(
            "__init__.py", "__pycache__", "tests", "Makefile", "*.pyc"))
        exported.files.append(target)
    return exported


def _version() -> str:
    from . import __version__

    return __version__


def check_export(exported: Exported, scenario: str = "push", duration: float | None = 2.0,
                 qemu: bool = True) -> list[str]:
    """Build ``exported`` with its own Makefile (host and cross, and the QEMU image) and check
    it: the compiled-in configuration equals the package's, byte for byte; a recorded
    ``scenario`` replays to the bit on the exported host build and, with ``qemu``, in QEMU.
    Returns the lines to print; RuntimeError naming the first failure."""
    from .hardware import pil
    from .systems.c_firmware import FirmwareLibrary

    targets = ["host", "cross"] + (["pil"] if qemu else [])
    from .systems.c_firmware import FirmwareBuildError

    try:
        run = subprocess.run(["make", "-s", "-C", str(exported.out), *targets],
                             capture_output=True, text=True)
    except FileNotFoundError:
        raise FirmwareBuildError("building the export needs make: install it (Debian: apt-get "
                                 "install make) or export with --no-check") from None
    if run.returncode != 0:
        first = (run.stderr.strip().splitlines() or ["no message"])[0]
        raise RuntimeError(f"make -C {exported.out} {' '.join(targets)} failed: {first}")
    lines = [f"built {exported.out}/out: host (float, double), Cortex-M4F"
             + (", QEMU image" if qemu else "")]
    library = FirmwareLibrary("float", exported.out / "out" / "libedubal_fw_float.so")
    compiled = bytes(library.exported_config())
    if compiled != exported.config:
        raise RuntimeError("the compiled-in configuration differs from the one the package runs")
    lines.append(f"compiled-in configuration = the package's, {len(compiled)} bytes")
    recording = pil.record(scenario, exported.source.params, _designed_for_replay(exported),
                           duration=duration)
    recording.config = exported.config
    package = pil.run_host(recording)
    for where, replay in (("exported host build", pil.run_host(recording, library)),
                          *((("exported QEMU image", pil.run_qemu(
                              recording, image=exported.out / "out" / "edubal_pil.elf")),)
                            if qemu else ())):
        differences = pil.compare(replay, package)
        if differences:
            raise RuntimeError(f"{where}: {differences[0]}")
        lines.append(f"{where}: {len(recording.inputs)} ticks of {scenario} bit-exact")
    return lines


def _designed_for_replay(exported: Exported):
    designed, _ = linear_for_export(exported.source.designed, exported.source.params)
    return designed
