"""examples/course: a course's hand-ins, its shared requirements, and the CI files that verify
them; the commands of the CI files are the ones run here, and the course README's table is
what they find."""

from __future__ import annotations

import html
import json
import os
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from edubal_drake.controllers import CONTROLLER_TYPES
from edubal_drake.params import ParamsError
from edubal_drake.verify import load_spec
from edubal_drake.verify.batch import find_specs

from .conftest import REPO

COURSE = REPO / "examples" / "course"


def _readme_table() -> dict:
    """The course README's table: student -> (controller, verdict, first failing requirement)."""
    rows = {}
    for line in (COURSE / "README.md").read_text().splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if line.startswith("| ") and len(cells) == 5 and cells[0] not in ("student", "---"):
            rows[cells[0]] = tuple(cells[1:4])
    return rows


def _ci_commands() -> dict:
    """The shell commands of each CI file (GitHub Actions steps' run, GitLab's script)."""
    github = yaml.safe_load((COURSE / "ci" / "github-actions.yml").read_text())
    gitlab = yaml.safe_load((COURSE / "ci" / "gitlab-ci.yml").read_text())
    steps = github["jobs"]["verify"]["steps"]
    return {"github": ([s["run"] for s in steps if "run" in s],
                       {k: str(v) for s in steps for k, v in s.get("env", {}).items()}),
            "gitlab": (gitlab["verify"]["script"],
                       {k: str(v) for k, v in gitlab["verify"].get("variables", {}).items()})}


def test_the_course_has_every_controller_type_and_its_specs_load():
    entries = find_specs([COURSE / "students"])
    assert {e.key.split("/")[0] for e in entries} == set(_readme_table())
    types = set()
    for entry in entries:
        if entry.key == "max/spec":
            with pytest.raises(ParamsError, match=r"max/spec.yaml: malformed YAML at line 5"):
                load_spec(entry.path, base=COURSE / "course.yaml")
            continue
        own = load_spec(entry.path)
        judged = load_spec(entry.path, base=COURSE / "course.yaml")
        types.add(judged.controller.type)
        assert own.base_file and Path(own.base_file).resolve() == (COURSE / "course.yaml").resolve()
        assert [u.key for u in judged.uncertainty] == ["robot.l", "robot.m", "servo.t_em"]
        if entry.key == "kim/spec":  # loosened in her own file; the course's value judges her
            assert own.margin_mappings["phase_margin_deg"]["min"] == 5
            assert judged.margin_mappings["phase_margin_deg"]["min"] == 18
            assert judged.base_overrides == ["requirements.phase_margin_deg"]
    assert types == set(CONTROLLER_TYPES)


def test_both_ci_files_run_the_same_commands():
    commands = _ci_commands()
    verify = {name: [c for c in cmds if c.startswith("edubal ")] for name, (cmds, _) in
              commands.items()}
    assert verify["github"] == verify["gitlab"] and len(verify["github"]) == 1
    assert all(c.startswith(("pip install", "edubal ")) for cmds, _ in commands.values()
               for c in cmds)
    # the artifacts are where the command writes them
    gitlab = yaml.safe_load((COURSE / "ci" / "gitlab-ci.yml").read_text())["verify"]["artifacts"]
    args = shlex.split(verify["github"][0])
    summary = Path(args[args.index("--summary") + 1])
    assert Path(gitlab["reports"]["junit"]) == summary / "junit.xml"
    assert all(Path(p).parts[0] == summary.parts[0] for p in gitlab["paths"])


@pytest.mark.slow
def test_the_ci_commands_verify_the_course_as_its_readme_says(tmp_path):
    """The CI files' commands (pip install left out: the package is installed here), run in a
    copy of the course folder: the exit code, the summary's rows against the README's table,
    the JUnit file and the reports where the artifacts are taken from."""
    course = tmp_path / "course"
    shutil.copytree(COURSE, course)
    (cmds, env) = _ci_commands()["github"]
    run_env = {**os.environ, **env, "PATH": f"{Path(sys.executable).parent}{os.pathsep}"
               f"{os.environ.get('PATH', '')}", "EDUBAL_PROGRESS": "0"}
    for command in cmds:
        if command.startswith("pip install"):
            continue
        result = subprocess.run(command, shell=True, cwd=course, env=run_env,
                                capture_output=True, text=True, timeout=1800)
        assert result.returncode == 2, result.stdout + result.stderr  # max's spec: bad input
        assert "Traceback" not in result.stderr
    summary = json.loads((course / "out" / "summary" / "summary.json").read_text())
    found = {r["key"].split("/")[0]: (r["controller"], r["status"], (r["failing"] or [""])[0])
             for r in summary["rows"]}
    assert found == _readme_table()
    # docs/course.md quotes lea's first sentence
    lea = next(r for r in summary["rows"] if r["key"] == "lea/spec")
    quoted = (REPO / "docs" / "course.md").read_text().split('e.g. "')[1].split("...")[0]
    assert lea["message"].startswith(" ".join(quoted.split())), (quoted, lea["message"])
    kim = next(r for r in summary["rows"] if r["key"] == "kim/spec")
    assert kim["base_overrides"] == ["requirements.phase_margin_deg"]
    page = (course / "out" / "summary" / "summary.html").read_text()
    assert html.escape("(ignored, the base's: requirements.phase_margin_deg)") in page
    assert summary["base"] == "course.yaml"
    for row in summary["rows"]:
        if row["status"] in ("pass", "fail"):
            assert (course / "out" / "verify" / row["report"]).is_file()
    junit = (course / "out" / "summary" / "junit.xml").read_text()
    assert junit.count("<testsuite ") == len(summary["rows"]) == len(_readme_table())  # every hand-in
