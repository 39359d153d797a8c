"""Link impairments for the emulator: loss, delay, jitter, corruption, duplication, reordering."""

from __future__ import annotations

import heapq
from dataclasses import dataclass

import numpy as np

__all__ = ["Impairments", "ImpairedQueue"]


@dataclass
class Impairments:
    """Per-frame probabilities and delays, applied in each direction.

    Attributes
    ----------
    loss, corrupt, duplicate, reorder : float
        Probabilities in [0, 1]: drop the frame; flip one random bit; send it
        twice; hold it back behind the next frames (an extra ``2 * delay_ms +
        1 ms``).
    delay_ms, jitter_ms : float
        Fixed delay and uniform extra delay in [0, jitter_ms].
    after_s : float
        The impairments start this long after the first frame (a link that degrades).
    """

    loss: float = 0.0
    delay_ms: float = 0.0
    jitter_ms: float = 0.0
    corrupt: float = 0.0
    duplicate: float = 0.0
    reorder: float = 0.0
    after_s: float = 0.0

    def validate(self) -> "Impairments":
        for name in ("loss", "corrupt", "duplicate", "reorder"):
            v = getattr(self, name)
            if not 0.0 <= v <= 1.0:
                raise ValueError(f"--{name}: a probability in [0, 1], got {v}")
        for name, high, unit in (("delay_ms", 10_000.0, "ms"), ("jitter_ms", 10_000.0, "ms"),
                                  ("after_s", 86_400.0, "s")):
            v = getattr(self, name)
            if not 0.0 <= v <= high:  # NaN fails too
                flag = {"delay_ms": "--delay", "jitter_ms": "--jitter", "after_s": "--impair-after"}
                raise ValueError(f"{flag[name]}: got {v}; use [0, {high:g}] {unit}")
        return self

    @property
    def active(self) -> bool:
        return any((self.loss, self.delay_ms, self.jitter_ms, self.corrupt, self.duplicate,
                    self.reorder))


class ImpairedQueue:
    """Frames in flight: ``push(frame, dest, now)``, then ``due(now)`` returns those to deliver."""

    def __init__(self, impairments: Impairments, rng: np.random.Generator):
        self.imp = impairments
        self.rng = rng
        self._heap: list = []
        self._count = 0
        self._start: float | None = None
        self.stats = {"lost": 0, "corrupted": 0, "duplicated": 0, "reordered": 0}
        # no impairment at all: frames pass in order, due at once (a flood's datagrams then
        # cost a list append each, not a heap push and pop)
        self._passing = not impairments.active
        self._ready: list = []

    def push(self, frame: bytes, dest, now: float) -> None:
        if self._passing:
            self._ready.append((frame, dest))
            return
        imp, rng = self.imp, self.rng
        if self._start is None:
            self._start = now
        if now - self._start < imp.after_s:
            self._count += 1
            heapq.heappush(self._heap, (now, self._count, frame, dest))
            return
        if imp.loss and rng.random() < imp.loss:
            self.stats["lost"] += 1
            return
        copies = 2 if imp.duplicate and rng.random() < imp.duplicate else 1
        if copies == 2:
            self.stats["duplicated"] += 1
        for _ in range(copies):
            data = frame
            if imp.corrupt and rng.random() < imp.corrupt:
                buf = bytearray(data)
                bit = int(rng.integers(0, 8 * len(buf)))
                buf[bit // 8] ^= 1 << (bit % 8)
                data = bytes(buf)
                self.stats["corrupted"] += 1
            delay = imp.delay_ms + (rng.random() * imp.jitter_ms if imp.jitter_ms else 0.0)
            if imp.reorder and rng.random() < imp.reorder:
                delay += 2 * imp.delay_ms + 1.0
                self.stats["reordered"] += 1
            self._count += 1
            heapq.heappush(self._heap, (now + delay * 1e-3, self._count, data, dest))

    def due(self, now: float) -> list:
        if self._passing:
            out, self._ready = self._ready, []
            return out
        out = []
        while self._heap and self._heap[0][0] <= now:
            _, _, data, dest = heapq.heappop(self._heap)
            out.append((data, dest))
        return out
