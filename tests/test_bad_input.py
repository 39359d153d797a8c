"""Bad input to every verb: exit 2, one line on stderr naming the field, no traceback, no work.

One table, one row per kind of mistake and verb (add rows as new kinds turn up). Each row
runs the real CLI in a fresh folder and also checks that nothing was written there.
"""

from __future__ import annotations

import pytest

from .conftest import run_cli

SPEC = """name: {name}
controller: {{type: lqr4}}
{extra}
"""

LAWS = """import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem


class Big(LeafSystem):
    def __init__(self, period, options):
        super().__init__()
        self._y = self.DeclareVectorInputPort("y", 4)
        self._x = self.DeclareDiscreteState(1000)
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, lambda c, s: None)
        self.DeclareVectorOutputPort("wheel_speed_ref", BasicVector(1), self._output)

    def _output(self, context, output):
        output.SetAtIndex(0, float(np.array([0.1, 2.04, 90.23, 14.97]) @ self._y.Eval(context)))


class Raises(LeafSystem):
    def __init__(self, period, options):
        super().__init__()
        self._y = self.DeclareVectorInputPort("y", 4)
        self.DeclareVectorOutputPort("wheel_speed_ref", BasicVector(1), self._output)

    def _output(self, context, output):
        output.SetAtIndex(0, {}["nokey"])


class Nan(LeafSystem):
    def __init__(self, period, options):
        super().__init__()
        self._y = self.DeclareVectorInputPort("y", 4)
        self.DeclareVectorOutputPort("wheel_speed_ref", BasicVector(1), self._output)

    def _output(self, context, output):
        output.SetAtIndex(0, float("nan") * float(self._y.Eval(context)[0]))
"""

FILES = {
    "p_range.yaml": "robot: {m: 1.0e-300}\n",
    "p_range.csv": "robot: {m: 0.9}\n",
    "p_huge.yaml": "servo: {t_em: 1.0e+308}\n",
    "p_g.yaml": "robot: {g: 1.0e+308}\n",
    "p_cells.yaml": "battery: {cells: 9}\n",
    "p_seed.yaml": "sensors: {noise_seed: 100000000000000000000}\n",
    "p_type.yaml": "robot: {m: heavy}\n",
    "p_exp.yaml": "robot: {Iyy: 1e-8}\n",
    # a user's LeafSystem with too many states, one that raises, one whose law is not finite
    "laws.py": LAWS,
    "s_rate1.yaml": "name: s\ncontroller: {type: lqr4, rate_hz: 1}\n",
    "s_pi100k.yaml": "name: s\ncontroller: {type: lqr4}\nparams: {firmware: {pi_rate_hz: 100000}, "
                     "sensors: {imu_rate_hz: 100000}}\n",
    "s_big.yaml": "name: s\ncontroller: {type: python, class: laws.py:Big}\n",
    "s_raises.yaml": "name: s\ncontroller: {type: python, class: laws.py:Raises}\n",
    "s_nanlaw.yaml": "name: s\ncontroller: {type: python, class: laws.py:Nan}\n",
    "p_rate.yaml": "sensors: {imu_rate_hz: 1.0e+308}\n",
    "c_rate.yaml": "controller: {type: lqr4, rate_hz: 1.0e+308}\n",
    "s_prob.yaml": SPEC.format(name="s", extra="uncertainty:\n  - {key: robot.m, low: 0.9, high: 1}"
                                               "\nrequirements: {min_stability_probability: 2}"),
    "s_pnan.yaml": SPEC.format(name="s", extra="uncertainty:\n  - {key: robot.m, low: 0.9, high: 1}"
                                               "\nrequirements: {min_stability_probability: .nan}"),
    "s_disk.yaml": SPEC.format(name="s", extra="requirements: {disk_margin: -1}"),
    "s_dup.yaml": SPEC.format(name="s", extra="uncertainty:\n  - {key: robot.m, low: 0.9, high: 1}"
                                              "\n  - {key: robot.m, low: 0.8, high: 1}"),
    "s_multi.yaml": SPEC.format(name="s", extra="requirements: {multiloop_disk_margin: .inf}"),
    "s_nan.yaml": SPEC.format(name="s", extra="requirements: {phase_margin_deg: .nan}"),
    "s_unc.yaml": SPEC.format(name="s", extra="uncertainty:\n  - {key: robot.m, low: -1, high: 1}"),
    "s_path.yaml": SPEC.format(name="'../../x'", extra=""),
    "s_abs.yaml": SPEC.format(name="/abs/x", extra=""),
    "s_empty.yaml": SPEC.format(name="''", extra=""),
    "s_samples.yaml": SPEC.format(name="s", extra="monte_carlo: {samples: 1000000000000}"),
    "s_scen.yaml": SPEC.format(name="s", extra="requirements:\n  scenario_success_probability:\n"
                                               "    {scenario: push, min: 1.5, samples: 10}"),
    "empty.key": "\n",
    "p_bigint.yaml": "robot: {m: " + "9" * 400 + "}\n",
    "p_pi.yaml": "pi_design: {natural_frequency_max: 5}\n",
    "p_imu.yaml": "sensors: {imu_position: [0.0, 0.0, 5.0]}\n",
    "p_fast.yaml": "firmware: {pi_rate_hz: 100000}\n",
    "p_list.yaml": "robot: {m: [1, 2]}\n",
    "p_null.yaml": "robot: {m: null}\n",
    "s_roa.yaml": SPEC.format(name="s", extra="roa: {samples: 1000000000}"),
    "s_seed.yaml": SPEC.format(name="s", extra="monte_carlo: {seed: -1}"),
    "s_bigint.yaml": SPEC.format(name="s", extra="monte_carlo: {samples: " + "9" * 400 + "}"),
    "s_pi.yaml": SPEC.format(name="s", extra="params: {pi_design: {natural_frequency_max: 5}}"),
    "s_vol.yaml": SPEC.format(name="s", extra="roa: {volume_samples: 100000000}"),
    # scenario files (the whole vocabulary's kinds of mistake: tests/test_scenario_files.py)
    "sc_force.yaml": "criteria: [no_trip: {}]\ndisturbances:\n  - push: {force: [1.0e+9, 0, 0]}\n",
    "sc_crit.yaml": "criteria: [fly: {}]\n",
    "sc_cell.yaml": "criteria: [no_trip: {}]\nsensor_faults:\n  - {sensor: battery, channel: '3'}\n",
    "sc_param.yaml": "criteria: [no_trip: {}]\nparams: {robot.m: -1}\n",
    "s_sc.yaml": SPEC.format(name="s", extra="requirements: {scenarios: [sc_crit.yaml]}"),
    "p_cells2.yaml": "battery: {cells: 2}\n",
    "sc_ok.csv": "criteria: [no_trip: {}]\n",  # a valid scenario file, by a path
    "sc_l.yaml": "criteria: [no_trip: {}]\nparams: {robot.l: 0.09}\n",
    "s_box_l.yaml": SPEC.format(name="s", extra="uncertainty:\n  - {key: robot.l, low: 0.08, "
                                                "high: 0.095}"),
}

CASES = [
    # paper / linearize: parameter files
    (("paper", "--params", "p_range.yaml"), "robot.m"),
    (("paper", "--params", "p_type.yaml"), "robot.m"),
    (("paper", "--params", "missing.yaml"), "missing.yaml"),
    (("paper", "--out", "/proc/edubal"), "--out"),
    (("linearize", "--params", "p_g.yaml"), "robot.g"),
    (("linearize", "--params", "p_huge.yaml"), "servo.t_em"),
    # simulate: numbers, files, names
    (("simulate", "--scenario", "push", "--duration", "nan"), "--duration"),
    (("simulate", "--scenario", "push", "--duration", "1e308"), "--duration"),
    (("simulate", "--scenario", "push", "--duration", "abc"), "--duration"),
    (("simulate", "--scenario", "moonwalk"), "--scenario"),
    (("simulate", "--scenario", "push", "--png", "plot.xyz"), "--png"),
    (("simulate", "--scenario", "push", "--csv", "."), "--csv"),
    (("simulate", "--scenario", "push", "--video", "a.avi"), "--video"),
    (("simulate", "--scenario", "push", "--video", "a.gif", "--video-fps", "1000"), "--video-fps"),
    (("simulate", "--scenario", "push", "--params", "p_cells.yaml"), "battery.cells"),
    (("simulate", "--scenario", "push", "--params", "p_seed.yaml"), "sensors.noise_seed"),
    (("simulate", "--scenario", "push", "--params", "p_rate.yaml"), "sensors.imu_rate_hz"),
    (("simulate", "--scenario", "push", "--controller", "c_rate.yaml"), "controller.rate_hz"),
    (("simulate", "--scenario", "sc_force.yaml"), "disturbances[0].push.force"),
    (("simulate", "--scenario", "sc_crit.yaml"), "criteria[0].fly"),
    (("simulate", "--scenario", "sc_param.yaml"), "robot.m"),
    (("simulate", "--scenario", "sc_cell.yaml", "--params", "p_cells2.yaml"),
     "sensor_faults[0].channel"),
    (("simulate", "--scenario", "no_such.yaml"), "no_such.yaml"),
    (("simulate", "--scenario", "./sc_ok.csv", "--csv", "sc_ok.csv"), "--csv"),
    (("montecarlo", "--scenario", "sc_crit.yaml"), "criteria[0].fly"),
    (("montecarlo", "--scenario", "sc_l.yaml", "--spec", "s_box_l.yaml"), "robot.l"),
    (("verify", "s_sc.yaml"), "requirements.scenarios[0]"),
    # verify: specs
    (("verify", "s_prob.yaml"), "min_stability_probability: got 2"),
    (("verify", "s_pnan.yaml"), "min_stability_probability: got nan"),
    (("verify", "s_disk.yaml"), "disk_margin"),
    (("verify", "s_multi.yaml"), "multiloop_disk_margin"),
    (("verify", "s_nan.yaml"), "phase_margin_deg"),
    (("verify", "s_unc.yaml"), "robot.m"),
    (("verify", "s_path.yaml"), "name"),
    (("verify", "s_abs.yaml"), "name"),
    (("verify", "s_empty.yaml"), "name"),
    (("verify", "s_samples.yaml"), "monte_carlo.samples"),
    (("verify", "s_scen.yaml"), "min"),
    (("verify", "--json", "result.txt"), "--json"),
    (("verify", "missing.yaml"), "missing.yaml"),
    # examples: a folder, never overwriting
    (("examples",), "DIR"),
    (("examples", "p_range.yaml"), "not a folder"),
    (("examples", "/proc/edubal"), "cannot write"),
    # montecarlo: bounds on the work
    (("montecarlo", "--scenario", "push", "--samples", "0"), "--samples"),
    (("montecarlo", "--scenario", "push", "--samples", "1e12"), "--samples"),
    (("montecarlo", "--scenario", "push", "--seed", "100000000000000000000"), "--seed"),
    (("montecarlo", "--scenario", "push", "--duration", "1e308"), "--duration"),
    (("montecarlo", "--scenario", "push", "--workers", "0"), "--workers"),
    (("montecarlo", "--scenario", "push", "--spec", "s_unc.yaml"), "robot.m"),
    # emulate: link options
    (("emulate", "--loss", "2"), "--loss"),
    (("emulate", "--delay", "nan"), "--delay"),
    (("emulate", "--command-timeout", "1"), "--command-timeout"),
    (("emulate", "--robot-id", "-1"), "--robot-id"),
    (("emulate", "--robot-id", "70000"), "--robot-id"),
    (("emulate", "--seed", "-1"), "--seed"),
    (("emulate", "--wait", "-1"), "--wait"),
    (("emulate", "--duration", "1e308"), "--duration"),
    (("emulate", "--loop", "elsewhere"), "--loop"),
    (("emulate", "--loop", "host", "--controller", "c_rate.yaml"), "--controller"),
    (("emulate", "--key-file", "empty.key"), "--key-file"),
    (("emulate", "--key", ""), "--key"),
    (("emulate", "--bind", "nonsense"), "--bind"),
    (("emulate", "--params", "p_cells.yaml"), "battery.cells"),
    (("emulate", "--csv", "truth.txt"), "--csv"),
    # run: the host
    (("run",), "--robot"),
    (("run", "--robot", "127.0.0.1:9", "--connect-timeout", "nan"), "--connect-timeout"),
    (("run", "--robot", "127.0.0.1:9", "--watchdog-ms", "-1"), "--watchdog-ms"),
    (("run", "--robot", "127.0.0.1:9", "--set", "pi.kp=1e9"), "pi.kp"),
    (("run", "--robot", "127.0.0.1:9", "--set", "warp=1"), "--set"),
    (("run", "--robot", "127.0.0.1:9", "--set", "pi.kp"), "--set"),
    (("run", "--robot", "127.0.0.1:9", "--controller", "c_rate.yaml"), "--controller"),
    (("run", "--robot", "no-such-host.invalid:9750"), "--robot"),
    (("run", "--robot", "127.0.0.1:9", "--baud", "0"), "--baud"),
    (("run", "--robot", "127.0.0.1:9", "--duration", "-3"), "--duration"),
    (("fly",), "fly"),
    # numbers that pass a naive check: huge integers, in-range values that cannot work together,
    # work that is bounded per flag but not in total
    (("paper", "--params", "p_bigint.yaml"), "robot.m"),
    # YAML 1.1 reads 1e-8 as text: the line says how to write it
    (("paper", "--params", "p_exp.yaml"), "robot.Iyy: expected a number, got '1e-8' (YAML reads an "
     "exponent without a dot and sign as text: write 1.0e-8)"),
    (("verify", "s_dup.yaml"), "uncertainty[1].key: robot.m is already uncertainty[0]"),
    # the lifted as-run model's size grows with the PI samples a controller sample
    (("verify", "s_rate1.yaml"), "controller.rate_hz: the as-run model would lift 1000 PI samples"),
    (("verify", "s_pi100k.yaml"), "controller.rate_hz: the as-run model would lift 500 PI samples"),
    (("verify", "s_big.yaml"), "controller.class: laws.py:Big has 1000 states; at most 40"),
    (("verify", "s_raises.yaml"), "cannot linearize the law (KeyError: 'nokey')"),
    (("verify", "s_nanlaw.yaml"), "controller (its linearization).D: every entry must be finite"),
    (("paper", "--params", "p_pi.yaml"), "pi_design"),
    (("paper", "--params", "p_imu.yaml"), "sensors.imu_position"),
    (("paper", "--params", "p_list.yaml"), "robot.m"),
    (("paper", "--params", "p_null.yaml"), "robot.m"),
    (("paper", "--params", "/dev/zero"), "regular file"),
    (("emulate", "--params", "p_pi.yaml"), "pi_design"),
    (("montecarlo", "--scenario", "push", "--seed", "9" * 400), "--seed"),
    (("montecarlo", "--scenario", "push", "--samples", "100000", "--duration", "600"), "--samples"),
    (("montecarlo", "--scenario", "push", "--workers", "256"), "--workers"),
    (("emulate", "--robot-id", "9" * 400), "--robot-id"),
    (("simulate", "--scenario", "push", "--duration", "3600", "--params", "p_fast.yaml"),
     "--duration"),
    (("simulate", "--scenario", "push", "--params", "p_pi.yaml"), "pi_design"),
    (("simulate", "--scenario", "push", "--csv", "p_range.yaml"), "--csv"),
    (("simulate", "--scenario", "push", "--params", "p_range.csv", "--csv", "p_range.csv"),
     "--csv"),
    (("simulate", "--scenario", "push", "--video", "a.gif", "--video-signals", "cell_4"),
     "cell_4"),
    (("simulate", "--scenario", "push", "--video", "a.gif", "--video-fps", "30"), "--video-fps"),
    (("simulate", "--scenario", "push", "--video", "a.gif", "--duration", "0.004"), "--duration"),
    (("verify", "s_roa.yaml"), "roa.samples"),
    (("verify", "s_vol.yaml"), "roa.volume_samples"),
    (("verify", "s_seed.yaml"), "monte_carlo.seed"),
    (("verify", "s_bigint.yaml"), "monte_carlo.samples"),
    (("verify", "s_pi.yaml"), "pi_design"),
    (("run", "--robot", "127.0.0.1:9", "--loop", "host", "--plot", "tilt_deg"), "--plot"),
    (("run", "--robot", "127.0.0.1:9", "--duration", "1e6"), "--duration"),
]


@pytest.mark.parametrize("args, word", CASES, ids=[" ".join(a) for a, _ in CASES])
def test_bad_input_exits_2_in_one_line_naming_the_field(tmp_path, args, word):
    for name, text in FILES.items():
        (tmp_path / name).write_text(text)
    before = set(p.name for p in tmp_path.iterdir())
    result = run_cli(*args, cwd=tmp_path)
    assert result.returncode == 2, (result.returncode, result.stdout[-500:], result.stderr[-500:])
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert word in lines[0], lines[0]
    assert "Traceback" not in result.stderr
    assert set(p.name for p in tmp_path.iterdir()) == before  # nothing written
    for name, text in FILES.items():  # and no input touched
        assert (tmp_path / name).read_text() == text
