"""A non-editable install, used from another folder, finds its URDF."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

from .conftest import REPO


def test_wheel_ships_urdf_and_works_from_elsewhere(tmp_path):
    import shutil
    import zipfile

    wheel_dir, target, source = tmp_path / "wheel", tmp_path / "site", tmp_path / "source"
    # built from a copy: building leaves build/ and *.egg-info beside the sources, not in the
    # repository
    source.mkdir()
    for name in ("pyproject.toml", "README.md", "LICENSE"):
        shutil.copy(REPO / name, source / name)
    for folder in ("edubal_drake", "urdf"):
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
    (wheel,) = wheel_dir.glob("edubal_drake-*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    for shipped in ("edubal_drake/hardware/c/edubal_protocol.h", "edubal_drake/urdf/edubal.urdf",
                    "edubal_drake/schemas/verify.schema.json"):
        assert shipped in names, shipped
    assert any(".dist-info/" in n and n.endswith("LICENSE") for n in names)
    subprocess.run([sys.executable, "-m", "pip", "install", "--quiet", "--no-deps",
                    "--target", str(target), str(wheel)], check=True, capture_output=True,
                   timeout=300)
    code = ("import edubal_drake, edubal_drake.plant as p; "
            "from edubal_drake.params import Params; "
            "print(edubal_drake.__file__); print(p.urdf_path()); "
            "pp = p.add_planar_plant(Params()); print(pp.plant.num_positions())")
    env = {**os.environ, "PYTHONPATH": str(target)}
    out = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env, check=True,
                         capture_output=True, text=True, timeout=300).stdout.splitlines()
    assert out[0].startswith(str(target)), out
    assert out[1].startswith(str(target)) and out[1].endswith("edubal.urdf"), out
    assert out[2] == "2"
    # the installed package's own CLI, outside the repository
    script = target / "bin" / "edubal"  # the console script of the installed wheel
    paper = subprocess.run([sys.executable, str(script), "paper", "--json"], cwd=tmp_path,
                           env=env, capture_output=True, text=True, timeout=300)
    assert paper.returncode == 0, paper.stderr
    assert '"ok": true' in paper.stdout
