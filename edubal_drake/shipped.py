"""Files shipped with the package: the documentation, the examples, the built-in scenarios.

They are package data (``edubal_drake.docs``, ``edubal_drake.examples``,
``edubal_drake/data/scenarios``), so an installed package finds them wherever it lives, and
``edubal examples DIR`` copies the examples out for a course to edit.
"""

from __future__ import annotations

import shutil
from importlib import resources
from pathlib import Path

#: Where the built-in scenario files are (inside the package).
SCENARIO_DIR = Path(__file__).parent / "data" / "scenarios"

__all__ = ["SCENARIO_DIR", "docs_path", "examples_path", "example_files", "copy_examples",
           "firmware_source_path"]


def _shipped(package: str, folder: str) -> Path:
    """A data package's folder: installed, or in the repository when the package is used from a
    checkout without being installed (its top-level ``folder``)."""
    try:
        return Path(str(resources.files(package)))
    except ModuleNotFoundError:
        return Path(__file__).resolve().parents[1] / folder


def docs_path(name: str = "") -> Path:
    """The installed documentation folder, or the page ``name`` in it (``"scenarios.md"``)."""
    return _shipped("edubal_drake.docs", "docs") / name


def firmware_source_path() -> Path:
    """The installed C firmware sources (``edubal_fw.c``, ``sil/``, ``port/``; ``firmware/`` of
    the repository)."""
    return _shipped("edubal_drake.firmware_c", "firmware")


def examples_path() -> Path:
    """The installed examples folder (``specs/``, ``controllers/``, ``scenarios/``,
    ``notebooks/``)."""
    return _shipped("edubal_drake.examples", "examples")


def example_files() -> dict[str, Path]:
    """What ``edubal examples`` copies: relative target path -> installed file. The examples'
    specs, controllers, scenarios and the tutorial notebook, the course (``course/``: its
    requirements, student folders and CI files), and the built-in scenarios under
    ``scenarios/built_in``."""
    root = examples_path()
    files = {str(p.relative_to(root)): p
             for folder in ("specs", "controllers", "scenarios", "notebooks")
             for p in sorted((root / folder).glob("*"))
             if p.is_file() and p.suffix in (".yaml", ".py", ".ipynb")}
    # the course: its requirements, student folders, README and CI files
    files.update({str(p.relative_to(root)): p for p in sorted((root / "course").rglob("*"))
                  if p.is_file() and p.suffix in (".yaml", ".yml", ".py", ".md")
                  and "__pycache__" not in p.parts})
    files.update({f"scenarios/built_in/{p.name}": p for p in sorted(SCENARIO_DIR.glob("*.yaml"))})
    return files


def copy_examples(target: str | Path) -> list[Path]:
    """Copy :func:`example_files` into ``target`` (created if missing); returns the written
    paths. FileExistsError naming the first file that is already there, before copying any."""
    target = Path(target)
    files = {target / rel: src for rel, src in example_files().items()}
    for path in files:
        if path.exists() or path.is_symlink():
            raise FileExistsError(str(path))
    written = []
    for path, src in files.items():
        path.parent.mkdir(parents=True, exist_ok=True)
        with open(src, "rb") as f_in, open(path, "xb") as f_out:
            shutil.copyfileobj(f_in, f_out)
        written.append(path)
    return written
