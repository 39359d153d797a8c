"""Outputs are written whole or not at all (edubal_drake.files.atomic_output)."""

from __future__ import annotations

import pytest

from edubal_drake.files import atomic_output


def test_a_finished_write_replaces_the_file_and_leaves_nothing_beside_it(tmp_path):
    target = tmp_path / "log.csv"
    target.write_text("old\n")
    with atomic_output(target, newline="") as f:
        f.write("new\n")
        assert target.read_text() == "old\n"  # not yet
    assert target.read_text() == "new\n"
    assert [p.name for p in tmp_path.iterdir()] == ["log.csv"]


def test_a_failed_write_leaves_the_old_file_and_no_temporary(tmp_path):
    target = tmp_path / "report.json"
    target.write_text("kept\n")
    with pytest.raises(RuntimeError):
        with atomic_output(target) as f:
            f.write("half")
            raise RuntimeError("the simulation failed midway")
    assert target.read_text() == "kept\n"
    assert [p.name for p in tmp_path.iterdir()] == ["report.json"]


def test_a_writer_that_opens_the_file_itself_gets_a_path(tmp_path):
    target = tmp_path / "sub" / "frame.bin"
    with atomic_output(target, None) as tmp:
        assert tmp.parent == target.parent and tmp != target
        tmp.write_bytes(b"\x00\x01")
    assert target.read_bytes() == b"\x00\x01"
