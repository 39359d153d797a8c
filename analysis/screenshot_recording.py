"""Open a Meshcat recording in headless Chromium, screenshot it, and check that the robot shows.

Records a short ``paper-fig7`` run to ``OUT/recording.html``, renders it with
Debian's ``chromium`` (software WebGL) to ``OUT/recording.png`` and counts
the pixels of the robot's battery-cage orange and circuit-board green (from
``urdf/edubal.urdf``). Exit 0 when both are visible, 1 when not, 2 when
Chromium is missing (``apt-get install chromium``; ``make screenshot`` does it).

Usage::

    python analysis/screenshot_recording.py [--out DIR]
"""

from __future__ import annotations

import argparse
import os
import shutil
import signal
import subprocess
import sys
import tempfile
from pathlib import Path

CHROMIUM_FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                  "--disable-background-networking", "--disable-component-update", "--disable-sync",
                  "--enable-unsafe-swiftshader", "--use-angle=swiftshader", "--hide-scrollbars"]


def screenshot(html: Path, png: Path, size=(1000, 700), wait_ms: int = 8000) -> None:
    """Render ``html`` with headless Chromium into ``png``."""
    browser = shutil.which("chromium") or shutil.which("chromium-browser")
    if browser is None:
        raise FileNotFoundError("chromium")
    # Headless Chromium occasionally hangs (seen twice in CI, three 60 s attempts in a row once;
    # a render takes about 10 s): give each attempt 45 s, kill its whole process group, and
    # try again with a fresh profile, up to five times.
    attempts = 5
    for attempt in range(attempts):
        with tempfile.TemporaryDirectory() as profile:
            proc = subprocess.Popen([browser, *CHROMIUM_FLAGS, f"--user-data-dir={profile}",
                                     f"--window-size={size[0]},{size[1]}",
                                     f"--virtual-time-budget={wait_ms}", f"--screenshot={png}",
                                     html.resolve().as_uri()],
                                    stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                    start_new_session=True)
            try:
                if proc.wait(timeout=45) == 0:
                    return
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()
    raise RuntimeError(f"chromium did not render the recording in {attempts} attempts")


def robot_pixels(png: Path) -> dict[str, int]:
    """Pixels of the robot's distinctive colours (shaded by the scene lights)."""
    import matplotlib.image

    rgb = (matplotlib.image.imread(png)[..., :3] * 255).astype(int)
    r, g, b = rgb[..., 0], rgb[..., 1], rgb[..., 2]
    orange = (r > 150) & (g > 50) & (g < 0.75 * r) & (b < 0.45 * r)
    green = (g > 40) & (g > 1.6 * r) & (g > 1.3 * b)
    return {"orange": int(orange.sum()), "green": int(green.sum())}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="out", metavar="DIR")
    args = parser.parse_args(argv)
    out = Path(args.out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        print(f"screenshot_recording: error: cannot create {out} ({err.strerror}); choose a "
              "writable --out", file=sys.stderr)
        return 2
    if shutil.which("chromium") is None and shutil.which("chromium-browser") is None:
        print("screenshot_recording: error: chromium not found; install it with "
              "'apt-get install chromium' (make screenshot does)", file=sys.stderr)
        return 2

    from edubal_drake.scenarios import run_scenario
    from edubal_drake.viz.recording import make_meshcat, save_html

    meshcat = make_meshcat()
    run_scenario("paper-fig7", duration=1.0, meshcat=meshcat)
    html = save_html(meshcat, out / "recording.html")
    png = out / "recording.png"
    try:
        screenshot(html, png)
    except RuntimeError as err:
        print(f"screenshot_recording: error: {err}", file=sys.stderr)
        return 1
    counts = robot_pixels(png)
    ok = counts["orange"] > 300 and counts["green"] > 100
    print(f"wrote {png}: robot pixels {counts} -> {'robot visible' if ok else 'ROBOT NOT VISIBLE'}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
