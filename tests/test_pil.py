"""Processor in the loop: the cross-built firmware in QEMU against the host build, bit for bit.

* The firmware's own sine, cosine and arc tangent (firmware/edubal_math.c) against numpy's
  double-precision functions: within a few float32 units, IEEE-754's special cases.
* The Cortex-M4F image replays the push scenario's recorded inputs for every example
  controller the C firmware runs and writes every tick's state, outputs and motor voltages:
  equal, word for word, to the host's float build (two compilers, two instruction sets, one
  source); the table of docs/firmware.md is what analysis/firmware_cost.py computes.
* The instruction counting: QEMU's mps2-an386 clocks the SysTick at 25 MHz and -icount
  shift=0 runs one instruction a nanosecond, so the calibration must find 40 instructions a
  count (QEMU's documentation, not our code); a tick measured once and 16 times from the same
  state must agree within the coarser resolution.
"""

from __future__ import annotations

import ctypes
import re
import sys
from pathlib import Path

import numpy as np
import pytest

from edubal_drake.hardware import pil
from edubal_drake.params import Params
from edubal_drake.systems.c_firmware import FirmwareBuildError, firmware_library

REPO = Path(__file__).resolve().parents[1]
U32 = 2.0**-24
sys.path.insert(0, str(REPO / "analysis"))
import firmware_cost  # noqa: E402


def _math(op: int, x, y=None) -> np.ndarray:
    lib = firmware_library("float").lib
    doubles = np.ctypeslib.ndpointer(dtype=np.float64, flags="C_CONTIGUOUS")
    lib.edubal_sil_math.argtypes = [ctypes.c_int32, doubles, doubles, doubles, ctypes.c_int32]
    lib.edubal_sil_math.restype = None
    x = np.ascontiguousarray(x, dtype=float)
    y = np.ascontiguousarray(np.zeros_like(x) if y is None else y, dtype=float)
    out = np.empty(len(x))
    lib.edubal_sil_math(op, x, y, out, len(x))
    return out


def test_sine_and_cosine_within_two_float32_units():
    rng = np.random.default_rng(7)
    for low, high, bound in ((-4 * np.pi, 4 * np.pi, 2.0), (-5000.0, 5000.0, 4.0)):
        x = rng.uniform(low, high, 200_000).astype(np.float32).astype(float)
        for op, reference in ((0, np.sin), (1, np.cos)):
            error = np.max(np.abs(_math(op, x) - reference(x)))
            assert error <= bound * U32, f"op {op} on [{low}, {high}]: {error / U32:.2f} u"
    # beyond the range the reduction is exact for: bounded and finite; non-finite: NaN
    assert np.all(np.abs(_math(0, [6e4, -1e30, 3e38])) <= 1.0)
    assert np.all(np.isnan(_math(0, [np.inf, -np.inf, np.nan])))
    assert np.all(np.isnan(_math(1, [np.inf, np.nan])))


def test_arc_tangent_within_three_float32_units_and_ieee_special_cases():
    rng = np.random.default_rng(8)
    y = (rng.normal(size=200_000) * np.exp(rng.uniform(-30, 30, 200_000))).astype(np.float32)
    x = (rng.normal(size=200_000) * np.exp(rng.uniform(-30, 30, 200_000))).astype(np.float32)
    got = _math(2, y.astype(float), x.astype(float))
    reference = np.arctan2(y.astype(float), x.astype(float))
    assert np.max(np.abs(got - reference)) <= 3 * 4 * U32  # |atan2| < 4: 3 units of 2^-22
    special = [0.0, -0.0, np.inf, -np.inf, 1.0, -1.0, 1e-40, -3e38]
    for a in special:
        for b in special:
            got = _math(2, [a], [b])[0]
            expected = np.float32(np.arctan2(a, b))
            assert got == expected and np.signbit(got) == np.signbit(expected), (a, b, got)
    assert np.isnan(_math(2, [np.nan, 1.0], [1.0, np.nan])).all()


@pytest.fixture(scope="module")
def cost_table():
    return firmware_cost.measure(REPO / "examples" / "controllers")


def test_every_exportable_controller_is_bit_exact_in_qemu(cost_table):
    rows = cost_table["controllers"]
    assert set(rows) == {*firmware_cost.exportable_controllers(REPO / "examples" / "controllers"),
                         firmware_cost.CAPACITY}
    assert rows[firmware_cost.CAPACITY]["law_states"] == 16  # the firmware's capacity
    assert len(rows) >= 8
    for name, row in rows.items():
        assert row["ticks"] > 5000, name
        assert row["differences"] == [], f"{name}: " + "; ".join(row["differences"])


def test_the_firmware_with_its_signed_link_is_bit_exact_in_qemu(cost_table):
    """A host served by the emulated robot (its link in the C firmware), replayed: the state,
    the outputs and every serial byte written are the host build's on every tick."""
    link = cost_table["link"]
    assert link["ticks"] > 900 and link["differences"] == [], link["differences"]
    # STATE asked for every tick is more than 921600 baud carries (about 92 bytes a ms): the
    # robot fills the line and never writes more than it and its transmit ring take
    from edubal_drake.hardware.c_link import TRANSMIT_RING

    line = 921600 / 10 / 1000 * link["ticks"]
    assert 0.9 * line < link["serial_bytes_written"] <= line + TRANSMIT_RING
    # the handshake ticks (the session key, the WELCOME) cost more than a telemetry tick
    assert link["worst"] > 2 * link["median"] > 0


def test_instructions_are_counted_as_qemu_documents(cost_table):
    assert cost_table["instructions_per_systick_count"] == pytest.approx(40.0, rel=2e-4)
    for name, row in cost_table["controllers"].items():
        # a controller tick does more than a PI-only tick: the law, the inputs, the delay
        assert row["controller_tick_mean"] > row["other_tick_mean"], name
        assert row["fits"], name


def test_one_run_and_sixteen_runs_of_a_tick_count_the_same():
    recording = pil.record("paper-fig7", Params(), duration=0.2)
    once = pil.tick_costs(pil.run_qemu(recording, repeats=1), recording.control_every)
    sixteen = pil.tick_costs(pil.run_qemu(recording, repeats=16), recording.control_every)
    difference = np.abs(once.per_tick - sixteen.per_tick)
    # each estimate is two SysTick differences (the tick's, the copies'), each off by up to
    # one count: 2 counts / repeats at most, in instructions
    assert np.max(difference) <= 2 * (once.resolution + sixteen.resolution) + 1.0
    assert np.median(difference) <= once.resolution


def test_a_different_state_is_seen_in_the_comparison():
    """compare() is not vacuous: one flipped bit of one tick is reported with its name."""
    recording = pil.record("paper-fig7", Params(), duration=0.05)
    host = pil.run_host(recording)
    other = pil.PilRun(host.words.copy(), where="copy")
    other.words[20, pil.STATE_WORDS.index("pi.z[1]")] ^= 1
    lines = pil.compare(host, other)
    assert len(lines) == 1 and re.match(r"tick 20: pi\.z\[1\] ", lines[0])


def test_the_cost_table_in_the_docs_is_what_the_study_computes(cost_table):
    docs = (REPO / "docs" / "firmware.md").read_text()
    table = re.search(r"<!-- cost-table -->\n(.*?)<!-- /cost-table -->", docs, re.S)
    assert table, "docs/firmware.md lost its cost-table markers"
    # The same text; the numbers as measured, to the counting's resolution: QEMU's SysTick
    # phase at a tick's start varies by up to a count between runs (40 instructions), so an
    # instruction figure over R repeats may move by 2 x 40 / R, a share of the 90000 cycles
    # by that over 900.
    number = re.compile(r"\d+(?:\.\d+)?")
    documented, measured = table.group(1), firmware_cost.markdown(cost_table)
    assert number.sub("#", documented) == number.sub("#", measured)
    step = 2 * 40 / min(firmware_cost.REPEATS, firmware_cost.LINK_REPEATS)
    for doc, now in zip(number.findall(documented), number.findall(measured)):
        a, b = float(doc), float(now)
        tolerance = step / 900 + 0.01 if "." in doc else step + 0.5
        assert abs(a - b) <= tolerance, f"docs {doc}, measured {now}"


def test_missing_cross_tools_are_one_line_naming_what_to_install(monkeypatch, tmp_path):
    monkeypatch.setenv("PATH", str(tmp_path))
    monkeypatch.setenv("EDUBAL_CACHE", str(tmp_path / "cache"))
    with pytest.raises(FirmwareBuildError) as error:
        pil.pil_image()
    message = str(error.value)
    assert "\n" not in message
    assert "apt-get install gcc-arm-none-eabi" in message and "qemu-system-arm" in message
