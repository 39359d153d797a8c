"""The tutorial notebook runs top to bottom (nbclient), and the committed file is what its
generator writes; the API reference builds (make docs)."""

from __future__ import annotations

import importlib.util
import subprocess
import sys

import pytest

from .conftest import REPO

NOTEBOOK = REPO / "examples" / "notebooks" / "student_controller.ipynb"


def _generator():
    spec = importlib.util.spec_from_file_location("make_tutorial_notebook",
                                                  REPO / "tools" / "make_tutorial_notebook.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_committed_notebook_is_what_its_generator_writes():
    import nbformat

    assert nbformat.writes(_generator().notebook()) + "\n" == NOTEBOOK.read_text()


@pytest.mark.slow
def test_the_tutorial_notebook_runs_and_makes_its_files(tmp_path):
    import nbformat
    from nbclient import NotebookClient
    from PIL import Image

    nb = nbformat.read(NOTEBOOK, as_version=4)
    NotebookClient(nb, timeout=600, kernel_name="python3",
                   resources={"metadata": {"path": str(tmp_path)}}).execute()
    text = "".join(out.get("text", "") for cell in nb.cells if cell.cell_type == "code"
                   for out in cell.get("outputs", []))
    assert "as_run  plant input" in text and "ideal   plant input" in text  # both models
    assert "stable in" in text and text.strip().splitlines()[-1].startswith("[")
    assert "\nPASS\n" in text  # the push scenario with this controller
    out = tmp_path / "notebook_out"
    for name in ("push_tilt.png", "push_signals.png", "push.gif"):
        assert (out / name).stat().st_size > 1000, name
    with Image.open(out / "push.gif") as gif:
        assert gif.n_frames > 10


def test_the_api_reference_builds_from_the_docstrings(tmp_path):
    result = subprocess.run([sys.executable, str(REPO / "tools" / "api_docs.py"), "--out",
                             str(tmp_path)], capture_output=True, text=True, cwd=REPO,
                            timeout=600)
    assert result.returncode == 0, result.stderr[-2000:]
    assert "Warn" not in result.stderr and "does not resolve" not in result.stderr, result.stderr
    pages = {str(p.relative_to(tmp_path)) for p in tmp_path.rglob("*.html")}
    for page in ("index.html", "edubal_drake.html", "edubal_drake/scenarios.html",
                 "edubal_drake/criteria.html", "edubal_drake/verify/spec.html",
                 "edubal_drake/hardware/protocol.html", "edubal_drake/controllers/pid.html"):
        assert page in pages, page
    assert not any("__main__" in p for p in pages)
    scenarios = (tmp_path / "edubal_drake" / "scenarios.html").read_text()
    assert "run_scenario" in scenarios and "load_scenario" in scenarios
    top = (tmp_path / "edubal_drake.html").read_text()
    assert "worst_case" in top  # the lazily loaded top-level names are documented too
