"""The header-only C codec, compiled with the system C compiler, against the golden vectors.

Also the standard check values of its primitives (CRC-32 "123456789", FIPS 180-2 SHA-256,
RFC 4231 HMAC) and COBS against the Python reference.
"""

from __future__ import annotations

import os
import random
import shutil
import subprocess
from pathlib import Path

import pytest

from edubal_drake.hardware import protocol as P
from edubal_drake.hardware.golden import (
    GOLDEN,
    GOLDEN_HOST_NONCE,
    GOLDEN_KEY,
    GOLDEN_ROBOT_NONCE,
    GOLDEN_SESSION,
    GOLDEN_SESSION_KEY,
)

HEADER = Path(__file__).resolve().parents[1] / "firmware" / "edubal_protocol.h"
CC = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")


def c_bytes(data: bytes) -> str:
    return "{" + ", ".join(f"0x{b:02x}" for b in data) + (", 0" if not data else "") + "}"


def generated_vectors() -> str:
    lines = [f"static const uint8_t KEY[] = {c_bytes(GOLDEN_KEY)};",
             f"static const size_t KEY_LEN = {len(GOLDEN_KEY)};",
             f"static const uint8_t HOST_NONCE[] = {c_bytes(GOLDEN_HOST_NONCE)};",
             f"static const uint8_t ROBOT_NONCE[] = {c_bytes(GOLDEN_ROBOT_NONCE)};",
             f"static const uint32_t SESSION = {GOLDEN_SESSION}u;",
             f"static const uint8_t SESSION_KEY[] = {c_bytes(GOLDEN_SESSION_KEY)};"]
    for i, g in enumerate(GOLDEN):
        lines.append(f"static const uint8_t V{i}[] = {c_bytes(g.frame)};")
    lines.append("typedef struct { const char *name; const uint8_t *frame; size_t len; int key; "
                 "uint8_t type; uint16_t robot_id; uint32_t session, seq; uint64_t ts; } vec_t;")
    kinds = {None: 0, "long": 1, "session": 2}
    rows = [f"{{\"{g.name}\", V{i}, {len(g.frame)}, {kinds[g.key]}, {int(g.message.TYPE)}, "
            f"{g.robot_id}, {g.session}u, {g.seq}u, {g.timestamp_us}ull}}"
            for i, g in enumerate(GOLDEN)]
    lines.append("static const vec_t VECTORS[] = {" + ", ".join(rows) + "};")
    lines.append(f"static const size_t N_VECTORS = {len(GOLDEN)};")
    tel = next(g for g in GOLDEN if g.name == "telemetry").message
    lines.append("static const float TEL_FLOATS[14] = {" + ", ".join(
        f"{v!r}f" for v in (*tel.wheel_angle, *tel.accel, *tel.gyro, *tel.cell_voltage,
                            *tel.motor_current)) + "};")
    lines.append(f"static const unsigned TEL_INTS[6] = {{{tel.buttons}, {tel.status}, {tel.cells},"
                 f" {tel.loop_time_us}, {tel.loop_time_max_us}, {tel.ack_seq}}};")
    cobs_in = bytes(range(256)) + b"\x00" * 3 + b"\x11" * 300
    lines.append(f"static const uint8_t COBS_IN[] = {c_bytes(cobs_in)};")
    lines.append(f"static const uint8_t COBS_OUT[] = {c_bytes(P.cobs_encode(cobs_in))};")
    lines.append(f"static const size_t COBS_IN_LEN = {len(cobs_in)}, "
                 f"COBS_OUT_LEN = {len(P.cobs_encode(cobs_in))};")
    # the replay window against a set model (each number once, none 64 or more below the
    # highest accepted), with small steps, jumps past the window and numbers near 2^32
    rng = random.Random(5)
    seqs, at = [], 1
    for _ in range(3000):
        r = rng.random()
        at = (at + rng.randint(-70, 5) if r < 0.8 else at + rng.randint(60, 200) if r < 0.95
              else rng.randint(2**32 - 300, 2**32 - 1))
        at = min(max(at, 1), 2**32 - 1)
        seqs.append(at)
    seen, highest, verdicts = set(), 0, []
    for seq in seqs:
        ok = seq not in seen and seq > highest - 64
        if ok:
            seen.add(seq)
            highest = max(highest, seq)
        verdicts.append(int(ok))
    lines.append("static const uint32_t WINDOW_SEQ[] = {" + ", ".join(map(str, seqs)) + "};")
    lines.append("static const int WINDOW_OK[] = {" + ", ".join(map(str, verdicts)) + "};")
    lines.append(f"static const size_t WINDOW_N = {len(seqs)};")
    return "\n".join(lines) + "\n"


PROGRAM = r"""
#include <stdio.h>
#include "edubal_protocol.h"
#include "vectors.h"
#define CHECK(c) do { if (!(c)) { printf("FAIL line %d: %s\n", __LINE__, #c); return 1; } } while (0)
/* "Randomness" for the handshake vector: the golden robot nonce, then the session id. */
typedef struct { uint8_t bytes[20]; size_t at; } script_t;
static void scripted(uint8_t *out, size_t n, void *user) {
  script_t *s = (script_t *)user; size_t i;
  for (i = 0; i < n; ++i) out[i] = s->bytes[(s->at++) % 20];
}
static void counter_rng(uint8_t *out, size_t n, void *user) {
  static uint32_t c = 1; size_t i; (void)user;
  for (i = 0; i < n; ++i) { c = c * 1103515245u + 12345u; out[i] = (uint8_t)(c >> 16); }
}
/* The host's second HELLO: the nonce and cookie of the robot's COOKIE frame (0: not one). */
static int second_hello(const uint8_t *cookie, int n, const uint8_t *key, size_t key_len,
                        uint64_t stamp, uint8_t out[EDUBAL_MAX_FRAME]) {
  edubal_frame_t c;
  if (n <= 0 || edubal_decode(cookie, (size_t)n, key, key_len, &c) != EDUBAL_OK) return 0;
  if (c.type != EDUBAL_COOKIE || c.session != 0u) return 0;
  return edubal_encode(out, EDUBAL_MAX_FRAME, EDUBAL_HELLO, c.robot_id, 0, 0, stamp, c.payload,
                       32, key, key_len);
}
static const vec_t *find(const char *name) {
  size_t i;
  for (i = 0; i < N_VECTORS; ++i) if (strcmp(VECTORS[i].name, name) == 0) return &VECTORS[i];
  return NULL;
}
int main(void) {
  size_t i;
  uint8_t out[EDUBAL_MAX_FRAME], mac[32], big[2048];
  edubal_frame_t f;
  edubal_sha256_t s;
  static const uint8_t abc_sha[32] = {0xba,0x78,0x16,0xbf,0x8f,0x01,0xcf,0xea,0x41,0x41,0x40,0xde,
    0x5d,0xae,0x22,0x23,0xb0,0x03,0x61,0xa3,0x96,0x17,0x7a,0x9c,0xb4,0x10,0xff,0x61,0xf2,0x00,0x15,0xad};
  static const uint8_t rfc4231_2[32] = {0x5b,0xdc,0xc1,0x46,0xbf,0x60,0x75,0x4e,0x6a,0x04,0x24,0x26,
    0x08,0x95,0x75,0xc7,0x5a,0x00,0x3f,0x08,0x9d,0x27,0x39,0x83,0x9d,0xec,0x58,0xb9,0x64,0xec,0x38,0x43};
  CHECK(edubal_crc32((const uint8_t *)"123456789", 9) == 0xCBF43926u);
  edubal_sha256_init(&s); edubal_sha256_update(&s, (const uint8_t *)"abc", 3); edubal_sha256_final(&s, mac);
  CHECK(memcmp(mac, abc_sha, 32) == 0);
  edubal_hmac_sha256((const uint8_t *)"Jefe", 4, (const uint8_t *)"what do ya want for nothing?", 28, mac);
  CHECK(memcmp(mac, rfc4231_2, 32) == 0);
  edubal_session_key(KEY, KEY_LEN, HOST_NONCE, ROBOT_NONCE, SESSION, mac);
  CHECK(memcmp(mac, SESSION_KEY, 32) == 0);
  for (i = 0; i < N_VECTORS; ++i) {
    const vec_t *v = &VECTORS[i];
    const uint8_t *key = v->key == 1 ? KEY : v->key == 2 ? SESSION_KEY : NULL;
    size_t key_len = v->key == 1 ? KEY_LEN : v->key == 2 ? 32u : 0u;
    int n;
    CHECK(edubal_decode(v->frame, v->len, key, key_len, &f) == EDUBAL_OK);
    CHECK(f.type == v->type && f.robot_id == v->robot_id && f.session == v->session);
    CHECK(f.seq == v->seq && f.timestamp_us == v->ts);
    n = edubal_encode(out, sizeof out, f.type, f.robot_id, f.session, f.seq, f.timestamp_us,
                      f.payload, f.payload_len, key, key_len);
    CHECK(n == (int)v->len && memcmp(out, v->frame, v->len) == 0);
    if (key) {
      uint8_t bad[EDUBAL_MAX_FRAME];
      memcpy(bad, v->frame, v->len); bad[EDUBAL_HEADER_BYTES] ^= 1;
      CHECK(edubal_decode(bad, v->len, key, key_len, &f) == EDUBAL_ERR_CRC);
      CHECK(edubal_decode(v->frame, v->len, (const uint8_t *)"wrong", 5, &f) == EDUBAL_ERR_SIGNATURE);
    } else {
      CHECK(edubal_decode(v->frame, v->len, KEY, KEY_LEN, &f) == EDUBAL_ERR_UNSIGNED);
    }
    if (v->type == EDUBAL_TELEMETRY) {
      edubal_telemetry_t t; uint8_t p[67]; const float *fl = TEL_FLOATS;
      CHECK(edubal_decode(v->frame, v->len, NULL, 0, &f) == EDUBAL_OK);
      edubal_unpack_telemetry(f.payload, &t);
      CHECK(t.wheel_angle[0] == fl[0] && t.wheel_angle[1] == fl[1] && t.accel[2] == fl[4]);
      CHECK(t.gyro[0] == fl[5] && t.cell_voltage[1] == fl[9] && t.motor_current[1] == fl[13]);
      CHECK(t.buttons == TEL_INTS[0] && t.status == TEL_INTS[1] && t.cells == TEL_INTS[2]);
      CHECK(t.loop_time_us == TEL_INTS[3] && t.loop_time_max_us == TEL_INTS[4] && t.ack_seq == TEL_INTS[5]);
      edubal_pack_telemetry(&t, p);
      CHECK(memcmp(p, f.payload, 67) == 0);
    }
  }
  CHECK(edubal_cobs_encode(COBS_IN, COBS_IN_LEN, big) == COBS_OUT_LEN);
  CHECK(memcmp(big, COBS_OUT, COBS_OUT_LEN) == 0);
  CHECK(edubal_cobs_decode(COBS_OUT, COBS_OUT_LEN, big + 1024) == (long)COBS_IN_LEN);
  CHECK(memcmp(big + 1024, COBS_IN, COBS_IN_LEN) == 0);
  { /* the replay window: the same verdicts as the Python reference */
    edubal_window_t w; edubal_window_init(&w);
    for (i = 0; i < WINDOW_N; ++i) {
      int ok = edubal_window_check(&w, WINDOW_SEQ[i]) == EDUBAL_OK;
      CHECK(ok == WINDOW_OK[i]);
      if (ok) edubal_window_accept(&w, WINDOW_SEQ[i]);
    }
  }
  { /* the robot side of the handshake: the golden HELLO gives a COOKIE, the second HELLO
     * with it the golden WELCOME */
    edubal_robot_t r; script_t sc; int n, m; uint8_t reply[EDUBAL_MAX_FRAME], hello2[EDUBAL_MAX_FRAME];
    const vec_t *hello = find("hello"), *welcome = find("welcome"), *arm = find("arm");
    const vec_t *setpoint = find("setpoint"), *stale = find("hello_cookie");
    memcpy(sc.bytes, ROBOT_NONCE, 16); edubal_put_u32(sc.bytes + 16, SESSION); sc.at = 0;
    edubal_robot_init(&r, 7, KEY, KEY_LEN, EDUBAL_LOOP_ROBOT, scripted, &sc);
    CHECK(edubal_robot_accept(&r, arm->frame, arm->len, 1, 0, &f, reply, sizeof reply, &n) == EDUBAL_ERR_SESSION);
    CHECK(edubal_robot_accept(&r, hello->frame, hello->len, 1, 1400, &f, reply, sizeof reply, &n) == EDUBAL_HANDSHAKE);
    m = second_hello(reply, n, KEY, KEY_LEN, 1235000, hello2);
    CHECK(m > 0 && memcmp(reply + EDUBAL_HEADER_BYTES, HOST_NONCE, 16) == 0);
    CHECK(!r.current.used && !r.pending[0].used && r.n_seen == 0);  /* nothing offered, nothing kept */
    CHECK(edubal_robot_accept(&r, stale->frame, stale->len, 1, 1450, &f, reply, sizeof reply, &n) == EDUBAL_ERR_COOKIE);
    /* the golden HELLO again, from anywhere (a recording): answered again, nothing kept */
    CHECK(edubal_robot_accept(&r, hello->frame, hello->len, 3, 1450, &f, reply, sizeof reply, &n) == EDUBAL_HANDSHAKE);
    CHECK(!r.pending[0].used && r.n_seen == 0);
    sc.at = 0;  /* the robot nonce and session id of the golden WELCOME next */
    CHECK(edubal_robot_accept(&r, hello2, (size_t)m, 1, 1500, &f, reply, sizeof reply, &n) == EDUBAL_HANDSHAKE);
    CHECK(n == (int)welcome->len && memcmp(reply, welcome->frame, welcome->len) == 0);
    CHECK(!r.current.used);
    CHECK(edubal_robot_accept(&r, arm->frame, arm->len, 1, 2000, &f, reply, sizeof reply, &n) == EDUBAL_OK);
    CHECK(r.current.used && r.current.id == SESSION && r.current.peer == 1 && f.type == EDUBAL_ARM);
    CHECK(r.switched == 1);
    CHECK(edubal_robot_accept(&r, arm->frame, arm->len, 1, 2000, &f, reply, sizeof reply, &n) == EDUBAL_ERR_DUPLICATE);
    CHECK(edubal_robot_accept(&r, setpoint->frame, setpoint->len, 2, 2000, &f, reply, sizeof reply, &n) == EDUBAL_OK);
    CHECK(r.switched == 0);
    CHECK(edubal_robot_accept(&r, hello2, (size_t)m, 1, 3000, &f, reply, sizeof reply, &n) == EDUBAL_ERR_REPLAY);
    CHECK(edubal_robot_accept(&r, hello2, (size_t)m, 1, 2200000, &f, reply, sizeof reply, &n) == EDUBAL_ERR_REPLAY);
    n = edubal_robot_encode(&r, out, sizeof out, EDUBAL_HEARTBEAT, 4242u, (const uint8_t *)"\x01\x02\x03\x04\x05\x06\x07\x08", 8);
    CHECK(n > 0);
    printf("ROBOT_FRAME ");
    for (i = 0; i < (size_t)n; ++i) printf("%02x", out[i]);
    printf("\n");
    { /* a cookie expires: a second HELLO 2.2 s after its COOKIE (a nonce never seen) */
      uint8_t fresh[32], first[EDUBAL_MAX_FRAME], late[EDUBAL_MAX_FRAME]; int k, q;
      memset(fresh, 0x77, 16); memset(fresh + 16, 0, 16);
      k = edubal_encode(first, sizeof first, EDUBAL_HELLO, 7, 0, 0, 2000000, fresh, 32, KEY, KEY_LEN);
      CHECK(edubal_robot_accept(&r, first, (size_t)k, 1, 3000000, &f, reply, sizeof reply, &n) == EDUBAL_HANDSHAKE);
      q = second_hello(reply, n, KEY, KEY_LEN, 2000001, late);
      CHECK(q > 0);
      CHECK(edubal_robot_accept(&r, late, (size_t)q, 1, 5200000, &f, reply, sizeof reply, &n) == EDUBAL_ERR_COOKIE);
    }
  }
  { /* unsigned: an offer can only be taken from the address that said HELLO */
    edubal_robot_t u; script_t sc; int n, m; uint8_t reply[EDUBAL_MAX_FRAME], hello[EDUBAL_MAX_FRAME];
    const vec_t *cmd = find("motor_command");
    memcpy(sc.bytes, ROBOT_NONCE, 16); edubal_put_u32(sc.bytes + 16, SESSION); sc.at = 0;
    edubal_robot_init(&u, 7, NULL, 0, EDUBAL_LOOP_HOST, scripted, &sc);
    memcpy(hello, HOST_NONCE, 16); memset(hello + 16, 0, 16);
    n = edubal_encode(reply, sizeof reply, EDUBAL_HELLO, 7, 0, 0, 0, hello, 32, NULL, 0);
    CHECK(edubal_robot_accept(&u, reply, (size_t)n, 1, 0, &f, reply, sizeof reply, &n) == EDUBAL_HANDSHAKE);
    m = second_hello(reply, n, NULL, 0, 0, hello);
    CHECK(m > 0);
    /* its cookie is bound to the address too: from another one, refused */
    CHECK(edubal_robot_accept(&u, hello, (size_t)m, 2, 0, &f, reply, sizeof reply, &n) == EDUBAL_ERR_COOKIE);
    sc.at = 0;  /* the golden session id next */
    CHECK(edubal_robot_accept(&u, hello, (size_t)m, 1, 0, &f, reply, sizeof reply, &n) == EDUBAL_HANDSHAKE);
    CHECK(edubal_robot_accept(&u, cmd->frame, cmd->len, 2, 0, &f, reply, sizeof reply, &n) == EDUBAL_ERR_SOURCE);
    CHECK(edubal_robot_accept(&u, cmd->frame, cmd->len, 1, 0, &f, reply, sizeof reply, &n) == EDUBAL_OK && u.switched);
  }
  { /* the budgets. Cookie answers: none (every HELLO with a valid tag is answered). Sessions
     * offered (second HELLOs with a valid cookie): 5 at once, then one per 50 ms. Forged
     * HELLOs get nothing. */
    edubal_robot_t b; int n, k, offered = 0, cookies = 0; uint8_t reply[EDUBAL_MAX_FRAME];
    uint8_t hello[EDUBAL_MAX_FRAME], second[20][EDUBAL_MAX_FRAME], payload[32];
    int second_len[20];
    edubal_robot_init(&b, 7, KEY, KEY_LEN, EDUBAL_LOOP_ROBOT, counter_rng, NULL);
    memset(payload, 0, 32);
    for (k = 0; k < 100; ++k) {  /* forged: a wrong key */
      memset(payload, k, 16);
      n = edubal_encode(hello, sizeof hello, EDUBAL_HELLO, 7, 0, 0, 0xFFFFFFFFFFFFFFFFull - (uint64_t)k,
                        payload, 32, (const uint8_t *)"x", 1);
      CHECK(edubal_robot_accept(&b, hello, (size_t)n, 9, 0, &f, reply, sizeof reply, &n) == EDUBAL_ERR_SIGNATURE);
    }
    for (k = 0; k < 10; ++k) {  /* one source, 10 HELLOs in 5 ms: 10 cookies */
      memset(payload, 50 + k, 16);
      n = edubal_encode(hello, sizeof hello, EDUBAL_HELLO, 7, 0, 0, 1000u + (uint64_t)k, payload, 32, KEY, KEY_LEN);
      cookies += edubal_robot_accept(&b, hello, (size_t)n, 1, 500u * (uint64_t)k, &f, reply, sizeof reply, &n) == EDUBAL_HANDSHAKE;
    }
    CHECK(cookies == 10);
    for (k = 0; k < 20; ++k) {  /* 20 other sources at once: 20 cookies */
      memset(payload, 100 + k, 16);
      n = edubal_encode(hello, sizeof hello, EDUBAL_HELLO, 7, 0, 0, 2000u + (uint64_t)k, payload, 32, KEY, KEY_LEN);
      n = edubal_robot_accept(&b, hello, (size_t)n, 100u + (uint32_t)k, 5000, &f, reply, sizeof reply, &n) == EDUBAL_HANDSHAKE ? n : 0;
      second_len[k] = second_hello(reply, n, KEY, KEY_LEN, 3000u + (uint64_t)k, second[k]);
      cookies += second_len[k] > 0;
    }
    CHECK(cookies == 30);
    for (k = 0; k < 17; ++k)  /* their second HELLOs within 10 ms: the burst of 5 offers */
      offered += edubal_robot_accept(&b, second[k], (size_t)second_len[k], 100u + (uint32_t)k,
                                     6000u + 500u * (uint64_t)k, &f, reply, sizeof reply, &n) == EDUBAL_HANDSHAKE;
    CHECK(offered == 5 && second_len[17] > 0);
    /* a refused one sent again: its nonce was remembered with its tag (a replay); 50 ms
     * later one more (its cookie still valid), from another address (the cookie names none) */
    CHECK(edubal_robot_accept(&b, second[5], (size_t)second_len[5], 105u, 14000u + 50000u, &f, reply, sizeof reply, &n) == EDUBAL_ERR_REPLAY);
    CHECK(edubal_robot_accept(&b, second[17], (size_t)second_len[17], 999u, 14000u + 50000u, &f, reply, sizeof reply, &n) == EDUBAL_HANDSHAKE);
  }
  { /* parameters: range, NaN, unknown ids, availability */
    edubal_param_t table[2] = {{32, 0.0f, 100.0f, 0.5f, 1}, {16, -1e6f, 1e6f, 0.0f, 0}};
    float v; uint32_t nan_bits = 0x7FC00000u; float nanf_; memcpy(&nanf_, &nan_bits, 4);
    CHECK(edubal_param_set(table, 2, 32, 2.0f, &v) == 0 && v == 2.0f && table[0].value == 2.0f);
    CHECK(edubal_param_set(table, 2, 32, 200.0f, &v) == 2 && v == 2.0f);
    CHECK(edubal_param_set(table, 2, 32, nanf_, &v) == 3 && v == 2.0f);
    CHECK(edubal_param_set(table, 2, 16, 1.0f, &v) == 4);
    CHECK(edubal_param_set(table, 2, 99, 1.0f, &v) == 1);
  }
  {
    edubal_watchdog_t w; edubal_watchdog_init(&w, 50000u);
    CHECK(edubal_watchdog_expired(&w, 0));           /* never fed: motors off */
    edubal_watchdog_feed(&w, 1000000u);
    CHECK(!edubal_watchdog_expired(&w, 1049000u) && edubal_watchdog_expired(&w, 1051000u));
  }
  printf("OK %u vectors\n", (unsigned)N_VECTORS);
  return 0;
}
"""

# Under AddressSanitizer and UBSan: 400 000 mutated and random datagrams through the decoder,
# the robot's acceptance (with a session open) and COBS; nothing but a golden frame of the
# session is ever accepted, and only once.
FUZZ = r"""
#include <stdio.h>
#include "edubal_protocol.h"
#include "vectors.h"
static uint64_t st = 0x9E3779B97F4A7C15ull;
static uint32_t rnd(void) { st ^= st << 13; st ^= st >> 7; st ^= st << 17; return (uint32_t)(st >> 11); }
static void rng(uint8_t *out, size_t n, void *user) { size_t i; (void)user; for (i = 0; i < n; ++i) out[i] = (uint8_t)rnd(); }
typedef struct { uint8_t bytes[20]; size_t at; } script_t;
static void scripted(uint8_t *out, size_t n, void *user) {
  script_t *s = (script_t *)user; size_t i;
  for (i = 0; i < n; ++i) out[i] = s->bytes[(s->at++) % 20];
}
int main(void) {
  edubal_robot_t r; script_t sc; edubal_frame_t f; uint8_t reply[EDUBAL_MAX_FRAME];
  uint8_t buf[EDUBAL_MAX_FRAME + 64], dec[EDUBAL_MAX_FRAME + 64];
  long accepted = 0, iter;
  int n, e;
  size_t i, hello = 0;
  memcpy(sc.bytes, ROBOT_NONCE, 16); edubal_put_u32(sc.bytes + 16, SESSION); sc.at = 0;
  edubal_robot_init(&r, 7, KEY, KEY_LEN, EDUBAL_LOOP_ROBOT, scripted, &sc);
  for (i = 0; i < N_VECTORS; ++i) if (strcmp(VECTORS[i].name, "hello") == 0) hello = i;
  if (edubal_robot_accept(&r, VECTORS[hello].frame, VECTORS[hello].len, 1, 1400, &f, reply,
                          sizeof reply, &n) != EDUBAL_HANDSHAKE) { printf("no cookie\n"); return 1; }
  { edubal_frame_t c; uint8_t second[EDUBAL_MAX_FRAME];
    if (edubal_decode(reply, (size_t)n, KEY, KEY_LEN, &c) != EDUBAL_OK || c.type != EDUBAL_COOKIE) { printf("no cookie\n"); return 1; }
    n = edubal_encode(second, sizeof second, EDUBAL_HELLO, 7, 0, 0, 1235000, c.payload, 32, KEY, KEY_LEN);
    sc.at = 0;
    if (edubal_robot_accept(&r, second, (size_t)n, 1, 1500, &f, reply, sizeof reply, &n) != EDUBAL_HANDSHAKE) { printf("no handshake\n"); return 1; } }
  r.random = rng;
  for (iter = 0; iter < 400000; ++iter) {
    const vec_t *v = &VECTORS[rnd() % N_VECTORS];
    size_t len = v->len, k, edits = 1 + rnd() % 4;
    int mutated = 1;
    if (iter % 5 == 0) {  /* arbitrary bytes of any length */
      len = rnd() % sizeof buf;
      rng(buf, len, NULL);
      if (len > 2 && rnd() % 2) { buf[0] = 0xED; buf[1] = 0xBA; buf[2] = EDUBAL_VERSION; }
    } else {
      memcpy(buf, v->frame, len);
      for (k = 0; k < edits; ++k) buf[rnd() % len] ^= (uint8_t)(1 + rnd() % 255);
      if (rnd() % 8 == 0) len = rnd() % (len + 1);
      if (rnd() % 8 == 0 && len + 8 <= sizeof buf) { rng(buf + len, 8, NULL); len += 8; }
      if (rnd() % 4 == 0 && len >= EDUBAL_CRC_BYTES)  /* a forger who recomputes the CRC */
        edubal_put_u32(buf + len - 4, edubal_crc32(buf, len - 4));
      mutated = len != v->len || memcmp(buf, v->frame, len) != 0;
    }
    e = edubal_decode(buf, len, KEY, KEY_LEN, &f);
    if (e == EDUBAL_OK && mutated && (f.type != EDUBAL_HELLO && f.type != EDUBAL_WELCOME &&
                                      f.type != EDUBAL_COOKIE)) {
      printf("decoded a forged frame\n"); return 1;
    }
    e = edubal_robot_accept(&r, buf, len, 1, 2000 + (uint64_t)iter * 1000u, &f, reply, sizeof reply, &n);
    if (e == EDUBAL_OK) {
      if (mutated) { printf("robot accepted a forged frame at %ld\n", iter); return 1; }
      ++accepted;
    }
    if (len) { long m = edubal_cobs_decode(buf, len, dec); if (m > (long)len) { printf("cobs\n"); return 1; } }
  }
  { size_t session_vectors = 0;  /* golden frames of the session: each accepted once at most */
    for (i = 0; i < N_VECTORS; ++i) session_vectors += VECTORS[i].key == 2;
    if (accepted > (long)session_vectors) { printf("accepted %ld > %u\n", accepted, (unsigned)session_vectors); return 1; } }
  printf("FUZZ OK %ld accepted\n", accepted);
  return 0;
}
"""


def _compile(tmp_path, source: str, name: str, extra=()):
    (tmp_path / "vectors.h").write_text(generated_vectors())
    (tmp_path / f"{name}.c").write_text(source)
    exe = tmp_path / name
    build = subprocess.run([CC, "-std=c99", "-O1", "-g", "-Wall", "-Wextra", "-Werror", "-pedantic",
                            *extra, "-I", str(HEADER.parent), "-I", str(tmp_path),
                            str(tmp_path / f"{name}.c"), "-o", str(exe)],
                           capture_output=True, text=True)
    assert build.returncode == 0, build.stderr
    return exe


@pytest.mark.skipif(CC is None, reason="no C compiler on this machine")
def test_c_codec_against_golden_vectors(tmp_path):
    exe = _compile(tmp_path, PROGRAM, "check")
    run = subprocess.run([str(exe)], capture_output=True, text=True, timeout=60)
    assert run.returncode == 0 and "OK" in run.stdout, run.stdout + run.stderr
    # a session frame the C robot encoded, decoded by the Python reference with the session key
    hexframe = next(line.split()[1] for line in run.stdout.splitlines()
                    if line.startswith("ROBOT_FRAME"))
    frame = P.decode_frame(bytes.fromhex(hexframe), GOLDEN_SESSION_KEY)
    assert (frame.type, frame.session, frame.seq, frame.timestamp_us) == (
        P.MsgType.HEARTBEAT, GOLDEN_SESSION, 1, 4242)
    assert frame.payload == bytes(range(1, 9))


@pytest.mark.skipif(CC is None, reason="no C compiler on this machine")
def test_c_robot_side_under_address_and_undefined_behaviour_sanitizers(tmp_path):
    sanitize = ["-fsanitize=address,undefined", "-fno-sanitize-recover=all",
                "-fno-omit-frame-pointer"]
    probe = subprocess.run([CC, *sanitize, "-x", "c", "-", "-o", str(tmp_path / "probe")],
                           input="int main(void){return 0;}", capture_output=True, text=True)
    if probe.returncode != 0:
        pytest.skip("this compiler has no sanitizer runtime")
    exe = _compile(tmp_path, FUZZ, "fuzz", sanitize)
    run = subprocess.run([str(exe)], capture_output=True, text=True, timeout=300,
                         env={**os.environ, "ASAN_OPTIONS": "abort_on_error=1:detect_leaks=1"})
    assert run.returncode == 0 and "FUZZ OK" in run.stdout, run.stdout + run.stderr
    exe = _compile(tmp_path, PROGRAM, "check_sanitized", sanitize)
    run = subprocess.run([str(exe)], capture_output=True, text=True, timeout=120)
    assert run.returncode == 0 and "OK" in run.stdout, run.stdout + run.stderr
