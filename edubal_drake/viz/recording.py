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
    """Write the recorded scene and animation as one standalone HTML file."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(meshcat.StaticHtml())
    return path
