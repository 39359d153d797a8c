"""Wire protocol: golden vectors, acceptance rules, COBS, and a decoder fuzz test."""

from __future__ import annotations

import hashlib
import hmac
import struct
import zlib
from collections import deque

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from edubal_drake.hardware import protocol as P
from edubal_drake.hardware.golden import (
    GOLDEN,
    GOLDEN_HOST_NONCE,
    GOLDEN_KEY,
    GOLDEN_ROBOT_NONCE,
    GOLDEN_SESSION,
    GOLDEN_SESSION_KEY,
)


def key_of(g):
    return g.key_bytes


@pytest.mark.parametrize("g", GOLDEN, ids=[g.name for g in GOLDEN])
def test_golden_vectors_encode_and_decode(g):
    assert P.encode_frame(g.message, g.robot_id, g.session, g.seq, g.timestamp_us,
                          key_of(g)) == g.frame
    frame = P.decode_frame(g.frame, key_of(g))
    assert (frame.robot_id, frame.session, frame.seq, frame.timestamp_us, frame.signed) == (
        g.robot_id, g.session, g.seq, g.timestamp_us, g.signed)
    assert frame.message() == g.message


def test_golden_vectors_rebuilt_by_hand_from_the_documented_layout():
    """docs/protocol.md's layout and session-key rule with struct, zlib and hmac only."""
    sk = hmac.new(GOLDEN_KEY, b"edubal-v2 session" + GOLDEN_HOST_NONCE + GOLDEN_ROBOT_NONCE
                  + struct.pack("<I", GOLDEN_SESSION), hashlib.sha256).digest()
    assert sk == GOLDEN_SESSION_KEY

    def frame(msg_type, session, seq, stamp, payload, key):
        body = (b"\xed\xba" + bytes([3, msg_type, 1]) + struct.pack("<H", 7)
                + struct.pack("<I", session) + struct.pack("<I", seq) + struct.pack("<Q", stamp)
                + struct.pack("<H", len(payload)) + payload)
        body += hmac.new(key, body, hashlib.sha256).digest()[:8]
        return body + struct.pack("<I", zlib.crc32(body))

    by_name = {g.name: g for g in GOLDEN}
    assert frame(2, GOLDEN_SESSION, 43, 1235567, struct.pack("<ff", 1.5, -2.25), sk) == \
        by_name["motor_command_signed"].frame
    no_cookie, cookie = bytes(16), bytes(range(0xC0, 0xD0))
    assert frame(9, 0, 0, 1234000, GOLDEN_HOST_NONCE + no_cookie, GOLDEN_KEY) == \
        by_name["hello"].frame
    assert frame(12, 0, 0, 1400, GOLDEN_HOST_NONCE + cookie, GOLDEN_KEY) == by_name["cookie"].frame
    assert frame(9, 0, 0, 1235000, GOLDEN_HOST_NONCE + cookie, GOLDEN_KEY) == \
        by_name["hello_cookie"].frame
    assert frame(10, GOLDEN_SESSION, 0, 1500, GOLDEN_HOST_NONCE + GOLDEN_ROBOT_NONCE + b"\x01",
                 GOLDEN_KEY) == by_name["welcome"].frame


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
    signed = P.encode_frame(g.message, 7, 1, 1, 0, key=b"another laptop")
    with pytest.raises(P.ProtocolError, match="signature"):
        P.decode_frame(signed, GOLDEN_KEY)
    assert P.decode_frame(signed).signed  # without a key, a signed frame still decodes
    # a frame of the session signed with the long-term key is not a session frame
    session_frame = next(v for v in GOLDEN if v.name == "arm")
    with pytest.raises(P.ProtocolError, match="signature"):
        P.decode_frame(session_frame.frame, GOLDEN_KEY)


@settings(max_examples=300, deadline=None, derandomize=True, database=None)
@given(st.lists(st.integers(1, 400), max_size=300))
def test_replay_window_against_a_set_model(seqs):
    """Accept each number once, unless it is 64 or more below the highest accepted so far: the
    window's bitmap against a set of everything accepted."""
    window, seen, highest = P.ReplayWindow(64), set(), 0
    for seq in seqs:
        expected = seq not in seen and seq > highest - 64
        got = window.check(seq) is None
        assert got == expected, (seq, highest)
        if got:
            window.accept(seq)
            seen.add(seq)
            highest = max(highest, seq)


class Wire:
    """Two endpoints and a recorder: every frame either way is kept (an eavesdropper)."""

    def __init__(self, key=GOLDEN_KEY, robot_id=7):
        self.key, self.robot_id = key, robot_id
        self.robot = P.RobotEndpoint(robot_id, key, P.LOOP_ROBOT)
        self.host = P.HostEndpoint(robot_id, key, robot_address="robot")
        self.recorded: list[bytes] = []
        self.now = 0

    def to_robot(self, data, source="laptop"):
        self.recorded.append(data)
        self.now += 1000
        return self.robot.accept(data, source, self.now)

    def to_host(self, data):
        self.now += 1000
        return self.host.accept(data, "robot", self.now)

    def handshake(self, host=None, source="laptop"):
        """HELLO, the robot's COOKIE, the second HELLO: the robot's WELCOME (not yet taken)."""
        host = host or self.host
        assert self.to_robot(host.hello(self.now), source) is None
        cookie, dest = self.robot.outbox.pop()
        assert dest == source and P.decode_frame(cookie).type == P.MsgType.COOKIE
        assert host.accept(cookie, "robot", self.now) is None
        (second,) = host.outbox
        host.outbox.clear()
        assert self.to_robot(second, source) is None
        welcome, dest = self.robot.outbox.pop()
        assert dest == source and P.decode_frame(welcome).type == P.MsgType.WELCOME
        return welcome

    def connect(self, host=None, source="laptop"):
        host = host or self.host
        welcome = self.handshake(host, source)
        assert host.accept(welcome, "robot", self.now).type == P.MsgType.WELCOME
        first = self.to_robot(host.frame(P.Heartbeat(1), self.now), source)
        assert first is not None and self.robot.session.id == host.session.id
        return host


def test_handshake_then_every_replay_is_rejected():
    w = Wire()
    w.connect()
    arm = w.host.frame(P.Arm(1), 0)
    assert w.to_robot(arm).message() == P.Arm(1)
    assert w.to_robot(arm) is None  # the same frame again
    assert w.robot.counters.dropped == {"duplicate": 1}
    # a reordered frame inside the window is accepted once
    late, newer = w.host.frame(P.Setpoint(0, 0, 0.1, 0), 0), w.host.frame(P.Arm(0), 0)
    assert w.to_robot(newer) is not None and w.to_robot(late) is not None
    assert w.to_robot(late) is None
    # after any pause: no resynchronization, old frames stay old
    w.now += 3600 * 10**6
    for data in w.recorded[1:]:
        assert w.to_robot(data) is None
    assert w.robot.counters.accepted == 5  # the second HELLO, the first frame, ARM, 2 more


def test_replay_after_a_robot_restart_and_a_replayed_hello():
    w = Wire()
    w.connect()
    w.to_robot(w.host.frame(P.Arm(1), 0))
    w.to_robot(w.host.frame(P.MotorCommand((3.0, 3.0)), 0))
    recorded = list(w.recorded)
    # the robot restarts: a new endpoint with fresh nonces and a new cookie secret; the
    # attacker replays everything, from its own address and from the host's
    for source in ("attacker", "laptop"):
        w.robot = P.RobotEndpoint(7, GOLDEN_KEY, P.LOOP_ROBOT)
        for data in recorded:
            assert w.robot.accept(data, source, w.now) is None
        assert w.robot.session is None and w.robot._pending == deque()  # nothing offered
        # the first HELLO gets a COOKIE (stateless: nothing remembered), the second's cookie
        # is the old robot's
        assert [(P.decode_frame(f).type, d) for f, d in w.robot.outbox] == \
            [(P.MsgType.COOKIE, source)]
        assert w.robot.counters.dropped == {"cookie": 1, "session": len(recorded) - 2}
    # the real host reconnects and gets the session; the replayed HELLOs again: no WELCOME
    w.robot.outbox.clear()
    host = w.connect(P.HostEndpoint(7, GOLDEN_KEY, robot_address="robot"))
    recorded_now = w.recorded[-2]  # the new second HELLO, replayed at once from its address
    for data in (*recorded[:2], recorded_now):
        assert w.robot.accept(data, "laptop", w.now) is None
    assert all(P.decode_frame(f).type == P.MsgType.COOKIE for f, _ in w.robot.outbox)
    assert w.robot.counters.dropped["replay"] == 1 and w.robot.counters.dropped["cookie"] == 2
    assert w.robot.peer == "laptop" and w.robot.session.id == host.session.id
    # two seconds on the replayed second HELLO is still refused (its nonce is remembered)
    assert w.robot.accept(recorded_now, "laptop", w.now + 2_200_000) is None
    assert w.robot.counters.dropped["replay"] == 2
    # and a cookie expires: a second HELLO 2.2 s after its COOKIE (never seen) is refused
    late = P.HostEndpoint(7, GOLDEN_KEY, robot_address="robot")
    t0 = w.now + 3_000_000
    w.robot.accept(late.hello(t0), "laptop 3", t0)
    late.accept(w.robot.outbox.pop()[0], "robot", t0)
    assert w.robot.accept(late.outbox.pop(), "laptop 3", t0 + 2_200_000) is None
    assert w.robot.counters.dropped["cookie"] == 3


def test_first_hellos_are_told_by_their_bytes_alone():
    """What the emulator budgets (``RobotEndpoint.is_first_hello``): a host's first HELLO to
    this robot, signed (or a forgery: the layout needs no key), and not its second HELLO (the
    robot's cookie in it), a frame of a session, a truncated HELLO, zeros of a HELLO's
    length, a HELLO to another robot or of another version."""
    w = Wire()
    robot = w.robot
    first = P.HostEndpoint(7, GOLDEN_KEY).hello(0)
    assert robot.is_first_hello(first)
    assert robot.is_first_hello(P.HostEndpoint(7, b"not the key but 16+ bytes").hello(0))
    assert not robot.is_first_hello(P.HostEndpoint(8, GOLDEN_KEY).hello(0))  # another robot
    assert not robot.is_first_hello(first[:P.HEADER_BYTES + P.NONCE_BYTES + 4])
    assert not robot.is_first_hello(bytes(len(first)))
    assert not robot.is_first_hello(first[:2] + bytes([P.VERSION - 1]) + first[3:])
    w.connect()
    seconds = [f for f in w.recorded if P.decode_frame(f).type == P.MsgType.HELLO
               and P.decode_frame(f).message().cookie != bytes(P.COOKIE_BYTES)]
    assert seconds and not any(robot.is_first_hello(f) for f in seconds)
    session = [f for f in w.recorded if P.decode_frame(f).session != 0]
    assert session and not any(robot.is_first_hello(f) for f in session)


def test_recorded_hellos_from_any_address_use_no_budget_and_no_memory():
    """Issue 22.1 with forged source addresses (session 11's review): recorded HELLOs sent
    from the host's own address used up its cookie answers, from many addresses the robot's
    total; a real host then got no COOKIE. Now there is no budget for COOKIEs: every recorded
    first HELLO is answered (to the address it claims) for two HMACs and nothing kept, a
    recorded second HELLO costs comparisons, the session budget and the nonce memory stay the
    key holders', and a host at the attacked address connects at once."""
    w = Wire()
    earlier = P.HostEndpoint(7, GOLDEN_KEY, robot_address="robot")
    before = [earlier.hello(0) for _ in range(300)]  # sent while the robot was off
    w.connect()
    recorded = before + list(w.recorded)
    seen, credit = list(w.robot._seen_nonces), w.robot._offers.credit
    calls = {"hmac": 0}
    tag = P._Mac.tag

    def counting_tag(self, data):
        calls["hmac"] += 1
        return tag(self, data)

    P._Mac.tag = counting_tag
    try:
        for i in range(20_000):  # one second at 20k/s: the host's address, then 1000 others
            source = "laptop" if i < 10_000 else f"spoofed {i % 1000}"
            w.robot.accept(recorded[i % len(recorded)], source, w.now + 50 * i)
    finally:
        P._Mac.tag = tag
    first_hellos = {*before, recorded[len(before)]}  # (the host's own first HELLO too)
    firsts = sum(recorded[i % len(recorded)] in first_hellos for i in range(20_000))
    assert w.robot.cookies_sent == 1 + firsts  # each answered, none refused for a budget
    assert calls["hmac"] <= 2 * firsts + 2  # and the epoch's cookie, once
    assert list(w.robot._seen_nonces) == seen and w.robot._pending == deque()
    assert w.robot._offers.credit == credit and "rate" not in w.robot.counters.dropped
    w.robot.outbox.clear()
    w.now += 50 * 20_000
    host = w.connect(P.HostEndpoint(7, GOLDEN_KEY, robot_address="robot"))
    assert w.robot.session.id == host.session.id


def test_a_cookie_that_reached_the_host_another_way_still_opens_the_session():
    """Session 11's review: an attacker who copies the host's HELLO from its own address first
    gets the COOKIE; forwarded to the host, whose own copy was then refused, the host's second
    HELLO named the attacker's address and was refused (``cookie``). On a signed link the
    cookie is bound to the nonce, not the address: it opens the session; on an unsigned link
    (the address is all there is) it does not."""
    for key in (GOLDEN_KEY, None):
        w = Wire(key=key)
        hello = w.host.hello(w.now)
        assert w.robot.accept(hello, "attacker", w.now) is None
        assert w.robot.accept(hello, "laptop", w.now + 10) is None  # the original, late
        assert len(w.robot.outbox) == 2  # both answered
        cookie, dest = w.robot.outbox[0]
        w.robot.outbox.clear()
        assert dest == "attacker"
        w.host.accept(cookie, "robot", w.now + 20)  # forwarded to the host
        (second,) = w.host.outbox
        assert w.robot.accept(second, "laptop", w.now + 30) is None
        if key is not None:
            (welcome, dest), = w.robot.outbox
            assert dest == "laptop" and w.host.accept(welcome, "robot", w.now).type == \
                P.MsgType.WELCOME
        else:
            assert w.robot.outbox == [] and w.robot.counters.dropped["cookie"] == 1


def test_a_new_host_with_the_key_takes_the_session_over_and_nobody_else_can():
    w = Wire()
    w.connect()
    old = w.host
    # a second laptop with the key (the first crashed): the session moves to its address
    new = w.connect(P.HostEndpoint(7, GOLDEN_KEY, robot_address="robot"), source="laptop 2")
    assert w.robot.peer == "laptop 2" and w.robot.sessions_confirmed == 2 and w.robot.switched
    # the new session's sequence numbers start again at 1 (the robot's link must forget the
    # old session's, emulator.RobotLink._new_session)
    assert w.to_robot(new.frame(P.Setpoint(0, 0, 0.2, 0), 0), "laptop 2").seq == 2
    assert w.to_robot(old.frame(P.Arm(1), 0)) is None  # the old session is over
    # without the key: its HELLO is refused, and forged session frames fail the signature
    intruder = P.HostEndpoint(7, b"guessed-but-wrong-key", robot_address="robot")
    assert w.to_robot(intruder.hello(0), "intruder") is None
    assert w.robot.outbox == []
    forged = P.encode_frame(P.Arm(1), 7, new.session.id, 10**6, 0, b"guessed")
    assert w.to_robot(forged, "intruder") is None
    assert w.robot.counters.dropped["signature"] == 2
    assert w.robot.peer == "laptop 2"


def test_welcome_must_answer_a_recent_hello_and_opens_one_session():
    """A WELCOME to one of the host's last three HELLOs opens the session (a slow link may
    answer an earlier one); older ones, a second WELCOME and a replayed one are refused."""
    w = Wire()
    welcomes = []
    for _ in range(4):  # a HELLO every 100 ms, as HostLink repeats them
        w.now += 100_000
        welcomes.append(w.handshake())
    assert w.to_host(welcomes[0]) is None  # four HELLOs ago
    assert w.host.counters.dropped == {"handshake": 1}
    assert w.to_host(welcomes[1]) is not None and w.host.sessions_opened == 1
    for late in welcomes[1:]:  # a replay, and the answers to the other recent HELLOs
        assert w.to_host(late) is None
    assert w.host.sessions_opened == 1 and w.host.counters.dropped == {"handshake": 4}


def test_the_handshake_budget_and_unsigned_links():
    """Second HELLOs with valid cookies and fresh nonces: 5 sessions offered at once, then 20
    a second; every first HELLO with a valid tag gets its COOKIE. Forged HELLOs (no key) are
    refused by their tag and leave the budget to the real host. Without a key the offer can
    only be taken from the address that said HELLO."""
    w = Wire()
    stranger = P.HostEndpoint(7, b"guessed-but-wrong-key", robot_address="robot")
    for _ in range(500):
        w.robot.accept(stranger.hello(0), "stranger", w.now)
    assert w.robot.counters.dropped == {"signature": 500} and w.robot.outbox == []
    # 60 key holders at 60 addresses within 60 ms, each HELLO answered with a COOKIE, then
    # each second HELLO within another 60 ms
    hosts = [P.HostEndpoint(7, GOLDEN_KEY, robot_address="robot") for _ in range(60)]
    cookies = []
    for i, host in enumerate(hosts):
        w.robot.accept(host.hello(0), f"laptop {i}", 1000 * i)
        cookies.append(w.robot.outbox.pop()[0] if w.robot.outbox else None)
    # every one answered: cookie answers have no budget (nothing a recording could use up)
    assert all(c is not None for c in cookies) and "rate" not in w.robot.counters.dropped
    offered, refused = 0, []
    for i, (host, cookie) in enumerate(zip(hosts, cookies)):
        if cookie is not None:
            host.accept(cookie, "robot", 0)
            second = host.outbox.pop()
            w.robot.accept(second, f"laptop {i}", 60_000 + 1000 * i)
            answered = bool(w.robot.outbox and w.robot.outbox.pop())
            offered += answered
            refused += [] if answered else [second]
    assert offered == 5 + 1  # the burst, and one more 50 ms later
    # a refused second HELLO sent again later (by anyone): its nonce was remembered with its
    # tag, so it is a replay, not an offer that could push out a real host's
    replays = w.robot.counters.dropped.get("replay", 0)
    assert w.robot.accept(refused[0], "attacker", 200_000) is None and w.robot.outbox == []
    assert w.robot.counters.dropped["replay"] == replays + 1
    # no key: the source address is the only lock, also for taking an offer
    u = Wire(key=None)
    welcome = u.handshake()
    u.host.accept(welcome, "robot", 0)
    assert u.to_robot(u.host.frame(P.Arm(1), 0), "elsewhere") is None
    assert u.robot.session is None and u.robot.counters.dropped == {"source": 1}
    assert u.to_robot(u.host.frame(P.Arm(1), 0), "laptop") is not None and u.robot.switched
    assert u.to_robot(u.host.frame(P.Arm(1), 0), "elsewhere") is None


def test_cheap_rejection_comes_first():
    """Well-formed frames for another robot, of an unknown session (a restart's leftovers, a
    replay) and random bytes are all refused without a CRC or an HMAC."""
    import random

    w = Wire()
    w.connect()
    calls = {"crc": 0, "hmac": 0}
    crc32, tag = P.zlib.crc32, P._Mac.tag

    def counting_crc(data, *args):
        calls["crc"] += 1
        return crc32(data, *args)

    def counting_tag(self, data):
        calls["hmac"] += 1
        return tag(self, data)

    s = w.host.session
    other_robot = P.encode_frame(P.Arm(1), 8, s.id, 10**6, 0, s.mac)
    other_session = P.encode_frame(P.Arm(1), 7, s.id ^ 1, 10**6, 0, s.mac)
    rng = random.Random(1)
    P.zlib.crc32, P._Mac.tag = counting_crc, counting_tag
    try:
        for _ in range(1000):
            w.to_robot(other_robot)
            w.to_robot(other_session)
            w.to_robot(rng.randbytes(rng.randint(0, 120)))
    finally:
        P.zlib.crc32, P._Mac.tag = crc32, tag
    assert calls == {"crc": 0, "hmac": 0}
    assert w.robot.counters.dropped["robot_id"] == 1000
    assert w.robot.counters.dropped["session"] == 1000
    assert w.robot.counters.accepted == 2  # the second HELLO and the first frame


def test_an_empty_key_is_an_error_not_an_unsigned_link():
    for endpoint in (P.HostEndpoint, P.RobotEndpoint):
        with pytest.raises(ValueError, match="empty"):
            endpoint(7, b"")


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
VALID = [g.frame for g in GOLDEN if g.key == "long"]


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


def test_the_docs_list_the_golden_vectors():
    """docs/protocol.md's vectors are golden.py's, byte for byte (regenerated by
    ``python -m edubal_drake.hardware.golden docs/protocol.md``)."""
    import re
    from pathlib import Path

    from edubal_drake.hardware import golden

    docs = (Path(__file__).parents[1] / "docs" / "protocol.md").read_text()
    block = re.search(r"<!-- golden-vectors -->\n(.*?)<!-- /golden-vectors -->", docs, re.S)
    assert block, "docs/protocol.md lost its golden-vectors markers"
    assert block.group(1).strip() == golden.markdown().strip()
    for g in GOLDEN:  # and every listed frame decodes to its vector
        listed = re.search(rf"\*\*{g.name}\*\*:.*?```\n(.*?)```", block.group(1), re.S)
        assert bytes.fromhex(listed.group(1).replace("\n", "")) == g.frame
