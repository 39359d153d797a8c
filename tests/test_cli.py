"""The command line as a user runs it."""

from __future__ import annotations

import json

import numpy as np

from edubal_drake.analysis.linearize import closed_form_model
from edubal_drake.params import Params

from .conftest import run_cli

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
