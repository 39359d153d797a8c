"""Wall-clock timing of a real-time loop: the period between ticks and the work in each.

Both ends of the link keep one (:class:`~edubal_drake.hardware.emulator.EmulatedRobot`,
:class:`~edubal_drake.hardware.interface.HardwareInterface`) and print its
percentiles when they stop, so a slow or busy machine shows up as numbers.
"""

from __future__ import annotations

import os
import time
from contextlib import contextmanager

import numpy as np

__all__ = ["LoopTimer", "realtime_priority"]

#: SCHED_FIFO priority of the real-time loops (1 .. 99; low: above every normal process, below
#: the kernel's own real-time threads).
FIFO_PRIORITY = 10


@contextmanager
def realtime_priority(enabled: bool = True):
    """While inside: this process scheduled ahead of normal processes, as a real-time loop
    on Linux should be (the robot's firmware has a core of its own; its stand-in asks for
    one): SCHED_FIFO if permitted, else a nice value of -10, else unchanged. Yields a short
    description of what it got; the previous policy comes back on exit.

    The loops sleep every tick, and Linux keeps 5 % of each second for normal processes
    (``sched_rt_runtime_us``), so a busy loop cannot lock the machine up.
    """
    if not enabled or not hasattr(os, "sched_setscheduler"):
        yield "normal scheduling"
        return
    policy, param = os.sched_getscheduler(0), os.sched_getparam(0)
    nice = os.getpriority(os.PRIO_PROCESS, 0)
    got = "normal scheduling (no permission for a real-time policy or a lower nice value)"
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(FIFO_PRIORITY))
        got = f"SCHED_FIFO priority {FIFO_PRIORITY}"
    except (PermissionError, OSError):
        try:
            os.setpriority(os.PRIO_PROCESS, 0, -10)
            got = "nice -10"
        except (PermissionError, OSError):
            pass
    try:
        yield got
    finally:
        try:
            os.sched_setscheduler(0, policy, param)
            os.setpriority(os.PRIO_PROCESS, 0, nice)
        except (PermissionError, OSError):
            pass


class LoopTimer:
    """The last ``2**bits`` ticks' periods and work durations (a ring buffer) [s]."""

    def __init__(self, bits: int = 20):
        self._periods = np.full(1 << bits, np.nan)
        self._work = np.zeros(1 << bits)
        self._mask = (1 << bits) - 1
        self._last = None
        self._ticks = 0
        self._start = None

    def begin(self) -> float:
        """Mark the start of a tick; returns ``time.perf_counter()``."""
        self._start = time.perf_counter()
        slot = self._ticks & self._mask
        self._periods[slot] = self._start - self._last if self._last is not None else np.nan
        self._last = self._start
        return self._start

    def end(self) -> float:
        """Mark the end of the tick's work; returns its duration [s]."""
        work = time.perf_counter() - self._start
        self._work[self._ticks & self._mask] = work
        self._ticks += 1
        return work

    def last_work_us(self) -> int:
        """The work of the last finished tick [us] (0 before the first)."""
        if not self._ticks:
            return 0
        return int(self._work[(self._ticks - 1) & self._mask] * 1e6)

    def last_period_and_work_ms(self) -> tuple[float, float]:
        """(period, work) of the tick in progress and of the last finished one [ms] (0 when
        unknown)."""
        if not self._ticks:
            return 0.0, 0.0
        period = self._periods[self._ticks & self._mask]
        work = self._work[(self._ticks - 1) & self._mask]
        return (float(period) * 1e3 if np.isfinite(period) else 0.0), float(work) * 1e3

    def summary(self, late: float = 2e-3) -> dict:
        """Percentiles of the period and the work [ms] over the ticks kept, and how many
        periods exceeded ``late`` seconds; empty before two ticks."""
        n = min(self._ticks, len(self._periods))
        periods = self._periods[:n]
        periods = periods[np.isfinite(periods)] * 1e3
        if not len(periods):
            return {}
        p50, p99, p999 = np.percentile(periods, [50, 99, 99.9])
        return {"period_ms_p50": float(p50), "period_ms_p99": float(p99),
                "period_ms_p99_9": float(p999), "period_ms_max": float(periods.max()),
                "late_ticks": int(np.sum(periods > late * 1e3)),
                "work_ms_p50": float(np.percentile(self._work[:n] * 1e3, 50)),
                "work_ms_p99": float(np.percentile(self._work[:n] * 1e3, 99)),
                "ticks": int(len(periods))}

    def line(self, late: float = 2e-3) -> str:
        """One line for a summary, or '' before two ticks."""
        s = self.summary(late)
        if not s:
            return ""
        return (f"loop period p50 {s['period_ms_p50']:.3f} ms, p99 {s['period_ms_p99']:.3f}, "
                f"p99.9 {s['period_ms_p99_9']:.3f}, max {s['period_ms_max']:.2f}; "
                f"{s['late_ticks']} ticks over {late * 1e3:g} ms of the last {s['ticks']}; "
                f"work p50 {s['work_ms_p50']:.3f} ms, p99 {s['work_ms_p99']:.3f}")
