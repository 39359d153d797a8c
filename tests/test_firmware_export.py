"""edubal firmware: a controller exported from its spec as C, built by its own Makefile, checked.

* The compiled configuration (hexadecimal literals parsed by the C compiler) equals, byte for
  byte, the one the package's C firmware runs for the same spec (set field by field through
  ctypes): two independent paths to the same bytes.
* The exported folder builds on its own (copied elsewhere, no package path), and its host
  build and QEMU image replay a recorded simulation to the bit (check_export).
* A linear python law exports as its linearization: the exported C law keeps the Python law's
  verdicts and stays within float32 rounding of its trajectory; a nonlinear one, or one that
  reads the command, is refused in one line before anything is written.
* Bad --out values are one line, exit 2, nothing written or lost.
"""

from __future__ import annotations

import ctypes
import json
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from edubal_drake.firmware_export import (
    check_export,
    export_firmware,
    load_export_source,
)
from edubal_drake.params import Params
from edubal_drake.scenarios import run_scenario
from edubal_drake.systems.c_firmware import FirmwareLibrary

REPO = Path(__file__).resolve().parents[1]
EXAMPLES = REPO / "examples"


def _edubal(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "edubal_drake", *map(str, args)],
                          capture_output=True, text=True, cwd=cwd)


def test_a_spec_exports_builds_and_replays_bit_exact(tmp_path):
    out = tmp_path / "lqr4"
    run = _edubal("firmware", EXAMPLES / "specs" / "paper_lqr4.yaml", "--out", "lqr4",
                  cwd=tmp_path)  # a relative folder: the builds and QEMU find their files
    assert run.returncode == 0, run.stderr
    assert "exported host build: " in run.stdout and "exported QEMU image: " in run.stdout
    manifest = json.loads((out / "export.json").read_text())
    header = (out / "edubal_config.h").read_text()
    assert f'#define EDUBAL_SPEC_HASH "{manifest["hash"]}"' in header
    # the package's configuration for this spec, set through ctypes, against the compiled one
    source = load_export_source(EXAMPLES / "specs" / "paper_lqr4.yaml")
    from edubal_drake.firmware_export import _firmware_block, linear_for_export

    block = _firmware_block(source.params, linear_for_export(source.designed, source.params)[0])
    package = bytearray(bytes(block._cfg))
    compiled = bytes(FirmwareLibrary("float", out / "out" / "libedubal_fw_float.so")
                     .exported_config())
    hash_words = np.frombuffer(compiled[-8:], dtype="<u4")
    assert f"{hash_words[0]:08x}{hash_words[1]:08x}" == manifest["hash"]
    package[-8:] = compiled[-8:]  # spec_hash_hi, spec_hash_lo: the last fields
    assert bytes(package) == compiled
    # the double build of the export holds the same numbers
    double = FirmwareLibrary("double", out / "out" / "libedubal_fw_double.so")
    cfg = double.exported_config()
    for name in ("pi_kp", "law_d", "supervisor.theta_max", "kalman_l0"):
        np.testing.assert_array_equal(double.config_get(cfg, name)[1],
                                      block.library.config_get(block._cfg, name)[1])
    # the same spec again: the same hash; changed: another
    again = export_firmware(source, tmp_path / "again", copy_sources=False)
    assert again.spec_hash == manifest["hash"]
    changed = tmp_path / "changed.yaml"
    changed.write_text((EXAMPLES / "specs" / "paper_lqr4.yaml").read_text() + "\n# edited\n")
    assert export_firmware(load_export_source(changed), tmp_path / "c",
                           copy_sources=False).spec_hash != manifest["hash"]


def test_the_folder_builds_alone(tmp_path):
    source = load_export_source(EXAMPLES / "controllers" / "pid.yaml")
    exported = export_firmware(source, tmp_path / "export")
    moved = tmp_path / "elsewhere" / "pid"
    shutil.copytree(exported.out, moved)
    shutil.rmtree(exported.out)
    run = subprocess.run(["make", "-s", "-C", str(moved), "host", "cross"], capture_output=True,
                         text=True)
    assert run.returncode == 0, run.stderr
    assert (moved / "out" / "edubal_controller_m4f.a").exists()
    assert "EDUBAL_R(0x" in (moved / "edubal_config.c").read_text()


@pytest.mark.parametrize("filename", ["pid.yaml", "lqg_observer.yaml"])
def test_pid_and_observer_exports_replay_bit_exact(filename, tmp_path):
    exported = export_firmware(load_export_source(EXAMPLES / "controllers" / filename),
                               tmp_path / "export")
    lines = check_export(exported, "paper-fig7", duration=1.0)
    qemu = [line for line in lines if line.startswith("exported QEMU image: ")]
    assert qemu and qemu[0].endswith("ticks of paper-fig7 bit-exact"), lines
    assert int(qemu[0].split()[3]) > 900


def test_a_linear_python_law_exports_as_its_linearization(tmp_path):
    path = EXAMPLES / "controllers" / "python_filtered_rate.yaml"
    exported = export_firmware(load_export_source(path), tmp_path / "export", copy_sources=False)
    assert "linearization" in exported.linearized
    from edubal_drake.controllers import load_controller
    from edubal_drake.firmware_export import linear_for_export

    source = load_export_source(path)
    linearized = linear_for_export(source.designed, source.params)[0]
    # the linearization in place of the user's system, both in the Python firmware (double),
    # in a smooth loop (no encoder quantization, no backlash: no decision a rounding can flip):
    # a linear law equals its linearization up to the finite differences' rounding
    smooth = Params()
    smooth.sensors.encoder_counts_per_rev = 1e13
    smooth.motor.backlash_deg = 0.0
    python = run_scenario("push", smooth, load_controller(path))  # the user's LeafSystem
    same = run_scenario("push", smooth, linearized)
    for signal in ("theta", "x"):
        a, b = python.result.get(signal), same.result.get(signal)
        assert np.max(np.abs(a - b)) <= 1e-7 * np.max(np.abs(a)), signal
    python = run_scenario("push", Params(), load_controller(path))
    # and what the robot runs, the C float firmware with it: the same verdicts
    params = Params()
    params.firmware.code = "c"
    assert run_scenario("push", params, linearized).passed == python.passed


_NONLINEAR = """
import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

class Law(LeafSystem):
    def __init__(self, period, options):
        super().__init__()
        self._y = self.DeclareVectorInputPort("y", 4)
        self._c = self.DeclareVectorInputPort("command", 4)
        self._mode = options["mode"]
        self.DeclareVectorOutputPort("wheel_speed_ref", BasicVector(1), self._output)

    def _output(self, context, output):
        y = self._y.Eval(context)
        u = -(0.8 * y[0] + 2.4 * y[1] + 100.0 * y[2] + 17.0 * y[3])
        if self._mode == "tanh":
            u = 5.0 * np.tanh(u / 5.0)
        else:
            u += 3.0 * self._c.Eval(context)[1]
        output.SetAtIndex(0, u)
"""


@pytest.mark.parametrize("mode", ["tanh", "command"])
def test_a_nonlinear_python_law_is_refused_in_one_line(mode, tmp_path):
    (tmp_path / "law.py").write_text(textwrap.dedent(_NONLINEAR))
    (tmp_path / "c.yaml").write_text(
        f"controller: {{type: python, class: law.py:Law, options: {{mode: {mode}}}}}\n")
    out = tmp_path / "out"
    run = _edubal("firmware", tmp_path / "c.yaml", "--out", out)
    assert run.returncode == 2, run.stdout + run.stderr
    assert run.stderr.count("\n") == 1 and "not linear" in run.stderr
    assert not (out / "edubal_config.c").exists()


def test_bad_out_folders_are_one_line_and_nothing_is_lost(tmp_path):
    spec = EXAMPLES / "specs" / "pid.yaml"
    spec = spec if spec.exists() else EXAMPLES / "specs" / "paper_lqr4.yaml"
    keep = tmp_path / "mine"
    keep.mkdir()
    (keep / "thesis.tex").write_text("precious")
    a_file = tmp_path / "file.txt"
    a_file.write_text("x")
    for out, words in ((keep, "not empty"), (a_file, "is a file"),
                       (EXAMPLES, "holds an input")):
        run = _edubal("firmware", spec, "--out", out, "--no-check")
        assert run.returncode == 2 and run.stderr.count("\n") == 1, run.stderr
        assert words in run.stderr
    assert (keep / "thesis.tex").read_text() == "precious" and a_file.read_text() == "x"
    assert sorted(p.name for p in keep.iterdir()) == ["thesis.tex"]
    run = _edubal("firmware", tmp_path / "missing.yaml", "--out", tmp_path / "new")
    assert run.returncode == 2 and run.stderr.count("\n") == 1
    # a previous export is replaced
    out = tmp_path / "export"
    assert _edubal("firmware", spec, "--out", out, "--no-check").returncode == 0
    assert _edubal("firmware", spec, "--out", out, "--no-check").returncode == 0
    # --params only with a controller file
    run = _edubal("firmware", spec, "--out", tmp_path / "p", "--params",
                  REPO / "edubal_drake" / "data" / "paper_params.yaml")
    assert run.returncode == 2 and "--params" in run.stderr


def _exportable():
    import sys

    sys.path.insert(0, str(REPO / "analysis"))
    import firmware_cost

    return firmware_cost.exportable_controllers(EXAMPLES / "controllers")


@pytest.mark.parametrize("filename", _exportable())
def test_the_exported_config_reads_back_as_every_field_the_firmware_uses(filename, tmp_path):
    """Every exportable example controller (each LTI type, PID, the observer): every field the
    package sets for the firmware is written and compiles back to the package's value."""
    source = load_export_source(EXAMPLES / "controllers" / filename)
    exported = export_firmware(source, tmp_path / "e")
    subprocess.run(["make", "-s", "-C", str(exported.out), "out/libedubal_fw_float.so"],
                   check=True, capture_output=True)
    lib = FirmwareLibrary("float", exported.out / "out" / "libedubal_fw_float.so")
    compiled = lib.exported_config()
    reference = ctypes.create_string_buffer(exported.config, len(exported.config))
    from edubal_drake.firmware_export import _firmware_block, linear_for_export

    block = _firmware_block(source.params, linear_for_export(source.designed, source.params)[0])
    for name in block.config_names:
        np.testing.assert_array_equal(lib.config_get(compiled, name)[1],
                                      lib.config_get(reference, name)[1], err_msg=name)


# ------------------------------------------------------- the exported build on the robot
def _robot(source, exported=None, code="c"):
    """An emulated robot (loop robot) running ``source``'s controller, a host on loopback and
    a fake clock: (robot, host, step)."""
    from edubal_drake.firmware_export import expected_hash, linear_for_export
    from edubal_drake.hardware import protocol as P
    from edubal_drake.hardware.emulator import EmulatedRobot, RobotConfig
    from edubal_drake.hardware.host_link import HostLink
    from edubal_drake.hardware.transport import UdpTransport
    from edubal_drake.params import copy_params

    now = [0.0]
    clock = lambda: now[0]  # noqa: E731
    params = copy_params(source.params)
    params.firmware.code = code
    params.supervisor.start_armed = True
    designed, _ = linear_for_export(source.designed, source.params)
    udp = UdpTransport(("127.0.0.1", 0))
    key = b"lab-robot-key-0123456789"
    robot = EmulatedRobot(params, udp, RobotConfig(robot_id=3, key=key), designed, clock=clock,
                          spec_hash=expected_hash(source) if code == "c" else None,
                          exported=exported)
    host = HostLink(UdpTransport(("127.0.0.1", 0), udp.address), 3, key, P.LOOP_ROBOT,
                    P.MsgType.STATE, clock=clock)

    def step(n=1):
        for _ in range(n):
            now[0] += 0.001
            import time

            time.sleep(0.0002)
            robot.tick()

    for _ in range(300):
        host.hello(now[0])
        step()
        host.receive(now[0])
        if host.connected:
            step(3)
            host.receive(now[0])
            break
    assert host.connected
    host.request_parameter = _with_clock(host.request_parameter, step)
    return robot, host, step


def _with_clock(request, step):
    return lambda pid, value=None: request(pid, value, sleep=lambda _: step())


def test_the_exported_build_runs_on_the_emulated_robot_and_names_its_spec(tmp_path):
    from edubal_drake.cli import _running_controller
    from edubal_drake.hardware import protocol as P

    spec = EXAMPLES / "specs" / "pid.yaml"
    exported = export_firmware(load_export_source(spec), tmp_path / "pid")
    subprocess.run(["make", "-s", "-C", str(exported.out), "host"], check=True,
                   capture_output=True)
    library = FirmwareLibrary("float", exported.out / "out" / "libedubal_fw_float.so")
    robot, host, step = _robot(load_export_source(spec), library)
    block = robot.firmware.diagram.GetSubsystemByName("fused_firmware")
    assert block.library.path == library.path  # the export's own build ticks
    words = [int(host.request_parameter(60 + i).value) for i in range(4)]
    assert "".join(f"{w:04x}" for w in words) == exported.spec_hash
    assert host.request_parameter(60, 5.0).result == 4  # read only
    assert _running_controller(host, {exported.spec_hash: str(spec)}) == (
        f"the robot runs the controller of {spec} (hash {exported.spec_hash})")
    assert _running_controller(host, {"0" * 15 + "1": "other.yaml"}).startswith("WARNING")
    # and it balances, armed, with its STATE telemetry
    host.send(P.Arm(1), 0.0)
    step(300)
    states = [f.message() for f in host.receive(0.0) if f.type == P.MsgType.STATE]
    assert states and states[-1].status & P.STATUS_ARMED and states[-1].supervisor_flags & 1
    assert abs(states[-1].estimated_state[2]) < 0.05


def test_the_python_robot_reports_no_exported_controller():
    from edubal_drake.cli import _running_controller

    _, host, _ = _robot(load_export_source(EXAMPLES / "controllers" / "pid.yaml"), code="python")
    assert "no exported controller" in _running_controller(host, {})


def test_an_export_of_another_controller_is_refused_on_the_robot(tmp_path):
    exported = export_firmware(load_export_source(EXAMPLES / "controllers" / "pid.yaml"),
                               tmp_path / "pid")
    subprocess.run(["make", "-s", "-C", str(exported.out), "host"], check=True,
                   capture_output=True)
    library = FirmwareLibrary("float", exported.out / "out" / "libedubal_fw_float.so")
    with pytest.raises(ValueError, match="not the one this controller builds"):
        _robot(load_export_source(EXAMPLES / "specs" / "paper_lqr4.yaml"), library)
    run = _edubal("emulate", "--spec", EXAMPLES / "specs" / "paper_lqr4.yaml", "--exported",
                  exported.out, "--duration", "0.1", "--wait", "0.1")
    assert run.returncode == 2 and run.stderr.count("\n") == 1, run.stderr
    assert "--exported" in run.stderr
    for args, words in ((("emulate", "--exported", exported.out), "needs --spec"),
                        (("emulate", "--spec", EXAMPLES / "specs" / "pid.yaml", "--exported",
                          tmp_path), "not an export folder"),
                        (("run", "--robot", "127.0.0.1:9", "--spec", tmp_path / "no.yaml"),
                         "--spec")):
        run = _edubal(*args)
        assert run.returncode == 2 and run.stderr.count("\n") == 1 and words in run.stderr, (
            args, run.stderr)
