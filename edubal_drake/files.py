"""Output files written whole or not at all.

:func:`atomic_output` gives a temporary file, created exclusively beside the target (no fixed
name to collide with or to follow as a symlink), and renames it onto the target only when the
writing finished; on any error the target is untouched and the temporary file removed. CSV
logs, reports, recordings and videos are written through it.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path

__all__ = ["atomic_output"]


def _umask() -> int:
    """The process's umask, read without changing it (Linux), else by setting and restoring."""
    try:
        for line in open("/proc/self/status"):
            if line.startswith("Umask:"):
                return int(line.split()[1], 8)
    except OSError:
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


@contextlib.contextmanager
def atomic_output(path: str | Path, mode: str = "w", **open_args):
    """``with atomic_output(path) as f: f.write(...)``: ``f`` writes a temporary file beside
    ``path`` that replaces it when the block ends without an error.

    ``mode``: ``"w"`` (text, ``open_args`` such as ``newline=""``) or ``"wb"``; ``None``
    yields the temporary file's :class:`~pathlib.Path` instead of an open file, for writers
    that open the file themselves (an encoder, a plotting library).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, name = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".part")
    tmp = Path(name)
    try:
        try:
            os.fchmod(fd, 0o666 & ~_umask())  # mkstemp: owner-only; a new file's usual mode
        except OSError:
            os.close(fd)
            raise
        if mode is None:
            os.close(fd)
            yield tmp
        else:
            with os.fdopen(fd, mode, **open_args) as f:
                yield f
        tmp.replace(path)
    finally:
        tmp.unlink(missing_ok=True)
