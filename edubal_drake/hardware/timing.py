"""Wall-clock timing of a real-time loop: the period between ticks and the work in each.

Both ends of the link keep one (:class:`~edubal_drake.hardware.emulator.RobotLink`,
:class:`~edubal_drake.hardware.interface.HardwareInterface`) and print its
percentiles when they stop, so a slow or busy machine shows up as numbers.
"""

from __future__ import annotations

import time

import numpy as np

__all__ = ["LoopTimer"]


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
                f"work p99 {s['work_ms_p99']:.3f} ms")
