"""The header-only C codec, compiled with the system C compiler, against the golden vectors.

Also the standard check values of its primitives (CRC-32 "123456789", FIPS 180-2 SHA-256,
RFC 4231 HMAC) and COBS against the Python reference.
"""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

import pytest

from edubal_drake.hardware import protocol as P
from edubal_drake.hardware.golden import GOLDEN, GOLDEN_KEY

HEADER = Path(P.__file__).parent / "c" / "edubal_protocol.h"
CC = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")


def c_bytes(data: bytes) -> str:
    return "{" + ", ".join(f"0x{b:02x}" for b in data) + (", 0" if not data else "") + "}"


def generated_vectors() -> str:
    lines = [f"static const uint8_t KEY[] = {c_bytes(GOLDEN_KEY)};",
             f"static const size_t KEY_LEN = {len(GOLDEN_KEY)};"]
    for i, g in enumerate(GOLDEN):
        lines.append(f"static const uint8_t V{i}[] = {c_bytes(g.frame)};")
    lines.append("typedef struct { const uint8_t *frame; size_t len; int signed_; uint8_t type;"
                 " uint16_t robot_id; uint32_t seq; uint64_t ts; } vec_t;")
    rows = [f"{{V{i}, {len(g.frame)}, {int(g.signed)}, {int(g.message.TYPE)}, {g.robot_id}, "
            f"{g.seq}u, {g.timestamp_us}ull}}" for i, g in enumerate(GOLDEN)]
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
    return "\n".join(lines) + "\n"


PROGRAM = r"""
#include <stdio.h>
#include "edubal_protocol.h"
#include "vectors.h"
#define CHECK(c) do { if (!(c)) { printf("FAIL line %d: %s\n", __LINE__, #c); return 1; } } while (0)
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
  for (i = 0; i < N_VECTORS; ++i) {
    const vec_t *v = &VECTORS[i];
    const uint8_t *key = v->signed_ ? KEY : NULL;
    int n;
    CHECK(edubal_decode(v->frame, v->len, key, v->signed_ ? KEY_LEN : 0, &f) == EDUBAL_OK);
    CHECK(f.type == v->type && f.robot_id == v->robot_id && f.seq == v->seq && f.timestamp_us == v->ts);
    n = edubal_encode(out, sizeof out, f.type, f.robot_id, f.seq, f.timestamp_us, f.payload,
                      f.payload_len, key, v->signed_ ? KEY_LEN : 0);
    CHECK(n == (int)v->len && memcmp(out, v->frame, v->len) == 0);
    if (v->signed_) {  /* unsigned decode of a signed frame with a key must fail the other way */
      uint8_t bad[EDUBAL_MAX_FRAME];
      memcpy(bad, v->frame, v->len); bad[EDUBAL_HEADER_BYTES] ^= 1;
      CHECK(edubal_decode(bad, v->len, key, KEY_LEN, &f) == EDUBAL_ERR_CRC);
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
  CHECK(edubal_seq_newer(0u, 0xFFFFFFFFu) && !edubal_seq_newer(5u, 5u) && !edubal_seq_newer(4u, 5u));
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


@pytest.mark.skipif(CC is None, reason="no C compiler on this machine")
def test_c_codec_against_golden_vectors(tmp_path):
    (tmp_path / "vectors.h").write_text(generated_vectors())
    (tmp_path / "main.c").write_text(PROGRAM)
    exe = tmp_path / "check"
    build = subprocess.run([CC, "-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "-pedantic",
                            "-I", str(HEADER.parent), "-I", str(tmp_path), str(tmp_path / "main.c"),
                            "-o", str(exe)], capture_output=True, text=True)
    assert build.returncode == 0, build.stderr
    run = subprocess.run([str(exe)], capture_output=True, text=True, timeout=60)
    assert run.returncode == 0 and run.stdout.startswith("OK"), run.stdout + run.stderr
