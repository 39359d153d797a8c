"""docs/controllers.md: every command and code block on the page runs, in order, as written."""

from __future__ import annotations

import os
import re
import shlex
import subprocess
import sys

import pytest

from .conftest import REPO

BLOCK = re.compile(r"^```(\w+)([^\n]*)\n(.*?)^```", re.S | re.M)


def _blocks(path):
    return [(m.group(1), m.group(2).strip(), m.group(3)) for m in BLOCK.finditer(path.read_text())]


@pytest.mark.slow
def test_controllers_page_runs(tmp_path):
    (tmp_path / "examples").symlink_to(REPO / "examples")
    ran = 0
    for lang, info, body in _blocks(REPO / "docs" / "controllers.md"):
        if info.startswith("file="):
            (tmp_path / info[len("file="):]).write_text(body)
        elif lang == "python":
            out = subprocess.run([sys.executable, "-c", body], cwd=tmp_path, capture_output=True,
                                 text=True, timeout=600)
            assert out.returncode == 0, out.stderr
            ran += 1
        elif lang == "bash":
            for line in body.strip().splitlines():
                args = shlex.split(line)
                assert args[0] == "edubal"
                out = subprocess.run([sys.executable, "-m", "edubal_drake", *args[1:]], cwd=tmp_path,
                                     capture_output=True, text=True, timeout=900,
                                     env={**os.environ, "MPLBACKEND": "Agg"})
                assert out.returncode == 0, (line, out.stdout[-3000:], out.stderr[-3000:])
                ran += 1
    assert ran >= 6
    assert (tmp_path / "report" / "my-lqi.json").is_file()
    assert (tmp_path / "fig7.png").is_file()


def test_controllers_page_yaml_files_are_valid():
    import yaml

    for lang, info, body in _blocks(REPO / "docs" / "controllers.md"):
        if lang == "yaml":
            assert isinstance(yaml.safe_load(body), dict), info


def test_the_docs_margin_numbers_are_what_the_code_computes():
    """The generated blocks of docs/verification.md (the margin table and the numbers around
    it, the regions of attraction), docs/robustness.md, docs/modeling.md and README.md (the
    reproduction table, the as-run summary) are the output of tools/docs_numbers.py (make docs
    checks them too)."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("docs_numbers", REPO / "tools" /
                                                  "docs_numbers.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    assert module.main(["--check"]) == 0, "stale numbers: run python tools/docs_numbers.py"


def test_protocol_pages_hello_wait_is_the_emulators_budget():
    """docs/protocol.md's wait behind 64 recorded HELLOs a tick: the host's HELLO is one of 65
    first HELLOs, answered with chance cookies_per_tick / 65 at each of its HELLOs (every
    hello_period), so the answered one is geometric: its mean and the shares within 10 and 20."""
    import inspect

    from edubal_drake.hardware.emulator import RobotConfig
    from edubal_drake.hardware.host_link import HostLink

    text = " ".join((REPO / "docs" / "protocol.md").read_text().split())
    found = re.search(r"at 64 a tick, (\d+) in 65, so the host's answered HELLO is on average its "
                      r"([\d.]+)st \(65 / \d+\), ([\d.]+) s after its first at 10 a second; (\d+) % "
                      r"are answered within its first 10 HELLOs \(0.9 s\), (\d+) % within 20", text)
    assert found, "docs/protocol.md lost its HELLO-wait sentence"
    config = RobotConfig()
    period = inspect.signature(HostLink).parameters["hello_period"].default
    p = config.cookies_per_tick / 65
    assert int(found.group(1)) == config.cookies_per_tick
    assert float(found.group(2)) == pytest.approx(1 / p, abs=0.05)
    assert float(found.group(3)) == pytest.approx(period * (1 / p - 1), abs=0.005)
    assert round(1.0 / period) == 10
    assert int(found.group(4)) == round(100 * (1 - (1 - p) ** 10))
    assert int(found.group(5)) == round(100 * (1 - (1 - p) ** 20))
