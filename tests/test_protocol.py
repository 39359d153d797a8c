"""Wire protocol: golden vectors, acceptance rules, COBS, and a decoder fuzz test."""

from __future__ import annotations

import hashlib
import hmac
import struct
import zlib

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from edubal_drake.hardware import protocol as P
from edubal_drake.hardware.golden import GOLDEN, GOLDEN_KEY


def key_of(g):
    return GOLDEN_KEY if g.signed else None


@pytest.mark.parametrize("g", GOLDEN, ids=[g.name for g in GOLDEN])
def test_golden_vectors_encode_and_decode(g):
    assert P.encode_frame(g.message, g.robot_id, g.seq, g.timestamp_us, key_of(g)) == g.frame
    frame = P.decode_frame(g.frame, key_of(g))
    assert (frame.robot_id, frame.seq, frame.timestamp_us, frame.signed) == (
        g.robot_id, g.seq, g.timestamp_us, g.signed)
    assert frame.message() == g.message


def test_a_golden_vector_rebuilt_by_hand_from_the_documented_layout():
    """docs/protocol.md's layout with struct, zlib and hmac only (not the encoder)."""
    g = next(v for v in GOLDEN if v.name == "motor_command_signed")
    payload = struct.pack("<ff", 1.5, -2.25)
    header = (b"\xed\xba" + bytes([1, 2, 1]) + struct.pack("<H", 7) + struct.pack("<I", 43)
              + struct.pack("<Q", 1235567) + struct.pack("<H", len(payload)))
    body = header + payload
    body += hmac.new(GOLDEN_KEY, body, hashlib.sha256).digest()[:8]
    assert body + struct.pack("<I", zlib.crc32(body)) == g.frame


def test_every_corruption_of_a_golden_frame_is_rejected():
    """Each single-byte change and each truncation: the decoder refuses it (CRC-32 catches
    every burst of up to 32 bits)."""
    for g in GOLDEN:
        for i in range(len(g.frame)):
            for flip in (0x01, 0x80, 0xFF):
                bad = bytearray(g.frame)
                bad[i] ^= flip
                with pytest.raises(P.ProtocolError):
                    P.decode_frame(bytes(bad), key_of(g))
        for n in range(len(g.frame)):
            with pytest.raises(P.ProtocolError):
                P.decode_frame(g.frame[:n], key_of(g))


def test_signatures():
    g = next(v for v in GOLDEN if v.name == "motor_command")  # unsigned
    with pytest.raises(P.ProtocolError, match="unsigned"):
        P.decode_frame(g.frame, GOLDEN_KEY)
    signed = P.encode_frame(g.message, 7, 1, 0, key=b"another laptop")
    with pytest.raises(P.ProtocolError, match="signature"):
        P.decode_frame(signed, GOLDEN_KEY)
    assert P.decode_frame(signed).signed  # without a key, a signed frame still decodes


def test_receiver_rules_and_counters():
    rx = P.Receiver(robot_id=7, key=GOLDEN_KEY, lock_source=True)

    def frame(seq, robot_id=7, key=GOLDEN_KEY):
        return P.encode_frame(P.MotorCommand((1.0, 1.0)), robot_id, seq, 0, key)

    assert rx.accept(frame(10), "laptop", now_us=0) is not None
    assert rx.accept(frame(10), "laptop", now_us=1) is None          # duplicate
    assert rx.accept(frame(9), "laptop", now_us=2) is None           # reordered, older
    assert rx.accept(frame(11, robot_id=8), "laptop", 3) is None     # foreign robot id
    assert rx.accept(frame(12, key=None), "laptop", 4) is None       # unsigned
    assert rx.accept(frame(13, key=b"x"), "laptop", 5) is None       # wrong key
    assert rx.accept(frame(14), "intruder", 6) is None               # unexpected source
    bad = bytearray(frame(15))
    bad[-1] ^= 1
    assert rx.accept(bytes(bad), "laptop", 7) is None                # bad CRC
    assert rx.accept(frame(16), "laptop", 8) is not None
    assert rx.counters.accepted == 2
    assert rx.counters.dropped == {"stale": 2, "robot_id": 1, "unsigned": 1, "signature": 1,
                                   "source": 1, "crc": 1}
    # sequence numbers wrap; a peer silent for longer than resync_after_us may restart
    rx.last_seq = 0xFFFFFFFF
    assert rx.accept(frame(0), "laptop", 9) is not None
    assert rx.accept(frame(5), "laptop", 10 + rx.resync_after_us) is not None
    assert rx.accept(frame(1), "laptop", 11 + 2 * rx.resync_after_us) is not None


@pytest.mark.parametrize("data", [b"", b"\x00", b"\x00" * 300, bytes(range(256)) * 3,
                                  b"\xff" * 254, b"\xff" * 255, b"\x01" * 253 + b"\x00"])
def test_cobs_round_trip(data):
    enc = P.cobs_encode(data)
    assert 0 not in enc
    assert P.cobs_decode(enc) == data
    assert len(enc) <= len(data) + len(data) // 254 + 1


def test_cobs_rejects_invalid():
    for bad in (b"\x05\x01", b"\x00", b"\x03\x01\x00"):
        with pytest.raises(ValueError):
            P.cobs_decode(bad)


# 100 000 random inputs in three families: arbitrary bytes, mutated valid frames, and
# frames with a recomputed CRC but a wrong signature. The decoder must never raise anything
# but ProtocolError, and must never accept a frame that differs from a valid one.
VALID = [g.frame for g in GOLDEN if g.signed]


@settings(max_examples=40_000, deadline=None, derandomize=True, database=None,
          suppress_health_check=list(HealthCheck))
@given(st.binary(max_size=400))
def test_fuzz_arbitrary_bytes(data):
    try:
        frame = P.decode_frame(data, GOLDEN_KEY)
    except P.ProtocolError:
        return
    assert data in VALID, "accepted a frame nobody signed"
    assert frame.signed


@settings(max_examples=40_000, deadline=None, derandomize=True, database=None,
          suppress_health_check=list(HealthCheck))
@given(st.sampled_from(VALID), st.lists(st.tuples(st.integers(0, 200), st.integers(1, 255)),
                                         min_size=1, max_size=4))
def test_fuzz_mutated_frames(frame, edits):
    data = bytearray(frame)
    for pos, xor in edits:
        data[pos % len(data)] ^= xor
    data = bytes(data)
    if data == frame:
        return
    with pytest.raises(P.ProtocolError):
        P.decode_frame(data, GOLDEN_KEY)


@settings(max_examples=20_000, deadline=None, derandomize=True, database=None,
          suppress_health_check=list(HealthCheck))
@given(st.sampled_from(VALID), st.integers(0, 200), st.integers(1, 255))
def test_fuzz_forged_crc(frame, pos, xor):
    """An attacker who recomputes the CRC still needs the key."""
    body = bytearray(frame[:-4])
    body[pos % len(body)] ^= xor
    forged = bytes(body) + struct.pack("<I", zlib.crc32(bytes(body)))
    with pytest.raises(P.ProtocolError):
        P.decode_frame(forged, GOLDEN_KEY)
