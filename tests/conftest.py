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


# ---------------------------------------------------------------- real time on a shared machine
#: A real-time test that fails while one CPU ran nothing at user level this long, while the
#: hypervisor held one CPU this long within 0.1 s, or while a CPU ran at under half speed
#: (all seen by the per-CPU monitors of
#: ``busy_machine``, which run above the loops' priority), says nothing about the code.
MACHINE_STALL_EXCUSES = 0.020  # [s]; the tightest watchdog in these tests is 30 ms


class MachineStalled(Exception):
    """A real-time test failed while a CPU was stalled (nothing at user level ran there: the
    hypervisor or the kernel); pytest-rerunfailures runs it again, at most
    ``STALLED_RERUNS`` times (on a shared host the hypervisor's stalls come in bursts). Any
    other failure fails at once. When every attempt failed during a stall, no attempt says
    anything about the code: the test is reported skipped with every attempt's stalls and
    failure, not passed (the CI log shows it as not verified on this machine)."""


STALLED_RERUNS = 4


def pytest_collection_modifyitems(config, items):
    for item in items:
        if "busy_machine" in getattr(item, "fixturenames", ()):
            item.add_marker(pytest.mark.flaky(reruns=STALLED_RERUNS, only_rerun=[MachineStalled]))


@pytest.hookimpl(wrapper=True)
def pytest_pyfunc_call(pyfuncitem):
    machine = pyfuncitem.funcargs.get("busy_machine")
    if machine is None:
        return (yield)
    import time

    start = time.monotonic()
    try:
        return (yield)
    except Exception as failure:
        stalls = machine.stalls(start, time.monotonic(), MACHINE_STALL_EXCUSES)
        if not stalls:
            raise
        shown = ", ".join(f"{gap * 1e3:.0f} ms at +{t - start:.2f} s" for t, gap in stalls)
        message = (f"a CPU ran nothing at user level, the hypervisor held it, or it ran at under "
                   f"half speed ({shown}) during "
                   f"this attempt; it failed with: {str(failure)[:300]}")
        attempts = pyfuncitem.__dict__.setdefault("_stalled_attempts", [])
        attempts.append(message)
        if getattr(pyfuncitem, "execution_count", 1) > STALLED_RERUNS:  # the last attempt
            pytest.skip(f"NOT VERIFIED on this machine: all {len(attempts)} attempts failed "
                        f"while it did not run the code; the last: {message}")
        raise MachineStalled(message) from failure
