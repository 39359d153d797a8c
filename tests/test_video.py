"""Trajectory videos: rendered from a short run, decoded and checked (frames, size, content)."""

from __future__ import annotations

import json
import shutil
import subprocess

import numpy as np
import pytest

from edubal_drake.params import Params

from .conftest import run_cli


@pytest.fixture(scope="module")
def short_run():
    from edubal_drake.scenarios import run_scenario

    return run_scenario("push", Params(), None, 1.2)


def test_gif_has_one_frame_per_step_and_shows_the_robot_where_it_is(short_run, tmp_path):
    from PIL import Image

    from edubal_drake.viz.video import render_video

    run = short_run
    path = render_video(run.result, run.params, tmp_path / "push.gif", ("theta", "x"), fps=10,
                        width_px=480, height_px=270)
    t = run.result.time
    expected = int(np.floor((t[-1] - t[0]) / 0.1 + 1e-9)) + 1
    with Image.open(path) as gif:
        assert gif.size == (480, 270)
        assert gif.n_frames == expected
        assert gif.info["duration"] == 100
        gif.seek(0)
        first = np.asarray(gif.convert("RGB")).astype(int)
        gif.seek(gif.n_frames - 1)
        last = np.asarray(gif.convert("RGB")).astype(int)
    # the wheel (near black) and the body (blue) are drawn in the left half of the frame
    left = first[:, : first.shape[1] // 2]
    assert np.sum(np.all(left < 60, axis=2)) > 200
    blue = (left[:, :, 2] > left[:, :, 0] + 40)
    assert np.sum(blue) > 200
    assert np.any(first != last)  # the push moves the robot and the cursor


@pytest.mark.skipif(shutil.which("ffmpeg") is None, reason="ffmpeg not installed (make ffmpeg)")
def test_mp4_decodes_with_the_frames_and_size_asked_for(short_run, tmp_path):
    from edubal_drake.viz.video import render_video

    run = short_run
    path = render_video(run.result, run.params, tmp_path / "push.mp4", ("theta",), fps=20,
                        width_px=640, height_px=360)
    probe = subprocess.run(["ffprobe", "-v", "error", "-count_frames", "-select_streams", "v:0",
                            "-show_entries", "stream=width,height,nb_read_frames,codec_name,"
                            "pix_fmt", "-of", "json", str(path)],
                           capture_output=True, text=True, check=True)
    stream = json.loads(probe.stdout)["streams"][0]
    t = run.result.time
    expected = int(np.floor((t[-1] - t[0]) / 0.05 + 1e-9)) + 1
    assert (stream["width"], stream["height"]) == (640, 360)
    assert int(stream["nb_read_frames"]) == expected
    assert stream["codec_name"] == "h264" and stream["pix_fmt"] == "yuv420p"


def test_the_side_view_is_the_urdf_body_to_scale():
    """The drawn boxes are the URDF's body visuals: the tallest reaches the top plate."""
    import xml.etree.ElementTree as ET

    from edubal_drake.plant import urdf_path
    from edubal_drake.viz.video import body_outline

    boxes = body_outline()
    root = ET.parse(str(urdf_path())).getroot()
    body = next(link for link in root.iter("link") if link.get("name") == "body")
    assert len(boxes) == len([v for v in body.iter("visual") if v.find("geometry/box") is not None])
    top = max(z + h / 2 for _, z, _, h in boxes)
    assert 0.15 < top < 0.25  # the body of EduBal is about 20 cm tall above the axle


@pytest.mark.parametrize("args, word", [
    (("--video", "out.avi"), "--video"),
    (("--video", "out.gif", "--video-signals", "tilt_deg"), "--video-signals"),
    (("--video", "out.gif", "--video-fps", "0"), "--video-fps"),
    (("--video", "out.gif", "--video-speed", "nan"), "--video-speed"),
])
def test_bad_video_options_exit_2_before_simulating(tmp_path, args, word):
    result = run_cli("simulate", "--scenario", "push", *args, cwd=tmp_path)
    assert result.returncode == 2, result.stderr
    assert word in result.stderr and "Traceback" not in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1
    assert "scenario push" not in result.stdout  # nothing ran


def test_too_many_frames_for_a_gif_is_refused_before_simulating(tmp_path):
    result = run_cli("simulate", "--scenario", "push", "--duration", "3000", "--video",
                     str(tmp_path / "long.gif"), cwd=tmp_path)
    assert result.returncode == 2 and "frames" in result.stderr and "--video-speed" in result.stderr
    assert not (tmp_path / "long.gif").exists()


def test_recording_as_a_zip_holds_the_meshcat_page(tmp_path):
    import zipfile

    result = run_cli("simulate", "--scenario", "push", "--duration", "0.3", "--html",
                     str(tmp_path / "rec.zip"), cwd=tmp_path)
    assert result.returncode in (0, 1), result.stderr
    with zipfile.ZipFile(tmp_path / "rec.zip") as z:
        names = z.namelist()
        assert "meshcat.html" in names
        assert b"meshcat" in z.read("meshcat.html").lower()
