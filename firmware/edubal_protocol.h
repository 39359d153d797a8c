/*
 * edubal_protocol.h - EduBal wire protocol v3, header-only C99 (robot side and tools).
 *
 * Normative description: docs/protocol.md. Frames are little-endian:
 *   magic u16 (0xBAED) | version u8 (3) | type u8 | flags u8 | robot_id u16 | session u32 |
 *   seq u32 | timestamp_us u64 | payload_len u16 | payload | [tag 8, flags bit 0] | crc32 u32
 * The tag is HMAC-SHA256(K, header + payload) truncated to 8 bytes, K the long-term key for
 * HELLO/COOKIE/WELCOME and the session key (edubal_session_key) for everything else; the CRC-32
 * (IEEE 802.3, reflected, init and xorout 0xFFFFFFFF) covers every byte before it.
 *
 * No allocation, no globals, no dependencies beyond <stdint.h>/<string.h>: usable from a
 * Simulink MATLAB Function block (coder.cinclude) or plain firmware C; every function is
 * static inline.
 *
 * Bytes are edubal_byte_t, an unsigned char: 8 bits on most machines, 16 on the C2000 (which
 * has no edubal_byte_t). Every value stored in one is masked to 8 bits and every read assumes only
 * that, so the code is the same on both; memcpy/memcmp move whole chars, one byte each.
 *
 * Robot side (docs/protocol.md, "Robot side"): edubal_robot_t runs the session handshake,
 * the replay window and the cheap-first acceptance rules; edubal_watchdog_t the command
 * timeout; edubal_param_t the checked parameter table. The caller supplies randomness
 * through a callback, and it must be unpredictable and never repeat across restarts: the
 * robot's nonce and session id are all that separate a new session from a recorded one. On
 * an ESP8266 read the hardware RNG after the radio is up, or mix a boot counter kept in flash
 * into the bytes.
 */
#ifndef EDUBAL_PROTOCOL_H
#define EDUBAL_PROTOCOL_H

#include <stddef.h>
#include <stdint.h>
#include <string.h>

#define EDUBAL_API static inline

/* One byte of a frame, in the low 8 bits of an unsigned char (see above). */
typedef unsigned char edubal_byte_t;
#define EDUBAL_BYTE(v) ((edubal_byte_t)((v) & 0xFFu))

#define EDUBAL_MAGIC 0xBAEDu
#define EDUBAL_VERSION 3u
#define EDUBAL_HEADER_BYTES 25u
#define EDUBAL_SIGNATURE_BYTES 8u
#define EDUBAL_CRC_BYTES 4u
#define EDUBAL_NONCE_BYTES 16u
#define EDUBAL_COOKIE_BYTES 16u /* a first HELLO carries zeros */
#define EDUBAL_MIN_KEY_BYTES 16u /* shorter long-term keys are refused by edubal_link_init */
#define EDUBAL_MAX_PAYLOAD 255u
#define EDUBAL_MAX_FRAME (EDUBAL_HEADER_BYTES + EDUBAL_MAX_PAYLOAD + EDUBAL_SIGNATURE_BYTES + EDUBAL_CRC_BYTES)
#define EDUBAL_FLAG_SIGNED 0x01u
#define EDUBAL_LOOP_HOST 0u
#define EDUBAL_LOOP_ROBOT 1u

enum edubal_msg_type {
  EDUBAL_TELEMETRY = 1, EDUBAL_MOTOR_COMMAND = 2, EDUBAL_SETPOINT = 3, EDUBAL_PARAM_SET = 4,
  EDUBAL_PARAM_GET = 5, EDUBAL_PARAM_VALUE = 6, EDUBAL_HEARTBEAT = 7, EDUBAL_ARM = 8,
  EDUBAL_HELLO = 9, EDUBAL_WELCOME = 10, EDUBAL_STATE = 11, EDUBAL_COOKIE = 12
};
#define EDUBAL_MAX_TYPE 12

/* Results (negative: the frame must be dropped, counted by reason). */
enum edubal_error {
  EDUBAL_OK = 0, EDUBAL_HANDSHAKE = 1, EDUBAL_ERR_LENGTH = -1, EDUBAL_ERR_MAGIC = -2,
  EDUBAL_ERR_CRC = -3, EDUBAL_ERR_VERSION = -4, EDUBAL_ERR_FLAGS = -5, EDUBAL_ERR_UNSIGNED = -6,
  EDUBAL_ERR_SIGNATURE = -7, EDUBAL_ERR_TYPE = -8, EDUBAL_ERR_PAYLOAD = -9,
  EDUBAL_ERR_CAPACITY = -10, EDUBAL_ERR_ROBOT_ID = -11, EDUBAL_ERR_SESSION = -12,
  EDUBAL_ERR_DUPLICATE = -13, EDUBAL_ERR_STALE = -14, EDUBAL_ERR_RATE = -15,
  EDUBAL_ERR_REPLAY = -16, EDUBAL_ERR_SOURCE = -17, EDUBAL_ERR_COOKIE = -18
};

typedef struct {
  edubal_byte_t type, flags;
  uint16_t robot_id;
  uint32_t session, seq;
  uint64_t timestamp_us;
  uint16_t payload_len;
  const edubal_byte_t *payload; /* points into the decoded buffer */
} edubal_frame_t;

/* Payload sizes by message type (index = type). */
static const edubal_byte_t edubal_payload_size[EDUBAL_MAX_TYPE + 1] = {0, 67, 8, 16, 6, 2, 11, 8, 1, 32, 33, 92, 32};

/* ------------------------------------------------------------------ little-endian helpers */
EDUBAL_API void edubal_put_u16(edubal_byte_t *p, uint16_t v) { p[0] = EDUBAL_BYTE(v); p[1] = EDUBAL_BYTE(v >> 8); }
EDUBAL_API void edubal_put_u32(edubal_byte_t *p, uint32_t v) {
  p[0] = EDUBAL_BYTE(v); p[1] = EDUBAL_BYTE(v >> 8); p[2] = EDUBAL_BYTE(v >> 16); p[3] = EDUBAL_BYTE(v >> 24);
}
EDUBAL_API void edubal_put_u64(edubal_byte_t *p, uint64_t v) {
  edubal_put_u32(p, (uint32_t)v); edubal_put_u32(p + 4, (uint32_t)(v >> 32));
}
EDUBAL_API uint16_t edubal_get_u16(const edubal_byte_t *p) { return (uint16_t)((uint32_t)p[0] | ((uint32_t)p[1] << 8)); }
EDUBAL_API uint32_t edubal_get_u32(const edubal_byte_t *p) {
  return (uint32_t)p[0] | ((uint32_t)p[1] << 8) | ((uint32_t)p[2] << 16) | ((uint32_t)p[3] << 24);
}
EDUBAL_API uint64_t edubal_get_u64(const edubal_byte_t *p) {
  return (uint64_t)edubal_get_u32(p) | ((uint64_t)edubal_get_u32(p + 4) << 32);
}
/* float and uint32_t have the same size in chars on every target (4 here, 2 on the C2000) */
EDUBAL_API void edubal_put_f32(edubal_byte_t *p, float f) { uint32_t u; memcpy(&u, &f, sizeof u); edubal_put_u32(p, u); }
EDUBAL_API float edubal_get_f32(const edubal_byte_t *p) { uint32_t u = edubal_get_u32(p); float f; memcpy(&f, &u, sizeof f); return f; }

/* ------------------------------------------------------------------ CRC-32 (IEEE) */
EDUBAL_API uint32_t edubal_crc32(const edubal_byte_t *data, size_t n) {
  uint32_t crc = 0xFFFFFFFFu;
  size_t i;
  int b;
  for (i = 0; i < n; ++i) {
    crc ^= data[i];
    for (b = 0; b < 8; ++b) crc = (crc >> 1) ^ (0xEDB88320u & (0u - (crc & 1u)));
  }
  return crc ^ 0xFFFFFFFFu;
}

/* ------------------------------------------------------------------ SHA-256, HMAC */
typedef struct { uint32_t h[8]; edubal_byte_t buf[64]; uint64_t len; size_t fill; } edubal_sha256_t;

#define EDUBAL_ROR(x, n) (((x) >> (n)) | ((x) << (32 - (n))))
EDUBAL_API void edubal_sha256_block(edubal_sha256_t *s, const edubal_byte_t *b) {
  static const uint32_t k[64] = {
    0x428a2f98u, 0x71374491u, 0xb5c0fbcfu, 0xe9b5dba5u, 0x3956c25bu, 0x59f111f1u, 0x923f82a4u, 0xab1c5ed5u,
    0xd807aa98u, 0x12835b01u, 0x243185beu, 0x550c7dc3u, 0x72be5d74u, 0x80deb1feu, 0x9bdc06a7u, 0xc19bf174u,
    0xe49b69c1u, 0xefbe4786u, 0x0fc19dc6u, 0x240ca1ccu, 0x2de92c6fu, 0x4a7484aau, 0x5cb0a9dcu, 0x76f988dau,
    0x983e5152u, 0xa831c66du, 0xb00327c8u, 0xbf597fc7u, 0xc6e00bf3u, 0xd5a79147u, 0x06ca6351u, 0x14292967u,
    0x27b70a85u, 0x2e1b2138u, 0x4d2c6dfcu, 0x53380d13u, 0x650a7354u, 0x766a0abbu, 0x81c2c92eu, 0x92722c85u,
    0xa2bfe8a1u, 0xa81a664bu, 0xc24b8b70u, 0xc76c51a3u, 0xd192e819u, 0xd6990624u, 0xf40e3585u, 0x106aa070u,
    0x19a4c116u, 0x1e376c08u, 0x2748774cu, 0x34b0bcb5u, 0x391c0cb3u, 0x4ed8aa4au, 0x5b9cca4fu, 0x682e6ff3u,
    0x748f82eeu, 0x78a5636fu, 0x84c87814u, 0x8cc70208u, 0x90befffau, 0xa4506cebu, 0xbef9a3f7u, 0xc67178f2u};
  uint32_t w[64], a, bb, c, d, e, f, g, h, t1, t2;
  int i;
  for (i = 0; i < 16; ++i)
    w[i] = ((uint32_t)b[4 * i] << 24) | ((uint32_t)b[4 * i + 1] << 16) | ((uint32_t)b[4 * i + 2] << 8) | b[4 * i + 3];
  for (i = 16; i < 64; ++i) {
    uint32_t s0 = EDUBAL_ROR(w[i - 15], 7) ^ EDUBAL_ROR(w[i - 15], 18) ^ (w[i - 15] >> 3);
    uint32_t s1 = EDUBAL_ROR(w[i - 2], 17) ^ EDUBAL_ROR(w[i - 2], 19) ^ (w[i - 2] >> 10);
    w[i] = w[i - 16] + s0 + w[i - 7] + s1;
  }
  a = s->h[0]; bb = s->h[1]; c = s->h[2]; d = s->h[3]; e = s->h[4]; f = s->h[5]; g = s->h[6]; h = s->h[7];
  for (i = 0; i < 64; ++i) {
    t1 = h + (EDUBAL_ROR(e, 6) ^ EDUBAL_ROR(e, 11) ^ EDUBAL_ROR(e, 25)) + ((e & f) ^ (~e & g)) + k[i] + w[i];
    t2 = (EDUBAL_ROR(a, 2) ^ EDUBAL_ROR(a, 13) ^ EDUBAL_ROR(a, 22)) + ((a & bb) ^ (a & c) ^ (bb & c));
    h = g; g = f; f = e; e = d + t1; d = c; c = bb; bb = a; a = t1 + t2;
  }
  s->h[0] += a; s->h[1] += bb; s->h[2] += c; s->h[3] += d; s->h[4] += e; s->h[5] += f; s->h[6] += g; s->h[7] += h;
}
EDUBAL_API void edubal_sha256_init(edubal_sha256_t *s) {
  static const uint32_t h0[8] = {0x6a09e667u, 0xbb67ae85u, 0x3c6ef372u, 0xa54ff53au,
                                 0x510e527fu, 0x9b05688cu, 0x1f83d9abu, 0x5be0cd19u};
  memcpy(s->h, h0, sizeof h0); s->len = 0; s->fill = 0;
}
EDUBAL_API void edubal_sha256_update(edubal_sha256_t *s, const edubal_byte_t *data, size_t n) {
  size_t i;
  for (i = 0; i < n; ++i) {
    s->buf[s->fill++] = data[i];
    if (s->fill == 64) { edubal_sha256_block(s, s->buf); s->fill = 0; }
  }
  s->len += (uint64_t)n * 8u;
}
EDUBAL_API void edubal_sha256_final(edubal_sha256_t *s, edubal_byte_t out[32]) {
  uint64_t len = s->len;
  edubal_byte_t pad = 0x80, zero = 0, lenb[8];
  int i;
  edubal_sha256_update(s, &pad, 1);
  while (s->fill != 56) edubal_sha256_update(s, &zero, 1);
  for (i = 0; i < 8; ++i) lenb[i] = EDUBAL_BYTE(len >> (56 - 8 * i));
  edubal_sha256_update(s, lenb, 8);
  for (i = 0; i < 8; ++i) {
    out[4 * i] = EDUBAL_BYTE(s->h[i] >> 24); out[4 * i + 1] = EDUBAL_BYTE(s->h[i] >> 16);
    out[4 * i + 2] = EDUBAL_BYTE(s->h[i] >> 8); out[4 * i + 3] = EDUBAL_BYTE(s->h[i]);
  }
}
EDUBAL_API void edubal_hmac_sha256(const edubal_byte_t *key, size_t key_len, const edubal_byte_t *data, size_t n,
                                   edubal_byte_t out[32]) {
  edubal_byte_t k[64], pad[64], inner[32];
  edubal_sha256_t s;
  size_t i;
  memset(k, 0, 64);
  if (key_len > 64) { edubal_sha256_init(&s); edubal_sha256_update(&s, key, key_len); edubal_sha256_final(&s, k); }
  else if (key_len) memcpy(k, key, key_len);
  for (i = 0; i < 64; ++i) pad[i] = EDUBAL_BYTE(k[i] ^ 0x36u);
  edubal_sha256_init(&s); edubal_sha256_update(&s, pad, 64); edubal_sha256_update(&s, data, n);
  edubal_sha256_final(&s, inner);
  for (i = 0; i < 64; ++i) pad[i] = EDUBAL_BYTE(k[i] ^ 0x5cu);
  edubal_sha256_init(&s); edubal_sha256_update(&s, pad, 64); edubal_sha256_update(&s, inner, 32);
  edubal_sha256_final(&s, out);
}

/* A keyed HMAC-SHA256 with its pads hashed once: a tag then costs two blocks less. */
typedef struct { edubal_sha256_t inner, outer; } edubal_hmac_key_t;
EDUBAL_API void edubal_hmac_key_init(edubal_hmac_key_t *h, const edubal_byte_t *key, size_t key_len) {
  edubal_byte_t k[64], pad[64];
  size_t i;
  memset(k, 0, 64);
  if (key_len > 64) { edubal_sha256_t s; edubal_sha256_init(&s); edubal_sha256_update(&s, key, key_len); edubal_sha256_final(&s, k); }
  else if (key_len) memcpy(k, key, key_len);
  for (i = 0; i < 64; ++i) pad[i] = EDUBAL_BYTE(k[i] ^ 0x36u);
  edubal_sha256_init(&h->inner); edubal_sha256_update(&h->inner, pad, 64);
  for (i = 0; i < 64; ++i) pad[i] = EDUBAL_BYTE(k[i] ^ 0x5cu);
  edubal_sha256_init(&h->outer); edubal_sha256_update(&h->outer, pad, 64);
}
EDUBAL_API void edubal_hmac_key_tag(const edubal_hmac_key_t *h, const edubal_byte_t *data, size_t n,
                                    edubal_byte_t out[32]) {
  edubal_sha256_t s = h->inner;
  edubal_byte_t inner[32];
  edubal_sha256_update(&s, data, n); edubal_sha256_final(&s, inner);
  s = h->outer;
  edubal_sha256_update(&s, inner, 32); edubal_sha256_final(&s, out);
}

/* ------------------------------------------------------------------ frames */
/* Encode a frame into out[cap]; key NULL or key_len 0: unsigned. Returns the length or an error. */
EDUBAL_API int edubal_encode(edubal_byte_t *out, size_t cap, edubal_byte_t type, uint16_t robot_id,
                             uint32_t session, uint32_t seq, uint64_t timestamp_us,
                             const edubal_byte_t *payload, uint16_t n, const edubal_byte_t *key, size_t key_len) {
  int signed_ = key != NULL && key_len > 0;
  size_t total = EDUBAL_HEADER_BYTES + n + (signed_ ? EDUBAL_SIGNATURE_BYTES : 0u) + EDUBAL_CRC_BYTES;
  size_t end = EDUBAL_HEADER_BYTES + n;
  if (n > EDUBAL_MAX_PAYLOAD) return EDUBAL_ERR_PAYLOAD;
  if (cap < total) return EDUBAL_ERR_CAPACITY;
  edubal_put_u16(out, (uint16_t)EDUBAL_MAGIC);
  out[2] = EDUBAL_VERSION; out[3] = EDUBAL_BYTE(type); out[4] = signed_ ? EDUBAL_FLAG_SIGNED : 0u;
  edubal_put_u16(out + 5, robot_id); edubal_put_u32(out + 7, session); edubal_put_u32(out + 11, seq);
  edubal_put_u64(out + 15, timestamp_us); edubal_put_u16(out + 23, n);
  if (n) memcpy(out + EDUBAL_HEADER_BYTES, payload, n);
  if (signed_) {
    edubal_byte_t mac[32];
    edubal_hmac_sha256(key, key_len, out, end, mac);
    memcpy(out + end, mac, EDUBAL_SIGNATURE_BYTES);
    end += EDUBAL_SIGNATURE_BYTES;
  }
  edubal_put_u32(out + end, edubal_crc32(out, end));
  return (int)total;
}

/* The structural checks (no key): length, magic, CRC, version, flags, type, payload size. */
EDUBAL_API int edubal_check(const edubal_byte_t *in, size_t len, edubal_frame_t *f) {
  size_t expected;
  int signed_;
  if (len < EDUBAL_HEADER_BYTES + EDUBAL_CRC_BYTES) return EDUBAL_ERR_LENGTH;
  if (edubal_get_u16(in) != EDUBAL_MAGIC) return EDUBAL_ERR_MAGIC;
  f->type = in[3]; f->flags = in[4]; f->robot_id = edubal_get_u16(in + 5);
  f->session = edubal_get_u32(in + 7); f->seq = edubal_get_u32(in + 11);
  f->timestamp_us = edubal_get_u64(in + 15); f->payload_len = edubal_get_u16(in + 23);
  signed_ = (f->flags & EDUBAL_FLAG_SIGNED) != 0;
  expected = EDUBAL_HEADER_BYTES + f->payload_len + (signed_ ? EDUBAL_SIGNATURE_BYTES : 0u) + EDUBAL_CRC_BYTES;
  if (f->payload_len > EDUBAL_MAX_PAYLOAD || len != expected) return EDUBAL_ERR_LENGTH;
  if (edubal_get_u32(in + len - EDUBAL_CRC_BYTES) != edubal_crc32(in, len - EDUBAL_CRC_BYTES)) return EDUBAL_ERR_CRC;
  if (in[2] != EDUBAL_VERSION) return EDUBAL_ERR_VERSION;
  if (f->flags & ~EDUBAL_FLAG_SIGNED) return EDUBAL_ERR_FLAGS;
  if (f->type < 1 || f->type > EDUBAL_MAX_TYPE) return EDUBAL_ERR_TYPE;
  if (f->payload_len != edubal_payload_size[f->type]) return EDUBAL_ERR_PAYLOAD;
  f->payload = in + EDUBAL_HEADER_BYTES;
  return EDUBAL_OK;
}

/* The tag of a checked frame against key (NULL/0: nothing to check). Constant time. */
EDUBAL_API int edubal_verify(const edubal_byte_t *in, const edubal_frame_t *f, const edubal_byte_t *key,
                             size_t key_len) {
  edubal_byte_t mac[32];
  unsigned diff = 0;
  size_t i, end = EDUBAL_HEADER_BYTES + f->payload_len;
  if (key == NULL || key_len == 0) return EDUBAL_OK;
  if (!(f->flags & EDUBAL_FLAG_SIGNED)) return EDUBAL_ERR_UNSIGNED;
  edubal_hmac_sha256(key, key_len, in, end, mac);
  for (i = 0; i < EDUBAL_SIGNATURE_BYTES; ++i) diff |= (unsigned)(mac[i] ^ in[end + i]);
  return diff ? EDUBAL_ERR_SIGNATURE : EDUBAL_OK;
}

/* The tag of a checked frame against a keyed HMAC (NULL: nothing to check). Constant time. */
EDUBAL_API int edubal_verify_key(const edubal_byte_t *in, const edubal_frame_t *f,
                                 const edubal_hmac_key_t *h) {
  edubal_byte_t mac[32];
  unsigned diff = 0;
  size_t i, end = EDUBAL_HEADER_BYTES + f->payload_len;
  if (h == NULL) return EDUBAL_OK;
  if (!(f->flags & EDUBAL_FLAG_SIGNED)) return EDUBAL_ERR_UNSIGNED;
  edubal_hmac_key_tag(h, in, end, mac);
  for (i = 0; i < EDUBAL_SIGNATURE_BYTES; ++i) diff |= (unsigned)(mac[i] ^ in[end + i]);
  return diff ? EDUBAL_ERR_SIGNATURE : EDUBAL_OK;
}

/* Decode and check a frame (same rules as the Python reference's decode_frame). */
EDUBAL_API int edubal_decode(const edubal_byte_t *in, size_t len, const edubal_byte_t *key, size_t key_len,
                             edubal_frame_t *f) {
  int r = edubal_check(in, len, f);
  return r != EDUBAL_OK ? r : edubal_verify(in, f, key, key_len);
}

/* The session key: HMAC-SHA256(key, "edubal-v2 session" | host_nonce | robot_nonce | id LE). */
EDUBAL_API void edubal_session_key(const edubal_byte_t *key, size_t key_len, const edubal_byte_t host_nonce[16],
                                   const edubal_byte_t robot_nonce[16], uint32_t session, edubal_byte_t out[32]) {
  edubal_byte_t m[17 + 2 * EDUBAL_NONCE_BYTES + 4];
  memcpy(m, "edubal-v2 session", 17);
  memcpy(m + 17, host_nonce, EDUBAL_NONCE_BYTES);
  memcpy(m + 17 + EDUBAL_NONCE_BYTES, robot_nonce, EDUBAL_NONCE_BYTES);
  edubal_put_u32(m + 17 + 2 * EDUBAL_NONCE_BYTES, session);
  edubal_hmac_sha256(key, key_len, m, sizeof m, out);
}

/* ------------------------------------------------------------------ replay window */
/* Each sequence number once, up to 63 behind the highest (RFC 4303 3.4.3); seq starts at 1. */
typedef struct { uint32_t highest; uint64_t bits; } edubal_window_t;
EDUBAL_API void edubal_window_init(edubal_window_t *w) { w->highest = 0; w->bits = 0; }
EDUBAL_API int edubal_window_check(const edubal_window_t *w, uint32_t seq) {
  uint32_t offset;
  if (seq == 0) return EDUBAL_ERR_STALE;
  if (seq > w->highest) return EDUBAL_OK;
  offset = w->highest - seq;
  if (offset >= 64u) return EDUBAL_ERR_STALE;
  return (w->bits >> offset) & 1u ? EDUBAL_ERR_DUPLICATE : EDUBAL_OK;
}
EDUBAL_API void edubal_window_accept(edubal_window_t *w, uint32_t seq) {
  if (seq > w->highest) {
    uint32_t shift = seq - w->highest;
    w->bits = shift < 64u ? (w->bits << shift) | 1u : 1u;
    w->highest = seq;
  } else {
    w->bits |= (uint64_t)1u << (w->highest - seq);
  }
}

/* ------------------------------------------------------------------ payloads */
typedef struct {
  float wheel_angle[2], accel[3], gyro[3], cell_voltage[4], motor_current[2];
  edubal_byte_t buttons, status, cells;
  uint16_t loop_time_us, loop_time_max_us;
  uint32_t ack_seq;
} edubal_telemetry_t;

EDUBAL_API void edubal_pack_telemetry(const edubal_telemetry_t *t, edubal_byte_t p[67]) {
  int i;
  for (i = 0; i < 2; ++i) edubal_put_f32(p + 4 * i, t->wheel_angle[i]);
  for (i = 0; i < 3; ++i) edubal_put_f32(p + 8 + 4 * i, t->accel[i]);
  for (i = 0; i < 3; ++i) edubal_put_f32(p + 20 + 4 * i, t->gyro[i]);
  for (i = 0; i < 4; ++i) edubal_put_f32(p + 32 + 4 * i, t->cell_voltage[i]);
  for (i = 0; i < 2; ++i) edubal_put_f32(p + 48 + 4 * i, t->motor_current[i]);
  p[56] = EDUBAL_BYTE(t->buttons); p[57] = EDUBAL_BYTE(t->status); p[58] = EDUBAL_BYTE(t->cells);
  edubal_put_u16(p + 59, t->loop_time_us); edubal_put_u16(p + 61, t->loop_time_max_us);
  edubal_put_u32(p + 63, t->ack_seq);
}
EDUBAL_API void edubal_unpack_telemetry(const edubal_byte_t p[67], edubal_telemetry_t *t) {
  int i;
  for (i = 0; i < 2; ++i) t->wheel_angle[i] = edubal_get_f32(p + 4 * i);
  for (i = 0; i < 3; ++i) t->accel[i] = edubal_get_f32(p + 8 + 4 * i);
  for (i = 0; i < 3; ++i) t->gyro[i] = edubal_get_f32(p + 20 + 4 * i);
  for (i = 0; i < 4; ++i) t->cell_voltage[i] = edubal_get_f32(p + 32 + 4 * i);
  for (i = 0; i < 2; ++i) t->motor_current[i] = edubal_get_f32(p + 48 + 4 * i);
  t->buttons = p[56]; t->status = p[57]; t->cells = p[58];
  t->loop_time_us = edubal_get_u16(p + 59); t->loop_time_max_us = edubal_get_u16(p + 61);
  t->ack_seq = edubal_get_u32(p + 63);
}
EDUBAL_API void edubal_pack_motor_command(const float voltage[2], edubal_byte_t p[8]) {
  edubal_put_f32(p, voltage[0]); edubal_put_f32(p + 4, voltage[1]);
}
EDUBAL_API void edubal_unpack_motor_command(const edubal_byte_t p[8], float voltage[2]) {
  voltage[0] = edubal_get_f32(p); voltage[1] = edubal_get_f32(p + 4);
}

/* ------------------------------------------------------------------ COBS (serial framing) */
/* Encode n bytes; out needs n + n/254 + 1 bytes; returns the length (append a 0 to frame it). */
EDUBAL_API size_t edubal_cobs_encode(const edubal_byte_t *in, size_t n, edubal_byte_t *out) {
  size_t code_at = 0, o = 1, i;
  edubal_byte_t code = 1;
  for (i = 0; i < n; ++i) {
    if (in[i] == 0) { out[code_at] = code; code_at = o++; code = 1; }
    else {
      out[o++] = in[i];
      if (++code == 0xFF) { out[code_at] = code; code_at = o++; code = 1; }
    }
  }
  out[code_at] = code;
  return o;
}
/* Decode n bytes (without the terminating 0); returns the length, or -1 if invalid. */
EDUBAL_API long edubal_cobs_decode(const edubal_byte_t *in, size_t n, edubal_byte_t *out) {
  size_t i = 0, o = 0, j, end;
  while (i < n) {
    edubal_byte_t code = in[i];
    end = i + code;
    if (code == 0 || end > n) return -1;
    for (j = i + 1; j < end; ++j) { if (in[j] == 0) return -1; out[o++] = in[j]; }
    i = end;
    if (code != 0xFF && i < n) out[o++] = 0;
  }
  return (long)o;
}

/* ------------------------------------------------------------------ robot-side command watchdog */
typedef struct { uint64_t last_command_us; uint32_t timeout_us; int fed; } edubal_watchdog_t;
EDUBAL_API void edubal_watchdog_init(edubal_watchdog_t *w, uint32_t timeout_us) {
  w->last_command_us = 0; w->timeout_us = timeout_us; w->fed = 0;
}
/* Call on every accepted MOTOR_COMMAND (loop host) or SETPOINT (loop robot), and once when an
 * ARM(1) arms: nothing else may feed it. */
EDUBAL_API void edubal_watchdog_feed(edubal_watchdog_t *w, uint64_t now_us) { w->last_command_us = now_us; w->fed = 1; }
/* Nonzero: loop host: motors to 0 and disarm (status bit 1); loop robot: references to 0. */
EDUBAL_API int edubal_watchdog_expired(const edubal_watchdog_t *w, uint64_t now_us) {
  return !w->fed || now_us - w->last_command_us > w->timeout_us;
}

/* ------------------------------------------------------------------ robot-side parameters */
/* One entry of the robot's parameter table (docs/protocol.md); writes are range-checked here
 * and applied by the firmware between two ticks (atomically at a sample boundary). */
typedef struct { uint16_t id; float low, high, value; int available; } edubal_param_t;
/* PARAM_SET: returns the PARAM_VALUE result code (0 ok, 1 unknown id, 2 out of range, 3 not
 * finite, 4 not available) and leaves the value in force in *value_out (NaN for 1 and 4). */
EDUBAL_API int edubal_param_set(edubal_param_t *table, size_t n, uint16_t id, float value,
                                float *value_out) {
  size_t i;
  uint32_t nan_bits = 0x7FC00000u;
  for (i = 0; i < n; ++i) {
    if (table[i].id != id) continue;
    if (!table[i].available) { memcpy(value_out, &nan_bits, 4); return 4; }
    *value_out = table[i].value;
    if (!(value == value) || value - value != 0.0f) return 3; /* NaN or infinite */
    if (value < table[i].low || value > table[i].high) return 2;
    table[i].value = value; *value_out = value;
    return 0;
  }
  memcpy(value_out, &nan_bits, 4);
  return 1;
}

/* ------------------------------------------------------------------ robot-side sessions */
typedef void (*edubal_random_fn)(edubal_byte_t *out, size_t n, void *user);
typedef struct {
  uint32_t id, peer; /* peer: the caller's opaque source id (address) of the host */
  edubal_hmac_key_t mac; /* the session key's HMAC state (unused without a key) */
  edubal_window_t window;
  uint32_t seq; /* our last sequence number in it */
  int used;
} edubal_session_t;

#define EDUBAL_PENDING 4
#ifndef EDUBAL_SEEN_NONCES
#define EDUBAL_SEEN_NONCES 64 /* host nonces remembered; docs/protocol.md asks for >= 32 */
#endif
/* Cookie answers have no budget (none a recording could use up): each costs two HMACs, and
 * the caller bounds the frames it reads a tick. */
#define EDUBAL_COOKIE_EPOCH_SHIFT 20 /* microseconds >> 20: 1.05 s; this or the previous epoch */

/* A token bucket as credit in microseconds: an event costs cost_us, at most burst_us saved. */
typedef struct { uint64_t credit_us, at_us, cost_us, burst_us; int started; } edubal_bucket_t;

EDUBAL_API void edubal_bucket_init(edubal_bucket_t *b, uint32_t rate, uint32_t burst) {
  b->cost_us = 1000000u / rate; b->burst_us = (uint64_t)burst * b->cost_us;
  b->credit_us = b->burst_us; b->at_us = 0; b->started = 0;
}
/* Nonzero when one event may happen at now_us (the credit brought up to it; a clock that went
 * back adds nothing). */
EDUBAL_API int edubal_bucket_ready(edubal_bucket_t *b, uint64_t now_us) {
  if (b->started) {
    uint64_t elapsed = now_us > b->at_us ? now_us - b->at_us : 0u;
    b->credit_us = elapsed >= b->burst_us - b->credit_us ? b->burst_us : b->credit_us + elapsed;
  }
  b->started = 1; b->at_us = now_us;
  return b->credit_us >= b->cost_us;
}
EDUBAL_API void edubal_bucket_take(edubal_bucket_t *b) { b->credit_us -= b->cost_us; }

typedef struct {
  uint16_t robot_id;
  edubal_byte_t loop;
  int signed_;
  edubal_hmac_key_t long_mac; /* the long-term key's HMAC state */
  const edubal_byte_t *key; size_t key_len;
  edubal_session_t current, pending[EDUBAL_PENDING];
  int next_pending;
  edubal_byte_t seen[EDUBAL_SEEN_NONCES][EDUBAL_NONCE_BYTES];
  int n_seen, next_seen;
  edubal_bucket_t offers; /* sessions offered */
  edubal_hmac_key_t cookie_mac; /* keyed with a secret drawn at the first HELLO after boot */
  int cookie_ready;
  /* signed links: the cookies of the last two epochs asked for (computed once each) */
  uint32_t cookie_epoch[2]; edubal_byte_t cookie_value[2][EDUBAL_COOKIE_BYTES]; int cookie_cached[2];
  int switched; /* set by edubal_robot_accept when a new session became the current one */
  edubal_random_fn random; void *user;
} edubal_robot_t;

/* key NULL or key_len 0: an unsigned link (no authenticity; lab use on a closed network). */
EDUBAL_API void edubal_robot_init(edubal_robot_t *r, uint16_t robot_id, const edubal_byte_t *key,
                                  size_t key_len, edubal_byte_t loop, edubal_random_fn random, void *user) {
  memset(r, 0, sizeof *r);
  r->robot_id = robot_id; r->loop = loop;
  r->signed_ = key != NULL && key_len > 0;
  r->key = r->signed_ ? key : NULL; r->key_len = r->signed_ ? key_len : 0;
  if (r->signed_) edubal_hmac_key_init(&r->long_mac, key, key_len);
  r->random = random; r->user = user;
  edubal_bucket_init(&r->offers, 20u, 5u); /* 20 sessions offered a second, a burst of 5 */
}

/* The cookie of an epoch: HMAC-SHA256(secret, "edubal-v3 cookie" | epoch u32), its first 16
 * bytes, computed once an epoch; on an unsigned link of (source, host nonce, epoch):
 * HMAC-SHA256(secret, "edubal-v3 cookie" | source u32 | host_nonce | epoch u32). The secret is
 * drawn once a boot. */
EDUBAL_API void edubal_robot_cookie(edubal_robot_t *r, uint32_t source, const edubal_byte_t *host_nonce,
                                    uint32_t epoch, edubal_byte_t out[EDUBAL_COOKIE_BYTES]) {
  static const char label[] = "edubal-v3 cookie";
  edubal_byte_t m[16 + 4 + EDUBAL_NONCE_BYTES + 4], mac[32];
  size_t i, at = 16u;
  int slot = (int)(epoch & 1u);
  if (r->signed_ && r->cookie_cached[slot] && r->cookie_epoch[slot] == epoch) {
    memcpy(out, r->cookie_value[slot], EDUBAL_COOKIE_BYTES);
    return;
  }
  if (!r->cookie_ready) {
    edubal_byte_t secret[32];
    r->random(secret, sizeof secret, r->user);
    edubal_hmac_key_init(&r->cookie_mac, secret, sizeof secret);
    r->cookie_ready = 1;
  }
  for (i = 0; i < 16u; ++i) m[i] = EDUBAL_BYTE(label[i]);
  if (!r->signed_) {
    edubal_put_u32(m + at, source);
    memcpy(m + at + 4u, host_nonce, EDUBAL_NONCE_BYTES);
    at += 4u + EDUBAL_NONCE_BYTES;
  }
  edubal_put_u32(m + at, epoch);
  edubal_hmac_key_tag(&r->cookie_mac, m, at + 4u, mac);
  memcpy(out, mac, EDUBAL_COOKIE_BYTES);
  if (r->signed_) {
    memcpy(r->cookie_value[slot], mac, EDUBAL_COOKIE_BYTES);
    r->cookie_epoch[slot] = epoch; r->cookie_cached[slot] = 1;
  }
}

/* Constant-time comparison of n bytes (nonzero when equal). */
EDUBAL_API int edubal_equal(const edubal_byte_t *a, const edubal_byte_t *b, size_t n) {
  unsigned d = 0u;
  size_t i;
  for (i = 0; i < n; ++i) d |= (unsigned)(EDUBAL_BYTE(a[i]) ^ EDUBAL_BYTE(b[i]));
  return d == 0u;
}

/* A HELLO without a cookie: after its tag, a COOKIE back to its source; nothing remembered,
 * nothing charged. */
EDUBAL_API int edubal_robot_answer_cookie(edubal_robot_t *r, const edubal_byte_t *in, uint32_t source,
                                          uint64_t now_us, edubal_frame_t *f, edubal_byte_t *reply,
                                          size_t reply_cap, int *reply_len) {
  edubal_byte_t payload[EDUBAL_NONCE_BYTES + EDUBAL_COOKIE_BYTES];
  int e = edubal_verify_key(in, f, r->signed_ ? &r->long_mac : NULL);
  if (e != EDUBAL_OK) return e;
  memcpy(payload, f->payload, EDUBAL_NONCE_BYTES);
  edubal_robot_cookie(r, source, f->payload, (uint32_t)(now_us >> EDUBAL_COOKIE_EPOCH_SHIFT),
                      payload + EDUBAL_NONCE_BYTES);
  e = edubal_encode(reply, reply_cap, EDUBAL_COOKIE, r->robot_id, 0u, 0u, now_us, payload,
                    (uint16_t)sizeof payload, r->key, r->key_len);
  if (e < 0) return e;
  *reply_len = e;
  return EDUBAL_HANDSHAKE;
}

EDUBAL_API int edubal_robot_hello(edubal_robot_t *r, const edubal_byte_t *in, size_t len, uint32_t source,
                                  uint64_t now_us, edubal_frame_t *f, edubal_byte_t *reply,
                                  size_t reply_cap, int *reply_len) {
  static const edubal_byte_t no_cookie[EDUBAL_COOKIE_BYTES] = {0};
  edubal_byte_t payload[2 * EDUBAL_NONCE_BYTES + 1], id_bytes[4], cookie[EDUBAL_COOKIE_BYTES];
  edubal_session_t *p;
  int e, i, taken, tries = 0;
  uint32_t epoch = (uint32_t)(now_us >> EDUBAL_COOKIE_EPOCH_SHIFT);
  e = edubal_check(in, len, f);
  if (e != EDUBAL_OK) return e;
  if (f->type != EDUBAL_HELLO) return EDUBAL_ERR_SESSION;
  if (reply_cap < EDUBAL_MAX_FRAME) return EDUBAL_ERR_CAPACITY;
  if (memcmp(f->payload + EDUBAL_NONCE_BYTES, no_cookie, EDUBAL_COOKIE_BYTES) == 0)
    return edubal_robot_answer_cookie(r, in, source, now_us, f, reply, reply_cap, reply_len);
  for (i = 0; i < r->n_seen; ++i) /* a known nonce: comparisons, before any HMAC */
    if (memcmp(r->seen[i], f->payload, EDUBAL_NONCE_BYTES) == 0) return EDUBAL_ERR_REPLAY;
  /* a cookie of this epoch or the previous one for this nonce (and source, unsigned), or nothing */
  edubal_robot_cookie(r, source, f->payload, epoch, cookie);
  if (!edubal_equal(cookie, f->payload + EDUBAL_NONCE_BYTES, EDUBAL_COOKIE_BYTES)) {
    edubal_robot_cookie(r, source, f->payload, epoch - 1u, cookie);
    if (!edubal_equal(cookie, f->payload + EDUBAL_NONCE_BYTES, EDUBAL_COOKIE_BYTES)) return EDUBAL_ERR_COOKIE;
  }
  e = edubal_verify_key(in, f, r->signed_ ? &r->long_mac : NULL);
  if (e != EDUBAL_OK) return e;
  /* remembered once its tag checks out, offered or not: a copy is a replay either way */
  memcpy(r->seen[r->next_seen], f->payload, EDUBAL_NONCE_BYTES);
  r->next_seen = (r->next_seen + 1) % EDUBAL_SEEN_NONCES;
  if (r->n_seen < EDUBAL_SEEN_NONCES) r->n_seen++;
  if (!edubal_bucket_ready(&r->offers, now_us)) return EDUBAL_ERR_RATE;
  edubal_bucket_take(&r->offers);
  p = &r->pending[r->next_pending];
  memset(p, 0, sizeof *p);
  memcpy(payload, f->payload, EDUBAL_NONCE_BYTES);
  r->random(payload + EDUBAL_NONCE_BYTES, EDUBAL_NONCE_BYTES, r->user);
  payload[2 * EDUBAL_NONCE_BYTES] = r->loop;
  do { /* a fresh, unused, nonzero id; a random source that keeps repeating is refused */
    if (++tries > 8) { p->used = 0; return EDUBAL_ERR_RATE; }
    r->random(id_bytes, 4, r->user);
    p->id = edubal_get_u32(id_bytes);
    taken = p->id == 0 || (r->current.used && r->current.id == p->id);
    for (i = 0; i < EDUBAL_PENDING; ++i)
      if (i != r->next_pending && r->pending[i].used && r->pending[i].id == p->id) taken = 1;
  } while (taken);
  if (r->signed_) {
    edubal_byte_t sk[32];
    edubal_session_key(r->key, r->key_len, payload, payload + EDUBAL_NONCE_BYTES, p->id, sk);
    edubal_hmac_key_init(&p->mac, sk, 32);
  }
  p->peer = source; /* unsigned links: only this address may take the offer */
  p->used = 1;
  r->next_pending = (r->next_pending + 1) % EDUBAL_PENDING;
  e = edubal_encode(reply, reply_cap, EDUBAL_WELCOME, r->robot_id, p->id, 0, now_us, payload,
                    (uint16_t)sizeof payload, r->key, r->key_len);
  if (e < 0) return e;
  *reply_len = e;
  return EDUBAL_HANDSHAKE;
}

/* Handle one datagram from source (an opaque id of its address). EDUBAL_OK: f is an accepted
 * frame of the current session (r->switched: it made a new session current; forget the old
 * session's commands: in loop host disarm until an ARM(1) of the new one); EDUBAL_HANDSHAKE:
 * a HELLO was answered, reply[*reply_len] (a COOKIE or a WELCOME; reply_cap >= EDUBAL_MAX_FRAME) goes to
 * source; negative: drop for that reason. Cheap checks first: size, magic, version, robot id,
 * session id; then CRC and structure; then the replay window; the HMAC last. */
EDUBAL_API int edubal_robot_accept(edubal_robot_t *r, const edubal_byte_t *in, size_t len, uint32_t source,
                                   uint64_t now_us, edubal_frame_t *f, edubal_byte_t *reply,
                                   size_t reply_cap, int *reply_len) {
  uint32_t sid;
  int e, i;
  edubal_session_t *s = NULL;
  int is_pending = 0;
  *reply_len = 0;
  r->switched = 0;
  if (len < EDUBAL_HEADER_BYTES + EDUBAL_CRC_BYTES || len > EDUBAL_MAX_FRAME) return EDUBAL_ERR_LENGTH;
  if (in[0] != 0xEDu || in[1] != 0xBAu) return EDUBAL_ERR_MAGIC;
  if (in[2] != EDUBAL_VERSION) return EDUBAL_ERR_VERSION;
  if (edubal_get_u16(in + 5) != r->robot_id) return EDUBAL_ERR_ROBOT_ID;
  sid = edubal_get_u32(in + 7);
  if (sid == 0) return edubal_robot_hello(r, in, len, source, now_us, f, reply, reply_cap, reply_len);
  if (r->current.used && r->current.id == sid) s = &r->current;
  for (i = 0; s == NULL && i < EDUBAL_PENDING; ++i)
    if (r->pending[i].used && r->pending[i].id == sid) { s = &r->pending[i]; is_pending = 1; }
  if (s == NULL) return EDUBAL_ERR_SESSION;
  e = edubal_check(in, len, f);
  if (e != EDUBAL_OK) return e;
  if (!r->signed_ && source != s->peer) return EDUBAL_ERR_SOURCE;
  e = edubal_window_check(&s->window, f->seq);
  if (e != EDUBAL_OK) return e;
  e = edubal_verify_key(in, f, r->signed_ ? &s->mac : NULL);
  if (e != EDUBAL_OK) return e;
  edubal_window_accept(&s->window, f->seq);
  if (is_pending) {  /* proof of the key: this is the session now, its source the host */
    r->current = *s;
    r->current.peer = source;
    for (i = 0; i < EDUBAL_PENDING; ++i) r->pending[i].used = 0;
    r->switched = 1;
  }
  return EDUBAL_OK;
}

/* Encode a frame of the current session (the next sequence number). */
EDUBAL_API int edubal_robot_encode(edubal_robot_t *r, edubal_byte_t *out, size_t cap, edubal_byte_t type,
                                   uint64_t now_us, const edubal_byte_t *payload, uint16_t n) {
  edubal_byte_t mac[32];
  int total;
  size_t end = EDUBAL_HEADER_BYTES + n;
  if (!r->current.used || r->current.seq == 0xFFFFFFFFu) return EDUBAL_ERR_SESSION;
  if (n > EDUBAL_MAX_PAYLOAD) return EDUBAL_ERR_PAYLOAD;
  if (cap < end + (r->signed_ ? EDUBAL_SIGNATURE_BYTES : 0u) + EDUBAL_CRC_BYTES) return EDUBAL_ERR_CAPACITY;
  total = edubal_encode(out, cap, type, r->robot_id, r->current.id, r->current.seq + 1u, now_us,
                        payload, n, NULL, 0);
  if (total < 0) return total;
  r->current.seq++;
  if (!r->signed_) return total;
  out[4] = EDUBAL_FLAG_SIGNED;
  edubal_hmac_key_tag(&r->current.mac, out, end, mac);
  memcpy(out + end, mac, EDUBAL_SIGNATURE_BYTES);
  edubal_put_u32(out + end + EDUBAL_SIGNATURE_BYTES, edubal_crc32(out, end + EDUBAL_SIGNATURE_BYTES));
  return total + (int)EDUBAL_SIGNATURE_BYTES;
}

#endif /* EDUBAL_PROTOCOL_H */
