"""Progress bars for long work (tqdm), shown only where someone is watching.

Library code wraps its long loops in :func:`bar`; nothing is drawn unless
:func:`enable` was called, which the command line does when its standard
error is a terminal (``EDUBAL_PROGRESS=0`` or ``1`` overrides). Tests, CI logs
and programs that import the package stay quiet.
"""

from __future__ import annotations

import os
import sys
from contextlib import contextmanager
from typing import Iterable

__all__ = ["enable", "enabled", "bar", "step"]

_state = {"enabled": False}


def enable(on: bool | None = None) -> bool:
    """Turn the bars on or off; ``None``: on when stderr is a terminal (or as
    ``EDUBAL_PROGRESS`` says). Returns the new setting."""
    if on is None:
        forced = os.environ.get("EDUBAL_PROGRESS")
        on = forced == "1" if forced in ("0", "1") else bool(getattr(sys.stderr, "isatty",
                                                                    lambda: False)())
    _state["enabled"] = bool(on)
    return _state["enabled"]


def enabled() -> bool:
    """Whether bars are drawn."""
    return _state["enabled"]


def bar(iterable: Iterable, total: int | None = None, desc: str = "", unit: str = "it"):
    """``tqdm(iterable)`` when enabled, else the iterable itself."""
    if not _state["enabled"]:
        return iterable
    from tqdm import tqdm

    return tqdm(iterable, total=total, desc=desc, unit=unit, leave=False, file=sys.stderr,
                dynamic_ncols=True)


@contextmanager
def step(description: str, tick: float = 0.5):
    """A one-line status for a step without a count (shown when enabled): its description
    and the elapsed time, redrawn every ``tick`` seconds while the step runs."""
    if not _state["enabled"]:
        yield
        return
    import threading

    from tqdm import tqdm

    with tqdm(total=1, desc=description, leave=False, file=sys.stderr,
              bar_format="{desc} ... {elapsed}") as status:
        done = threading.Event()

        def redraw():
            while not done.wait(tick):
                status.refresh()

        ticker = threading.Thread(target=redraw, daemon=True)
        ticker.start()
        try:
            yield
        finally:
            done.set()
            ticker.join()
        status.update(1)
