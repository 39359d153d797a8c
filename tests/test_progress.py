"""Progress bars: drawn for a watching terminal (or when asked), silent in logs and libraries."""

from __future__ import annotations

import os
import subprocess
import sys

from edubal_drake import progress
from tests.conftest import REPO


def test_library_code_is_quiet_unless_enabled(capsys):
    previous = progress.enabled()
    try:
        progress.enable(False)
        assert list(progress.bar(range(3), desc="x")) == [0, 1, 2]
        with progress.step("quiet step"):
            pass
        assert capsys.readouterr().err == ""
        progress.enable(True)
        assert list(progress.bar(range(3), desc="loud bar")) == [0, 1, 2]
        assert "loud bar" in capsys.readouterr().err
    finally:
        progress.enable(previous)


def test_enable_follows_the_terminal_and_the_environment(monkeypatch):
    previous = progress.enabled()
    try:
        monkeypatch.setenv("EDUBAL_PROGRESS", "1")
        assert progress.enable() is True
        monkeypatch.setenv("EDUBAL_PROGRESS", "0")
        assert progress.enable() is False
        monkeypatch.delenv("EDUBAL_PROGRESS")
        assert progress.enable() is bool(sys.stderr.isatty())
    finally:
        progress.enable(previous)


def _montecarlo(env_value):
    env = {k: v for k, v in os.environ.items() if k != "EDUBAL_PROGRESS"}
    if env_value is not None:
        env["EDUBAL_PROGRESS"] = env_value
    return subprocess.run([sys.executable, "-m", "edubal_drake", "montecarlo", "--scenario",
                           "push", "--samples", "2", "--duration", "1.2", "--workers", "1"],
                          capture_output=True, text=True, cwd=REPO, env=env, timeout=300)


def test_cli_shows_a_bar_only_on_request_when_stderr_is_a_pipe():
    logged = _montecarlo(None)  # stderr is a pipe, as in CI logs
    assert logged.returncode == 0
    assert "Monte Carlo (push)" not in logged.stderr and "it/s" not in logged.stderr
    shown = _montecarlo("1")
    assert shown.returncode == 0
    assert "Monte Carlo (push)" in shown.stderr


def test_a_step_without_a_count_shows_its_elapsed_time_ticking(capsys):
    """Issue 23.4: a status line for work without a count (the region-of-attraction rows) is
    redrawn while the work runs, so its elapsed time counts up (before: 00:00 until the end)."""
    import time

    previous = progress.enabled()
    try:
        progress.enable(True)
        with progress.step("long step", tick=0.1):
            time.sleep(1.3)
        err = capsys.readouterr().err
    finally:
        progress.enable(previous)
    shown = [line for line in err.replace("\r", "\n").splitlines() if "long step" in line]
    assert any("00:01" in line for line in shown), shown  # drawn during the step, not only after
    assert len(shown) >= 5
