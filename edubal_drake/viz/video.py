"""Trajectory videos for slides and lecture notes: the robot beside its signals (.gif, .mp4).

The left panel is a side view of EduBal drawn to scale from the URDF (the
body's visual boxes in its x-z plane, the wheel of radius ``robot.r`` with a
spoke that turns with it), placed at the logged position and pitch; the right
panels are the chosen signals over the whole run with a moving time cursor,
each axis in one unit (angles in degrees, rates in deg/s). Frames are drawn
with matplotlib (Agg) and encoded with Pillow (GIF) or ffmpeg (MP4, H.264,
yuv420p: plays in browsers and presentation programs).
"""

from __future__ import annotations

import math
import shutil
import subprocess
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

__all__ = ["render_video", "video_suffixes", "check_video_request", "frame_count", "SIGNAL_UNITS",
           "DEFAULT_SIGNALS", "MAX_FRAMES", "VideoError", "body_outline"]

DEFAULT_SIGNALS = ("theta", "x", "voltage_left")
#: The most frames a video may have: a GIF keeps every frame in memory (about 0.5 MB each at
#: 960 x 540), an MP4 streams them to ffmpeg.
MAX_FRAMES = {".gif": 1500, ".mp4": 30000}
_ANGLES = {"yaw", "theta", "phi_left", "phi_right", "phi_hat", "theta_dev_hat", "theta_hat",
           "theta_ref", "roll"}
_RATES = {"yaw_rate", "theta_dot", "phi_dot_left", "phi_dot_right", "phi_dot_hat",
          "theta_dot_hat", "theta_dot_hat_raw", "phi_dot_ref"}
#: Display unit and scale (SI value times scale) of each logged element a video can show.
SIGNAL_UNITS = {
    **{name: ("deg", 180.0 / math.pi) for name in _ANGLES},
    **{name: ("deg/s", 180.0 / math.pi) for name in _RATES},
    **{name: ("m", 1.0) for name in ("x", "y", "axle_height", "position_ref")},
    **{name: ("m/s", 1.0) for name in ("x_dot", "y_dot", "velocity_ref")},
    **{f"voltage_{w}": ("V", 1.0) for w in ("left", "right")},
    **{f"current_{w}": ("A", 1.0) for w in ("left", "right")},
    **{f"cell_{i}": ("V", 1.0) for i in range(1, 9)},
    "soc": ("1", 1.0),
}


class VideoError(ValueError):
    """A video that cannot be made as asked (the message names the option and the fix)."""


def video_suffixes() -> tuple[str, ...]:
    """The file suffixes :func:`render_video` writes."""
    return (".gif", ".mp4")


def frame_count(duration: float, fps: int, speed: float) -> int:
    """Frames of a video of a run of ``duration`` simulated seconds."""
    return int(math.floor(duration / (speed / fps) + 1e-9)) + 1


def check_video_request(path: str | Path, signals, duration: float | None = None,
                        fps: int = 25, speed: float = 1.0) -> None:
    """Raise :class:`VideoError` for an unsupported suffix, an unknown signal, a missing
    encoder or too many frames (with ``duration``), before any simulation runs."""
    suffix = Path(path).suffix.lower()
    if suffix not in video_suffixes():
        raise VideoError(f"--video: {path}: use a .gif or .mp4 file")
    if suffix == ".mp4" and shutil.which("ffmpeg") is None:
        raise VideoError("--video: .mp4 needs ffmpeg (Debian: apt-get install ffmpeg; "
                         "make ffmpeg does it); .gif needs nothing more")
    signals = list(signals)
    if not 1 <= len(signals) <= 4:
        raise VideoError("--video-signals: give 1 to 4 signal names")
    for name in signals:
        if name not in SIGNAL_UNITS:
            raise VideoError(f"--video-signals: unknown signal {name!r}; choose from "
                             f"{', '.join(sorted(SIGNAL_UNITS))}")
    if duration is not None and frame_count(duration, fps, speed) > MAX_FRAMES[suffix]:
        raise VideoError(f"--video: {frame_count(duration, fps, speed)} frames is more than "
                         f"{MAX_FRAMES[suffix]} for a {suffix}; raise --video-speed, lower "
                         "--video-fps or --duration")


def body_outline(urdf: str | Path | None = None) -> list[tuple[float, float, float, float]]:
    """The body's visual boxes in its x-z plane: (x_center, z_center, length_x, height_z) [m]
    in the body frame (origin on the axle), from the URDF's ``body`` link."""
    from ..plant import urdf_path

    root = ET.parse(str(urdf or urdf_path())).getroot()
    boxes = []
    for link in root.iter("link"):
        if link.get("name") != "body":
            continue
        for visual in link.iter("visual"):
            box = visual.find("geometry/box")
            if box is None:
                continue
            origin = visual.find("origin")
            xyz = [float(v) for v in (origin.get("xyz") if origin is not None else "0 0 0").split()]
            sx, _, sz = (float(v) for v in box.get("size").split())
            boxes.append((xyz[0], xyz[2], sx, sz))
    if not boxes:
        raise VideoError("the URDF has no body boxes to draw")
    return boxes


def render_video(result, params, path: str | Path, signals=DEFAULT_SIGNALS, fps: int = 25,
                 speed: float = 1.0, title: str = "", width_px: int = 960,
                 height_px: int = 540) -> Path:
    """Write a video of ``result`` (:class:`~edubal_drake.closed_loop.SimulationResult`).

    Parameters
    ----------
    path : str or Path
        ``.gif`` (Pillow) or ``.mp4`` (ffmpeg).
    signals : sequence of str
        1 to 4 logged element names (keys of :data:`SIGNAL_UNITS`) plotted beside the robot.
    fps : int
        Frames per second of the video (1 .. 60).
    speed : float
        Simulated seconds per second of video (0.05 .. 20).
    width_px, height_px : int
        Frame size (even numbers, 160 .. 3840 by 120 .. 2160).

    Returns the path. The frames sample the run at ``speed / fps`` simulated seconds, from
    its first to its last log time.
    """
    path = Path(path)
    t = np.asarray(result.time, dtype=float)
    check_video_request(path, signals, float(t[-1] - t[0]) if t.size else None, fps, speed)
    if not (isinstance(fps, int) and 1 <= fps <= 60):
        raise VideoError("--video-fps: a whole number in 1 .. 60")
    if path.suffix.lower() == ".gif" and 100 % fps:
        # GIF delays are whole hundredths of a second; browsers slow down delays under 2 cs
        raise VideoError("--video-fps: a GIF plays at 1, 2, 4, 5, 10, 20, 25 or 50 frames/s")
    if not (math.isfinite(speed) and 0.05 <= speed <= 20):
        raise VideoError("--video-speed: simulated seconds per video second in 0.05 .. 20")
    if not (160 <= width_px <= 3840 and 120 <= height_px <= 2160
            and width_px % 2 == 0 and height_px % 2 == 0):
        raise VideoError("video size: even numbers of pixels, 160 .. 3840 by 120 .. 2160")
    frames = _frames(result, params, list(signals), fps, speed, title, width_px, height_px)
    from ..files import atomic_output

    with atomic_output(path, None) as tmp:  # whole or not at all
        if path.suffix.lower() == ".gif":
            _write_gif(tmp, frames, fps)
        else:
            _write_mp4(tmp, frames, fps, width_px, height_px)
    return path


def _frames(result, params, signals, fps, speed, title, width_px, height_px):
    """Yield the frames as (height, width, 3) uint8 arrays."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Circle, Polygon

    t = np.asarray(result.time, dtype=float)
    if t.size < 2:
        raise VideoError("the run logged fewer than two samples: nothing to animate")
    x = result.get("x")
    theta = result.get("theta")
    try:  # the axle's height (lifted in the pickup scenario); the wheel radius when rolling
        axle = result.get("axle_height")
    except KeyError:
        axle = np.full_like(t, params.robot.r)
    axle = np.where(np.isfinite(axle), axle, params.robot.r)
    # the wheel's rotation in the world: the wheel angle relative to the body plus the pitch
    wheel = result.get("phi_left") + theta
    r = params.robot.r
    boxes = body_outline()
    dpi = 100
    fig = plt.figure(figsize=(width_px / dpi, height_px / dpi), dpi=dpi)
    n = len(signals)
    grid = fig.add_gridspec(n, 2, width_ratios=(1.0, 1.3), left=0.08, right=0.98, top=0.9,
                            bottom=0.1, wspace=0.25, hspace=0.35)
    scene = fig.add_subplot(grid[:, 0])
    height = max(z + h / 2 for _, z, _, h in boxes) + r
    half = 1.2 * height
    scene.set_aspect("equal")
    scene.set_ylim(-0.05 * height, 1.3 * height)
    scene.set_xlabel("x [m]")
    scene.set_ylabel("z [m]")
    scene.axhline(0.0, color="0.3", lw=1.5)
    polygons = [scene.add_patch(Polygon(np.zeros((4, 2)), closed=True, fc="#4a78b5", ec="#1f3b63",
                                        lw=0.8, alpha=0.9)) for _ in boxes]
    wheel_patch = scene.add_patch(Circle((0, r), r, fc="0.15", ec="k"))
    (spoke,) = scene.plot([], [], color="white", lw=2)
    time_text = scene.text(0.02, 0.95, "", transform=scene.transAxes, va="top", fontsize=10)
    axes, cursors = [], []
    for i, name in enumerate(signals):
        unit, scale = SIGNAL_UNITS[name]
        ax = fig.add_subplot(grid[i, 1])
        y = result.get(name) * scale
        every = max(1, len(t) // 4000)  # at most 4000 points a line: each frame redraws it
        ax.plot(t[::every], y[::every], lw=1.2, color=f"C{i}")
        ax.set_xlim(t[0], t[-1])
        finite = y[np.isfinite(y)]
        lo, hi = (float(finite.min()), float(finite.max())) if finite.size else (-1.0, 1.0)
        pad = 0.08 * max(hi - lo, 1e-9)
        ax.set_ylim(lo - pad, hi + pad)
        ax.set_ylabel(f"{name} [{unit}]", fontsize=9)
        ax.grid(alpha=0.3)
        if i == n - 1:
            ax.set_xlabel("time [s]")
        else:
            ax.tick_params(labelbottom=False)
        cursors.append(ax.axvline(t[0], color="k", lw=1))
        axes.append(ax)
    if title:
        fig.suptitle(title, fontsize=12)
    canvas = fig.canvas
    step = speed / fps
    count = frame_count(t[-1] - t[0], fps, speed)
    try:
        for k in range(count):
            now = t[0] + k * step
            xi, th, wh, zi = (float(np.interp(now, t, v)) for v in (x, theta, wheel, axle))
            c, s = math.cos(th), math.sin(th)
            for poly, (bx, bz, lx, hz) in zip(polygons, boxes):
                corners = np.array([[bx - lx / 2, bz - hz / 2], [bx + lx / 2, bz - hz / 2],
                                    [bx + lx / 2, bz + hz / 2], [bx - lx / 2, bz + hz / 2]])
                # pitch about +y: body x-z to world x-z, the axle at (x, its height)
                world = np.column_stack([xi + corners[:, 0] * c + corners[:, 1] * s,
                                         zi - corners[:, 0] * s + corners[:, 1] * c])
                poly.set_xy(world)
            wheel_patch.center = (xi, zi)
            spoke.set_data([xi, xi + 0.9 * r * math.sin(wh)], [zi, zi + 0.9 * r * math.cos(wh)])
            scene.set_xlim(xi - half, xi + half)
            time_text.set_text(f"t = {now:5.2f} s")
            for cursor in cursors:
                cursor.set_xdata([now, now])
            canvas.draw()
            frame = np.asarray(canvas.buffer_rgba())[:, :, :3]
            yield np.ascontiguousarray(frame)
    finally:
        plt.close(fig)


def _write_gif(path: Path, frames, fps: int) -> None:
    from PIL import Image

    images = [Image.fromarray(f).quantize(colors=128, method=Image.Quantize.MEDIANCUT)
              for f in frames]
    images[0].save(path, format="GIF", save_all=True, append_images=images[1:], duration=round(1000 / fps),
                   loop=0, optimize=False)


def _write_mp4(path: Path, frames, fps: int, width: int, height: int) -> None:
    command = ["ffmpeg", "-loglevel", "error", "-y", "-f", "rawvideo", "-pix_fmt", "rgb24",
               "-s", f"{width}x{height}", "-r", str(fps), "-i", "-", "-c:v", "libx264",
               "-pix_fmt", "yuv420p", "-movflags", "+faststart", "-f", "mp4", str(path)]
    import tempfile

    with tempfile.TemporaryFile() as log:  # ffmpeg's messages, never a full pipe
        proc = subprocess.Popen(command, stdin=subprocess.PIPE, stderr=log)
        done = False
        try:
            for frame in frames:
                proc.stdin.write(frame.tobytes())
            proc.stdin.close()
            done = True
        except BrokenPipeError:
            pass
        finally:
            if not done:  # a failure while drawing: no truncated video that looks whole
                proc.kill()
            code = proc.wait()
        log.seek(0)
        err = log.read().decode(errors="replace")
    if not done or code != 0:
        raise VideoError(f"--video: ffmpeg failed: {err.strip()[:300] or 'no output'}")
