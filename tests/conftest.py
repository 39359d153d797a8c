"""Shared fixtures: tests are offline, headless, deterministic."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

os.environ.setdefault("MPLBACKEND", "Agg")
REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="session")
def paper_reproduction():
    """The reproduction with the paper's parameters (computed once per session)."""
    from edubal_drake.analysis.reproduce import reproduce

    return reproduce()


def run_cli(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    """Run ``python -m edubal_drake ARGS`` and capture its output."""
    return subprocess.run([sys.executable, "-m", "edubal_drake", *args], capture_output=True,
                          text=True, cwd=cwd or REPO, timeout=300)


def step(system, context, n: int = 1) -> None:
    """Apply ``n`` periodic discrete updates of ``system`` to ``context``."""
    for _ in range(n):
        if hasattr(system, "take_sample"):  # a SampledBlock (unrestricted update)
            system.take_sample(context)
        else:
            context.SetDiscreteState(system.EvalUniquePeriodicDiscreteUpdate(context))
