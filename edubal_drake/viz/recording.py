"""Headless Meshcat: a server on localhost at a free port, recorded and exported as HTML."""

from __future__ import annotations

from pathlib import Path

__all__ = ["make_meshcat", "save_html"]


def make_meshcat():
    """A Meshcat server bound to localhost on the first free port from 7000 (parallel-safe).

    The camera looks at the robot from the front right; grid and axes are hidden.
    """
    import logging

    from pydrake.geometry import Meshcat, MeshcatParams

    drake_log = logging.getLogger("drake")
    level = drake_log.level
    drake_log.setLevel(logging.WARNING)  # the "listening at" notice is noise for a recording
    try:
        meshcat = Meshcat(MeshcatParams(host="localhost", show_stats_plot=False))
    finally:
        drake_log.setLevel(level)
    meshcat.SetCameraPose([0.22, -0.38, 0.2], [0.0, 0.0, 0.1])
    meshcat.SetProperty("/Grid", "visible", False)
    meshcat.SetProperty("/Axes", "visible", False)
    return meshcat


def save_html(meshcat, path: str | Path) -> Path:
    """Write the recorded scene and animation: ``.html`` one standalone page (open it from
    disk); ``.zip`` Meshcat's ``StaticZip``, a thin page and its assets apart (smaller for long
    runs and websites; serve the unzipped folder, e.g. ``python -m http.server``)."""
    from ..files import atomic_output

    path = Path(path)
    data = meshcat.StaticZip() if path.suffix.lower() == ".zip" else \
        meshcat.StaticHtml().encode()
    with atomic_output(path, "wb") as f:  # whole or not at all
        f.write(data)
    return path
