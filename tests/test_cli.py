"""The command line as a user runs it."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from edubal_drake.linearize import closed_form_model
from edubal_drake.params import Params

from .conftest import REPO, run_cli

PAPER_JSON_KEYS = {"A", "B", "C", "eigenvalues_A", "controllability_rank", "K_lqr4", "K_lqr3",
                   "G_num", "G_den", "critical_gain", "equilibrium_tilt_deg", "motor_pi"}


def test_paper_json(tmp_path):
    result = run_cli("paper", "--json", "--out", str(tmp_path))
    assert result.returncode == 0, result.stderr
    data = json.loads(result.stdout)
    assert PAPER_JSON_KEYS <= set(data)
    assert {"Kp", "Ki", "poles", "fitted_K", "fitted_t_em"} <= set(data["motor_pi"])
    assert np.allclose(data["A"], closed_form_model(Params()).A, rtol=1e-9)
    assert data["controllability_rank"] == 4
    assert (tmp_path / "paper.md").read_text().count("|") > 50
    assert json.loads((tmp_path / "paper.json").read_text())["ok"] is True


def test_paper_table_text():
    result = run_cli("paper")
    assert result.returncode == 0, result.stderr
    assert "K_LQR,4x4[2]" in result.stdout and "verdict" in result.stdout
    assert "MISMATCH" not in result.stdout


def test_linearize_json_with_params(tmp_path):
    f = tmp_path / "p.yaml"
    f.write_text("robot: {l: 0.1}\nservo: {t_em: 0.05}\n")
    result = run_cli("linearize", "--params", str(f), "--json")
    assert result.returncode == 0, result.stderr
    data = json.loads(result.stdout)
    assert data["state"] == ["phi", "phi_dot", "theta", "theta_dot"]
    assert {"A", "B", "C", "D"} <= set(data)
    from edubal_drake.params import load_params

    expected = closed_form_model(load_params(f))
    assert np.allclose(data["A"], expected.A, rtol=1e-9)
    assert np.allclose(data["B"], expected.B, rtol=1e-9)


def test_unknown_command_exit_2():
    result = run_cli("fly")
    assert result.returncode == 2
    assert "Traceback" not in result.stderr


def test_simulate_writes_html_csv_png(tmp_path):
    html, csv_path, png = tmp_path / "r.html", tmp_path / "r.csv", tmp_path / "r.png"
    result = run_cli("simulate", "--scenario", "push", "--duration", "1.5", "--html", str(html),
                     "--csv", str(csv_path), "--png", str(png))
    assert result.returncode in (0, 1), result.stderr  # 1.5 s is too short for every check
    assert "the run ends before this window" in result.stdout
    assert html.stat().st_size > 100_000 and "meshcat" in html.read_text().lower()
    import csv

    with open(csv_path) as f:
        rows = list(csv.reader(f))
    header = rows[0]
    assert header[0] == "time" and "true_state.theta" in header and "status.enabled" in header
    times = [float(r[0]) for r in rows[1:]]
    assert times[0] == 0.0 and abs(times[-1] - 1.5) < 0.01
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_simulate_passing_scenario_exit_0():
    result = run_cli("simulate", "--scenario", "fall")
    assert result.returncode == 0, result.stdout + result.stderr
    assert result.stdout.strip().endswith("PASS")


def test_simulate_bad_inputs_exit_2(tmp_path):
    bad_controller = tmp_path / "c.yaml"
    bad_controller.write_text("controller: {type: lqr4, K: [1, 2]}\n")
    cases = [
        (["--scenario", "moonwalk"], "--scenario"),
        (["--scenario", "push", "--duration", "-1"], "--duration"),
        (["--scenario", "push", "--controller", str(bad_controller)], "controller.K"),
        (["--scenario", "push", "--controller", str(tmp_path / "missing.yaml")], "no such controller"),
        (["--scenario", "push", "--csv", str(tmp_path)], "--csv"),
    ]
    for args, expected in cases:
        result = run_cli("simulate", *args)
        assert result.returncode == 2, (args, result.stderr)
        lines = result.stderr.strip().splitlines()
        assert len(lines) == 1 and expected in lines[0], (args, result.stderr)
        assert "Traceback" not in result.stderr


def test_example_controllers(tmp_path):
    """The shipped controller files load and their scenarios pass."""
    examples = REPO / "examples" / "controllers"
    for name, scenario in (("paper_lqr4.yaml", "paper-fig7"), ("dlqr4_delay.yaml", "paper-fig7"),
                           ("paper_siso.yaml", "siso-step")):
        result = run_cli("simulate", "--scenario", scenario, "--controller", str(examples / name))
        assert result.returncode == 0, (name, result.stdout + result.stderr)


@pytest.mark.parametrize("script", ["paper_figures", "run_scenarios", "region_of_attraction",
                                    "backlash_limit_cycles"])
@pytest.mark.parametrize("how", ["script", "module"])
def test_study_scripts_bad_input_exit_2(tmp_path, script, how):
    """As a script in the repository and as a module of the package (python -m)."""
    bad = tmp_path / "bad.yaml"
    bad.write_text("robot: {m: -1}\n")
    run = [str(REPO / "analysis" / f"{script}.py")] if how == "script" else \
        ["-m", f"edubal_drake.studies.{script}"]
    result = subprocess.run([sys.executable, *run, "--params", str(bad), "--out", str(tmp_path)],
                            capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert result.returncode == 2
    assert result.stderr.strip() == f"{script}: error: {bad}: robot.m: got -1.0, must be in [0.01, 100] kg"


def test_examples_copies_every_shipped_example_and_never_overwrites(tmp_path):
    from edubal_drake.shipped import example_files
    from edubal_drake.verify import load_spec

    first = run_cli("examples", "ex", cwd=tmp_path)
    assert first.returncode == 0, first.stderr
    # what the repository holds, listed here independently of example_files()
    expected = {str(p.relative_to(REPO / "examples")): p
                for p in (REPO / "examples").rglob("*")
                if p.is_file() and (p.suffix in (".yaml", ".py", ".ipynb") or (
                    "course" in p.parts and p.suffix in (".yml", ".md")))
                and p.name != "__init__.py" and "__pycache__" not in p.parts}
    expected.update({f"scenarios/built_in/{p.name}": p
                     for p in (REPO / "edubal_drake" / "data" / "scenarios").glob("*.yaml")})
    copied = {str(p.relative_to(tmp_path / "ex")) for p in (tmp_path / "ex").rglob("*")
              if p.is_file()}
    assert copied == set(expected) == set(example_files())
    for rel, src in expected.items():
        assert (tmp_path / "ex" / rel).read_bytes() == src.read_bytes(), rel
    # the copies work where they are: a spec whose controller is a file beside it
    spec = load_spec(tmp_path / "ex" / "specs" / "python_filtered_rate.yaml")
    assert spec.controller.type == "python"
    (tmp_path / "ex" / "specs" / "pid.yaml").write_text("mine\n")
    again = run_cli("examples", "ex", cwd=tmp_path)
    assert again.returncode == 2 and "exists" in again.stderr
    assert (tmp_path / "ex" / "specs" / "pid.yaml").read_text() == "mine\n"
