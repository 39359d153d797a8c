"""The C firmware (firmware/) in the loop, against the Python firmware it must equal.

* The double build (``-DEDUBAL_REAL=double``) runs the same operations in the same order as
  the Python kernels: it must reproduce the Python firmware's closed-loop trajectories to
  1e-9 of each signal's magnitude on every paper scenario and for every
  exportable example controller, block by block on random states, and give the same as-run
  margins.
* The float build is what the robot computes. Its tolerance is derived from float32
  rounding: every stored value carries a relative error of at most u = 2^-24 per tick, and a
  stable loop forgets an error at the rate of its slowest closed-loop mode, so over a run the
  errors add up to at most N u times a signal's peak magnitude, N the slowest mode's time constant in
  ticks (taken from the as-run model of the run's controller, an independent linear model).
  That bound holds where the loop is smooth: with the encoder quantization made negligible,
  no gearbox backlash (a hybrid contact switch) and no saturation on the way (checked). Where
  the real encoders' counts or the backlash's contact decide, a rounding difference can flip
  one decision, after which the two runs differ as two robots would (siso-step with the
  default 0.5 deg backlash: the wheel-speed references then differ by whole rad/s); there
  the verdicts must agree, and they do on every scenario.
"""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from edubal_drake.analysis.margins import analyse_as_run_margins
from edubal_drake.analysis.models.as_run import as_run_model
from edubal_drake.controllers import Lqr, design_controller, load_controller
from edubal_drake.params import Params, copy_params
from edubal_drake.scenarios import SCENARIOS, run_scenario

REPO = Path(__file__).resolve().parents[1]
U32 = 2.0**-24  # float32 unit roundoff


def _params(code: str, **changes) -> Params:
    """The paper's robot running ``code``; ``changes``: sensor fields, or dotted keys."""
    params = Params()
    params.firmware.code = code
    for key, value in changes.items():
        group, _, field = key.rpartition(".")
        setattr(getattr(params, group or "sensors"), field, value)
    return params


def _differences(a, b) -> dict:
    """Every logged signal: (largest difference, largest magnitude in the reference run)."""
    n = min(len(a.time), len(b.time))
    assert abs(len(a.time) - len(b.time)) <= 1 and a.columns() == b.columns()
    out = {}
    for signal, names in a.names.items():
        for k, name in enumerate(names):
            x, y = a.signals[signal][:n, k], b.signals[signal][:n, k]
            # NaN where the sensors failed (gyro-dropout): at the same samples in both runs
            np.testing.assert_array_equal(np.isnan(x), np.isnan(y), err_msg=f"{signal}.{name}")
            ok = ~np.isnan(x)
            out[f"{signal}.{name}"] = (float(np.max(np.abs(x[ok] - y[ok]), initial=0.0)),
                                       float(np.max(np.abs(x[ok]), initial=0.0)))
    return out


@pytest.fixture(scope="module")
def runs():
    return {}


def _run(cache, name, code, controller=None, **changes):
    key = (name, code, str(controller), tuple(sorted(changes.items())))
    if key not in cache:
        cache[key] = run_scenario(name, _params(code, **changes), controller)
    return cache[key]


@pytest.mark.parametrize("name", sorted(SCENARIOS))
def test_double_build_reproduces_the_python_firmware(name, runs):
    ref = _run(runs, name, "python")
    run = _run(runs, name, "c-double")
    for signal, (diff, scale) in _differences(ref.result, run.result).items():
        assert diff <= 1e-9 * max(scale, 1e-3), f"{name} {signal}: {diff:.3g} of {scale:.3g}"
    assert [c.passed for c in run.checks] == [c.passed for c in ref.checks]


EXAMPLE_CONTROLLERS = sorted(p.name for p in (REPO / "examples" / "controllers").glob("*.yaml"))


@pytest.mark.parametrize("filename", EXAMPLE_CONTROLLERS)
def test_every_example_controller_runs_the_same_in_c(filename, runs):
    """The push scenario with each example controller: the double build equal to the Python
    firmware; a Python law (not exportable) refused in one line naming why."""
    config = load_controller(REPO / "examples" / "controllers" / filename)
    designed = design_controller(config, Params())
    from edubal_drake.firmware import fusable

    if fusable(Params(), designed) is not None:
        with pytest.raises(ValueError, match="firmware.code c-double: .*only LTI and PID laws"):
            run_scenario("push", _params("c-double"), config)
        return
    ref = run_scenario("push", _params("python"), config)
    run = run_scenario("push", _params("c-double"), config)
    for signal, (diff, scale) in _differences(ref.result, run.result).items():
        assert diff <= 1e-9 * max(scale, 1e-3), f"{filename} {signal}: {diff:.3g} of {scale:.3g}"
    single = run_scenario("push", _params("c"), config)
    assert single.passed == ref.passed


def _slowest_mode_ticks(params: Params, designed) -> float:
    """The as-run closed loop's slowest mode, as a time constant in PI ticks."""
    model = as_run_model(params, designed)
    radius = max(abs(np.linalg.eigvals(model.closed_loop())))
    tau = -model.frame_period / math.log(radius)
    return tau * params.firmware.pi_rate_hz


@pytest.mark.parametrize("name", ["paper-fig7", "push", "siso-step"])
def test_float_build_within_float32_rounding_of_the_python_firmware(name, runs):
    # quantization far below float32's resolution, no backlash: a smooth loop
    fine = {"encoder_counts_per_rev": 1e13, "motor.backlash_deg": 0.0}
    ref = _run(runs, name, "python", **fine)
    run = _run(runs, name, "c", **fine)
    # The bound's premise: no saturation on the way (the logged voltages below the limit).
    limit = Params().motor.voltage_limit
    assert np.max(np.abs(ref.result.signals["motor_voltage"])) < limit
    n_ticks = _slowest_mode_ticks(_params("python", **fine), ref.controller)
    assert 100 < n_ticks < 1e5  # a real, slow but stable mode
    for signal, (diff, scale) in _differences(ref.result, run.result).items():
        bound = n_ticks * U32 * scale
        assert diff <= bound, f"{name} {signal}: {diff:.3g} above N u |peak| = {bound:.3g}"
        if signal in ("true_state.theta", "true_state.x"):
            assert diff > 0.0  # float32 really ran: not the double build


@pytest.mark.parametrize("name", sorted(SCENARIOS))
def test_float_build_reaches_the_same_verdicts(name, runs):
    ref = _run(runs, name, "python")
    run = _run(runs, name, "c")
    assert [(c.name, c.passed) for c in run.checks] == [(c.name, c.passed) for c in ref.checks]


def test_boot_state_and_blocks_equal_the_python_kernels():
    """The C firmware's boot state is the Python firmware's; each C block's sample equals its
    Python kernel on random states and inputs (double build, to rounding)."""
    from edubal_drake.design import motor_pi_gains
    from edubal_drake.firmware import make_firmware
    from edubal_drake.systems import controllers as K
    from edubal_drake.systems import estimators as E
    from edubal_drake.systems import pi as PI
    from edubal_drake.systems import supervisor as S

    rng = np.random.default_rng(7)
    for estimator in ("kalman", "complementary"):
        params = _params("c-double")
        params.firmware.estimator = estimator
        designed = design_controller(Lqr(type="lqr4"), params)
        c_block = make_firmware(params, designed, motor_pi_gains(params)).diagram \
            .GetSubsystemByName("fused_firmware")
        params_py = copy_params(params)
        params_py.firmware.code = "python"
        py_block = make_firmware(params_py, designed, motor_pi_gains(params), fused=True).diagram \
            .GetSubsystemByName("fused_firmware")
        context = c_block.CreateDefaultContext()
        boot_c = context.get_discrete_state_vector().CopyToVector()
        boot_py = py_block.CreateDefaultContext().get_discrete_state_vector().CopyToVector()
        np.testing.assert_array_equal(boot_c, boot_py)
        # A whole tick through the interrupt body: what it writes to the HAL's motors is the
        # PI voltage the state holds (the loop's motor_voltage output), for running states.
        for _ in range(50):
            inputs = np.r_[rng.normal(size=2), [0.0, 0.0, 9.81], rng.normal(size=3) * 0.1,
                           [3.3, 3.3, 3.3], np.zeros(4), rng.normal(size=4) * 0.1]
            c_block.get_input_port().FixValue(context, inputs)
            x = boot_c.copy()
            sup = 6 + (5 if estimator == "kalman" else 4)  # the supervisor's slice
            x[sup], x[sup + 6] = 1.0, 10.0  # running, past the soft start
            x[-5:-3] = rng.normal(size=2)  # the PI integrators
            x_next = c_block._tick(context, x)
            assert x_next[-1] == x[-1] + 1
            np.testing.assert_array_equal(c_block._voltage, x_next[-3:-1])
            assert np.any(x_next[-3:-1] != 0.0)
        c = py_block._c
        for _ in range(200):
            x, u = rng.normal(size=6), rng.normal(size=2)
            x[5] = rng.integers(0, 2)
            np.testing.assert_allclose(c_block.block_step("odometry", x, u),
                                       E.odometry_step(x, u, c[0], c[1]), rtol=1e-13, atol=1e-13)
            accel, gyro = rng.normal(size=3) * 5, rng.normal(size=3)
            n = 5 if estimator == "kalman" else 4
            x = rng.normal(size=n)
            x[n - 3] = rng.integers(0, 2)
            expect = (E.kalman_step(x, accel, gyro[1], c[3], c[5], c[6]) if estimator == "kalman"
                      else E.complementary_step(x, accel, gyro[1], c[3], c[4]))
            np.testing.assert_allclose(c_block.block_step("tilt", x, np.r_[accel, gyro]), expect,
                                       rtol=1e-13, atol=1e-13)
            x, wheel, tilt, cmd = (rng.normal(size=10), rng.normal(size=6), rng.normal(size=2),
                                   rng.normal(size=4))
            enable = float(rng.choice([0.0, 0.3, 1.0]))
            np.testing.assert_allclose(
                c_block.block_step("inputs", x, np.r_[wheel, tilt, cmd, enable]),
                K.inputs_step(x, wheel, tilt, cmd, enable, c[7], c[8], c[9]), rtol=1e-13,
                atol=1e-13)
            x, ref, speed = rng.normal(size=4), rng.normal(size=2) * 50, rng.normal(size=2) * 50
            np.testing.assert_allclose(
                c_block.block_step("pi", x, np.r_[ref, speed, enable]),
                PI.pi_step(x, ref, speed, enable, c[10], c[11], c[0], c[12]), rtol=1e-13,
                atol=1e-13)
            x = rng.normal(size=15)
            x[0] = rng.integers(0, 2)
            tilt = rng.normal(size=2) * 0.3
            cells = 3.0 + rng.random(3)
            buttons = rng.integers(0, 2, size=4).astype(float)
            accel = rng.normal(size=3) * 3
            np.testing.assert_allclose(
                c_block.block_step("supervisor", x, np.r_[tilt, wheel, accel, cells, buttons]),
                S.supervisor_step(x, tilt, wheel, accel, cells, buttons, py_block._sup),
                rtol=1e-12, atol=1e-12)
    # The PID law and a delay line of 3.
    from edubal_drake.controllers import Pid

    params = _params("c-double")
    designed = design_controller(Pid(delay_samples=3), params)
    c_block = make_firmware(params, designed, motor_pi_gains(params)).diagram \
        .GetSubsystemByName("fused_firmware")
    pid_c = designed.make_law().constants()
    for _ in range(200):
        x, y, cmd = rng.normal(size=4), rng.normal(size=4), rng.normal(size=4)
        enable = float(rng.choice([0.0, 1.0]))
        np.testing.assert_allclose(c_block.block_step("law", x, np.r_[y, cmd, enable]),
                                   K.pid_step(x, y, enable, pid_c), rtol=1e-13, atol=1e-13)
        x = rng.normal(size=4)
        np.testing.assert_array_equal(c_block.block_step("delay", x, [0.7, enable]),
                                      K.delay_step(x, 0.7, enable))


def _margins(code: str, controller):
    params = _params(code)
    designed = design_controller(controller, params)
    return analyse_as_run_margins(as_run_model(params, designed), designed)


@pytest.mark.parametrize("filename", ["paper_lqr4.yaml", "pid.yaml", "lqi_state_space.yaml"])
def test_as_run_margins_from_the_c_firmware(filename):
    """The as-run model linearized from the C firmware's own block samples: the double build
    gives the Python firmware's margins to 1e-9; the float build to 1e-3 (its Jacobians, by
    central differences of steps of 2^-4, resolve an entry to 2^-24 |x| / 2^-3 ~ 1e-7 |x|,
    which moves the tilt filter's small gain L0 ~ 1e-3 by up to 1e-4 of itself; the margins by
    the same order, allowed 10x)."""
    config = load_controller(REPO / "examples" / "controllers" / filename)
    ref, dbl, flt = (_margins(code, config) for code in ("python", "c-double", "c"))
    for loop in ref.loops:
        for field in ("gain_margin_upper_db", "phase_margin_deg", "delay_margin_s", "disk_margin"):
            a = getattr(loop, field)
            if a is None or not math.isfinite(a):
                continue
            b, c = getattr(dbl.loop(loop.loop), field), getattr(flt.loop(loop.loop), field)
            assert b == pytest.approx(a, rel=1e-9, abs=1e-12), f"{loop.loop} {field}"
            assert c == pytest.approx(a, rel=1e-3), f"{loop.loop} {field}: {c} vs {a}"


def test_no_compiler_is_one_line_naming_what_to_install(tmp_path):
    """Without a C compiler (and nothing built yet): exit 2 and one line, no traceback."""
    env = {"PATH": "/usr/bin:/bin", "CC": str(tmp_path / "no-such-cc"),
           "EDUBAL_CACHE": str(tmp_path / "cache"), "HOME": str(tmp_path), "MPLBACKEND": "Agg"}
    run = subprocess.run([sys.executable, "-m", "edubal_drake", "simulate", "--scenario", "push",
                          "--firmware", "c", "--duration", "0.1"], capture_output=True, text=True,
                         env=env, cwd=tmp_path)
    assert run.returncode == 2, run.stderr
    lines = run.stderr.strip().splitlines()
    assert len(lines) == 1 and "C compiler" in lines[0] and "apt-get install gcc" in lines[0]


def test_a_python_law_is_refused_for_c_in_one_line(tmp_path):
    run = subprocess.run([sys.executable, "-m", "edubal_drake", "simulate", "--scenario", "push",
                          "--firmware", "c", "--controller",
                          str(REPO / "examples" / "controllers" / "python_filtered_rate.yaml"),
                          "--duration", "0.1"], capture_output=True, text=True, cwd=tmp_path)
    assert run.returncode == 2
    lines = run.stderr.strip().splitlines()
    assert len(lines) == 1 and "--firmware c" in lines[0] and "LTI and PID" in lines[0], lines


def test_the_float32_table_in_the_docs_is_what_the_study_computes():
    """docs/firmware.md's float32 / double table comes from analysis/firmware_float32.py."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("firmware_float32",
                                                  REPO / "analysis" / "firmware_float32.py")
    study = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(study)
    table = study.markdown(study.compute(REPO / "examples" / "controllers"))
    text = (REPO / "docs" / "firmware.md").read_text()
    start = text.index("<!-- float32-table -->\n") + len("<!-- float32-table -->\n")
    assert text[start:text.index("<!-- /float32-table -->")] == table


def test_a_spec_chooses_the_firmware_and_bad_choices_are_one_line():
    from edubal_drake.params import ParamsError
    from edubal_drake.verify import load_spec
    from edubal_drake.verify.spec import spec_params

    base = "name: s\\ncontroller: {type: lqr4, rate_hz: 200, delay_samples: 1, design: dlqr}\\n"
    spec = load_spec(text=base.replace("\\n", "\n") + "firmware: c\n")
    assert spec_params(spec).firmware.code == "c"
    assert spec_params(load_spec(text=base.replace("\\n", "\n"), firmware="c-double")) \
        .firmware.code == "c-double"
    with pytest.raises(ParamsError, match="firmware: got 'fortran'"):
        load_spec(text=base.replace("\\n", "\n") + "firmware: fortran\n")
    python_law = (f"name: s\ncontroller: {{type: python, class: "
                  f"'{REPO / 'examples' / 'controllers' / 'filtered_rate_controller.py'}"
                  ":FilteredRateController', options: {K: [-0.816, -2.38, -102.273, -16.969]}, "
                  "rate_hz: 200, delay_samples: 1}\nfirmware: c\n")
    with pytest.raises(ParamsError, match="firmware c: the C firmware cannot run"):
        load_spec(text=python_law)


def test_the_host_loop_refuses_the_c_firmware_in_one_line(tmp_path):
    """The C firmware runs on the robot (emulate --loop robot); the host's loop (emulate --loop
    host, run --loop host) runs the Python firmware: said in one line, exit 2."""
    params = tmp_path / "c.yaml"
    params.write_text("firmware:\n  code: c\n")
    for args in (("emulate", "--params", str(params), "--loop", "host", "--duration", "0.1"),
                 ("emulate", "--firmware", "c", "--loop", "host", "--duration", "0.1"),
                 ("run", "--params", str(params), "--loop", "host", "--robot", "127.0.0.1:9",
                  "--duration", "0.1")):
        run = subprocess.run([sys.executable, "-m", "edubal_drake", *args], capture_output=True,
                             text=True, cwd=tmp_path, timeout=120)
        assert run.returncode == 2, (args, run.stderr)
        lines = run.stderr.strip().splitlines()
        assert len(lines) == 1 and "python" in lines[0].lower() and "host" in lines[0], lines


def test_a_law_beyond_the_c_capacity_is_refused_before_any_work():
    """18 samples of delay in a dlqr design make an 18-state law: more than the C firmware's
    16; the spec is refused in one line naming the capacity."""
    from edubal_drake.params import ParamsError
    from edubal_drake.verify import load_spec

    text = ("name: s\ncontroller: {type: lqr4, rate_hz: 200, delay_samples: 18, design: dlqr}\n"
            "firmware: c\n")
    with pytest.raises(ParamsError, match="firmware c: .*do not fit .*EDUBAL_FW_MAX"):
        load_spec(text=text)
    load_spec(text=text.replace("firmware: c", "firmware: python"))  # fine in Python
