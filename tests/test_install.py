"""The built wheel: what it ships, a non-editable install used from another folder, and a fresh
virtual environment that runs the CLI outside the repository (paper, examples, simulate,
verify)."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import pytest

from .conftest import REPO

SHIPPED = ("edubal_drake/firmware_c/edubal_protocol.h", "edubal_drake/urdf/edubal.urdf",
           "edubal_drake/schemas/verify.schema.json", "edubal_drake/data/scenarios/push.yaml",
           "edubal_drake/examples/specs/pid.yaml",
           "edubal_drake/examples/controllers/filtered_rate_controller.py",
           "edubal_drake/examples/scenarios/drive_push.yaml", "edubal_drake/docs/scenarios.md",
           "edubal_drake/examples/notebooks/student_controller.ipynb",
           "edubal_drake/studies/servo_step.py", "edubal_drake/studies/_study.py",
           "edubal_drake/docs/img/video_frame.png", "edubal_drake/docs/firmware.md",
           "edubal_drake/firmware_c/edubal_fw.c", "edubal_drake/firmware_c/edubal_fw.h",
           "edubal_drake/firmware_c/edubal_app.c", "edubal_drake/firmware_c/edubal_hal.h",
           "edubal_drake/firmware_c/sil/edubal_sil.c", "edubal_drake/firmware_c/edubal_math.c",
           "edubal_drake/firmware_c/pil/edubal_pil.c", "edubal_drake/firmware_c/pil/startup_m4.s",
           "edubal_drake/firmware_c/pil/mps2_an386.ld", "edubal_drake/firmware_c/edubal_math.h",
           "edubal_drake/firmware_c/edubal_link.c", "edubal_drake/firmware_c/edubal_link.h",
           "edubal_drake/firmware_c/sil/edubal_sil_exported.c",
           "edubal_drake/firmware_c/port/f28069m/hal_f28069m.c")


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    """The wheel, built from a copy of the sources: building leaves build/ and *.egg-info
    beside the sources, and none of that may appear in the repository."""
    tmp = tmp_path_factory.mktemp("wheel")
    wheel_dir, source = tmp / "wheel", tmp / "source"
    source.mkdir()
    for name in ("pyproject.toml", "README.md", "LICENSE"):
        shutil.copy(REPO / name, source / name)
    for folder in ("edubal_drake", "urdf", "examples", "docs", "analysis", "firmware"):
        shutil.copytree(REPO / folder, source / folder,
                        ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))

    def built():  # what a build leaves in the repository
        return sorted(str(p) for folder in ("build", "edubal_drake.egg-info")
                      for p in (REPO / folder).rglob("*") if p.is_file()) \
            if any((REPO / f).exists() for f in ("build", "edubal_drake.egg-info")) else []

    before = {p: Path(p).stat().st_mtime for p in built()}
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--quiet", "--no-deps",
                    "--no-build-isolation", "-w", str(wheel_dir), str(source)],
                   check=True, capture_output=True, timeout=300)
    assert {p: Path(p).stat().st_mtime for p in built()} == before  # nothing built there
    (path,) = wheel_dir.glob("edubal_drake-*.whl")
    return path


def test_wheel_ships_its_data_and_works_from_elsewhere(wheel, tmp_path):
    names = zipfile.ZipFile(wheel).namelist()
    for shipped in SHIPPED:
        assert shipped in names, shipped
    # every module of the package's source tree (subpackages too) is in the wheel
    sources = {str(p.relative_to(REPO)) for p in (REPO / "edubal_drake").rglob("*.py")
               if "__pycache__" not in p.parts}
    assert sources - set(names) == set()
    assert any(".dist-info/" in n and n.endswith("LICENSE") for n in names)
    target = tmp_path / "site"
    subprocess.run([sys.executable, "-m", "pip", "install", "--quiet", "--no-deps",
                    "--target", str(target), str(wheel)], check=True, capture_output=True,
                   timeout=300)
    code = ("import edubal_drake, edubal_drake.plant as p; "
            "from edubal_drake.params import Params; "
            "from edubal_drake.shipped import docs_path, example_files; "
            "print(edubal_drake.__file__); print(p.urdf_path()); "
            "pp = p.add_planar_plant(Params()); print(pp.plant.num_positions()); "
            "print(docs_path('scenarios.md').is_file()); print(len(example_files()))")
    env = {**os.environ, "PYTHONPATH": str(target)}
    out = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env, check=True,
                         capture_output=True, text=True, timeout=300).stdout.splitlines()
    assert out[0].startswith(str(target)), out
    assert out[1].startswith(str(target)) and out[1].endswith("edubal.urdf"), out
    assert out[2] == "2" and out[3] == "True"
    examples = sorted(p for p in (REPO / "examples").rglob("*")
                      if (p.suffix in (".yaml", ".py", ".ipynb")
                          or ("course" in p.parts and p.suffix in (".yml", ".md")))
                      and p.name != "__init__.py" and ".ipynb_checkpoints" not in p.parts
                      and "__pycache__" not in p.parts)
    builtin = sorted((REPO / "edubal_drake" / "data" / "scenarios").glob("*.yaml"))
    assert int(out[4]) == len(examples) + len(builtin)
    # the installed package's own CLI, outside the repository
    script = target / "bin" / "edubal"  # the console script of the installed wheel
    paper = subprocess.run([sys.executable, str(script), "paper", "--json"], cwd=tmp_path,
                           env=env, capture_output=True, text=True, timeout=300)
    assert paper.returncode == 0, paper.stderr
    assert '"ok": true' in paper.stdout


@pytest.mark.slow
def test_a_fresh_venv_runs_the_course_workflow_from_the_wheel(wheel, tmp_path):
    """A new virtual environment with only the wheel installed (its dependencies borrowed from
    this environment's site-packages by a .pth line, so the test stays offline; the
    repository's editable install is not on the path): edubal paper, examples, simulate of a
    built-in and of a copied scenario file, verify of a copied spec and a study (python -m), all
    in a folder outside the repository."""
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True, timeout=300)
    py = venv / "bin" / "python"
    site = Path(subprocess.run([str(py), "-c", "import sysconfig; "
                                "print(sysconfig.get_paths()['purelib'])"],
                               check=True, capture_output=True, text=True).stdout.strip())
    (site / "zz_borrowed_dependencies.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    subprocess.run([str(py), "-m", "pip", "install", "--quiet", "--no-deps", "--no-index",
                    str(wheel)], check=True, capture_output=True, timeout=300)
    work = tmp_path / "course"
    work.mkdir()
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    env["MPLBACKEND"] = "Agg"

    def edubal(*args: str) -> subprocess.CompletedProcess:
        return subprocess.run([str(venv / "bin" / "edubal"), *args], cwd=work, env=env,
                              capture_output=True, text=True, timeout=600)

    where = subprocess.run([str(py), "-c", "import edubal_drake; print(edubal_drake.__file__)"],
                           cwd=work, env=env, check=True, capture_output=True, text=True)
    assert where.stdout.strip().startswith(str(site)), where.stdout
    paper = edubal("paper")
    assert paper.returncode == 0 and "all rows agree with the paper" in paper.stdout, paper.stderr
    copied = edubal("examples", "ex")
    assert copied.returncode == 0, copied.stderr
    assert (work / "ex" / "specs" / "pid.yaml").is_file()
    assert str(site) in copied.stdout  # the documentation's installed location
    push = edubal("simulate", "--scenario", "push", "--csv", "push.csv")
    assert push.returncode == 0 and push.stdout.strip().endswith("PASS"), push.stdout
    mine = edubal("simulate", "--scenario", "ex/scenarios/drive_push.yaml")
    assert mine.returncode == 0, mine.stdout + mine.stderr
    verdict = edubal("verify", "ex/specs/python_filtered_rate.yaml", "--out", "reports")
    assert verdict.returncode == 0, verdict.stdout[-2000:] + verdict.stderr[-2000:]
    assert (work / "reports" / "python-filtered-rate.html").is_file()  # its spec name
    study = subprocess.run([str(py), "-m", "edubal_drake.studies.servo_step", "--out", "studies"],
                           cwd=work, env=env, capture_output=True, text=True, timeout=600)
    assert study.returncode == 0, study.stderr[-2000:]
    assert (work / "studies" / "servo_step.svg").is_file()
