"""A non-editable install, used from another folder, finds its URDF."""

from __future__ import annotations

import os
import subprocess
import sys

from .conftest import REPO


def test_wheel_ships_urdf_and_works_from_elsewhere(tmp_path):
    wheel_dir, target = tmp_path / "wheel", tmp_path / "site"
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--quiet", "--no-deps",
                    "--no-build-isolation", "-w", str(wheel_dir), str(REPO)],
                   check=True, capture_output=True, timeout=300)
    (wheel,) = wheel_dir.glob("edubal_drake-*.whl")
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
