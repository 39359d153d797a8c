/*
 * edubal_protocol.h - EduBal wire protocol v1, header-only C99 (robot side and tools).
 *
 * Normative description: docs/protocol.md. Frames are little-endian:
 *   magic u16 (0xBAED) | version u8 | type u8 | flags u8 | robot_id u16 | seq u32 |
 *   timestamp_us u64 | payload_len u16 | payload | [signature 8, flags bit 0] | crc32 u32
 * The signature is HMAC-SHA256(key, header + payload) truncated to 8 bytes; the CRC-32
 * (IEEE 802.3, reflected, init and xorout 0xFFFFFFFF) covers every byte before it.
 *
 * No allocation, no globals, no dependencies beyond <stdint.h>/<string.h>: usable from a
 * Simulink MATLAB Function block (coder.cinclude) or plain firmware C. Define
 * EDUBAL_PROTOCOL_STATIC to make every function static.
 *
 * Robot-side safety rule (docs/protocol.md): stop the motors when no valid MOTOR_COMMAND
 * (or HEARTBEAT while armed in on-board mode) arrived for command_timeout_ms; see
 * edubal_watchdog_*.
 */
#ifndef EDUBAL_PROTOCOL_H
#define EDUBAL_PROTOCOL_H

#include <stddef.h>
#include <stdint.h>
#include <string.h>

#ifdef EDUBAL_PROTOCOL_STATIC
#define EDUBAL_API static
#else
#define EDUBAL_API static inline
#endif

#define EDUBAL_MAGIC 0xBAEDu
#define EDUBAL_VERSION 1u
#define EDUBAL_HEADER_BYTES 21u
#define EDUBAL_SIGNATURE_BYTES 8u
#define EDUBAL_CRC_BYTES 4u
#define EDUBAL_MAX_PAYLOAD 255u
#define EDUBAL_MAX_FRAME (EDUBAL_HEADER_BYTES + EDUBAL_MAX_PAYLOAD + EDUBAL_SIGNATURE_BYTES + EDUBAL_CRC_BYTES)
#define EDUBAL_FLAG_SIGNED 0x01u

enum edubal_msg_type {
  EDUBAL_TELEMETRY = 1, EDUBAL_MOTOR_COMMAND = 2, EDUBAL_SETPOINT = 3, EDUBAL_PARAM_SET = 4,
  EDUBAL_PARAM_GET = 5, EDUBAL_PARAM_VALUE = 6, EDUBAL_HEARTBEAT = 7, EDUBAL_ARM = 8
};

/* Decoder results (negative: the frame must be dropped, counted by reason). */
enum edubal_error {
  EDUBAL_OK = 0, EDUBAL_ERR_LENGTH = -1, EDUBAL_ERR_MAGIC = -2, EDUBAL_ERR_CRC = -3,
  EDUBAL_ERR_VERSION = -4, EDUBAL_ERR_FLAGS = -5, EDUBAL_ERR_UNSIGNED = -6,
  EDUBAL_ERR_SIGNATURE = -7, EDUBAL_ERR_TYPE = -8, EDUBAL_ERR_PAYLOAD = -9,
  EDUBAL_ERR_CAPACITY = -10
};

typedef struct {
  uint8_t type, flags;
  uint16_t robot_id;
  uint32_t seq;
  uint64_t timestamp_us;
  uint16_t payload_len;
  const uint8_t *payload; /* points into the decoded buffer */
} edubal_frame_t;

/* Payload sizes by message type (index = type). */
static const uint8_t edubal_payload_size[9] = {0, 67, 8, 13, 6, 2, 7, 8, 1};

/* ------------------------------------------------------------------ little-endian helpers */
EDUBAL_API void edubal_put_u16(uint8_t *p, uint16_t v) { p[0] = (uint8_t)v; p[1] = (uint8_t)(v >> 8); }
EDUBAL_API void edubal_put_u32(uint8_t *p, uint32_t v) {
  p[0] = (uint8_t)v; p[1] = (uint8_t)(v >> 8); p[2] = (uint8_t)(v >> 16); p[3] = (uint8_t)(v >> 24);
}
EDUBAL_API void edubal_put_u64(uint8_t *p, uint64_t v) {
  edubal_put_u32(p, (uint32_t)v); edubal_put_u32(p + 4, (uint32_t)(v >> 32));
}
EDUBAL_API uint16_t edubal_get_u16(const uint8_t *p) { return (uint16_t)(p[0] | (p[1] << 8)); }
EDUBAL_API uint32_t edubal_get_u32(const uint8_t *p) {
  return (uint32_t)p[0] | ((uint32_t)p[1] << 8) | ((uint32_t)p[2] << 16) | ((uint32_t)p[3] << 24);
}
EDUBAL_API uint64_t edubal_get_u64(const uint8_t *p) {
  return (uint64_t)edubal_get_u32(p) | ((uint64_t)edubal_get_u32(p + 4) << 32);
}
EDUBAL_API void edubal_put_f32(uint8_t *p, float f) { uint32_t u; memcpy(&u, &f, 4); edubal_put_u32(p, u); }
EDUBAL_API float edubal_get_f32(const uint8_t *p) { uint32_t u = edubal_get_u32(p); float f; memcpy(&f, &u, 4); return f; }

/* ------------------------------------------------------------------ CRC-32 (IEEE) */
EDUBAL_API uint32_t edubal_crc32(const uint8_t *data, size_t n) {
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
typedef struct { uint32_t h[8]; uint8_t buf[64]; uint64_t len; size_t fill; } edubal_sha256_t;

#define EDUBAL_ROR(x, n) (((x) >> (n)) | ((x) << (32 - (n))))
EDUBAL_API void edubal_sha256_block(edubal_sha256_t *s, const uint8_t *b) {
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
EDUBAL_API void edubal_sha256_update(edubal_sha256_t *s, const uint8_t *data, size_t n) {
  size_t i;
  for (i = 0; i < n; ++i) {
    s->buf[s->fill++] = data[i];
    if (s->fill == 64) { edubal_sha256_block(s, s->buf); s->fill = 0; }
  }
  s->len += (uint64_t)n * 8u;
}
EDUBAL_API void edubal_sha256_final(edubal_sha256_t *s, uint8_t out[32]) {
  uint64_t len = s->len;
  uint8_t pad = 0x80, zero = 0, lenb[8];
  int i;
  edubal_sha256_update(s, &pad, 1);
  while (s->fill != 56) edubal_sha256_update(s, &zero, 1);
  for (i = 0; i < 8; ++i) lenb[i] = (uint8_t)(len >> (56 - 8 * i));
  edubal_sha256_update(s, lenb, 8);
  for (i = 0; i < 8; ++i) {
    out[4 * i] = (uint8_t)(s->h[i] >> 24); out[4 * i + 1] = (uint8_t)(s->h[i] >> 16);
    out[4 * i + 2] = (uint8_t)(s->h[i] >> 8); out[4 * i + 3] = (uint8_t)s->h[i];
  }
}
EDUBAL_API void edubal_hmac_sha256(const uint8_t *key, size_t key_len, const uint8_t *data, size_t n,
                                   uint8_t out[32]) {
  uint8_t k[64], pad[64], inner[32];
  edubal_sha256_t s;
  size_t i;
  memset(k, 0, 64);
  if (key_len > 64) { edubal_sha256_init(&s); edubal_sha256_update(&s, key, key_len); edubal_sha256_final(&s, k); }
  else if (key_len) memcpy(k, key, key_len);
  for (i = 0; i < 64; ++i) pad[i] = k[i] ^ 0x36u;
  edubal_sha256_init(&s); edubal_sha256_update(&s, pad, 64); edubal_sha256_update(&s, data, n);
  edubal_sha256_final(&s, inner);
  for (i = 0; i < 64; ++i) pad[i] = k[i] ^ 0x5cu;
  edubal_sha256_init(&s); edubal_sha256_update(&s, pad, 64); edubal_sha256_update(&s, inner, 32);
  edubal_sha256_final(&s, out);
}

/* ------------------------------------------------------------------ frames */
/* Encode a frame into out[cap]; key NULL or key_len 0: unsigned. Returns the length or an error. */
EDUBAL_API int edubal_encode(uint8_t *out, size_t cap, uint8_t type, uint16_t robot_id, uint32_t seq,
                             uint64_t timestamp_us, const uint8_t *payload, uint16_t n,
                             const uint8_t *key, size_t key_len) {
  int signed_ = key != NULL && key_len > 0;
  size_t total = EDUBAL_HEADER_BYTES + n + (signed_ ? EDUBAL_SIGNATURE_BYTES : 0u) + EDUBAL_CRC_BYTES;
  size_t end = EDUBAL_HEADER_BYTES + n;
  if (n > EDUBAL_MAX_PAYLOAD) return EDUBAL_ERR_PAYLOAD;
  if (cap < total) return EDUBAL_ERR_CAPACITY;
  edubal_put_u16(out, (uint16_t)EDUBAL_MAGIC);
  out[2] = EDUBAL_VERSION; out[3] = type; out[4] = signed_ ? EDUBAL_FLAG_SIGNED : 0u;
  edubal_put_u16(out + 5, robot_id); edubal_put_u32(out + 7, seq);
  edubal_put_u64(out + 11, timestamp_us); edubal_put_u16(out + 19, n);
  if (n) memcpy(out + EDUBAL_HEADER_BYTES, payload, n);
  if (signed_) {
    uint8_t mac[32];
    edubal_hmac_sha256(key, key_len, out, end, mac);
    memcpy(out + end, mac, EDUBAL_SIGNATURE_BYTES);
    end += EDUBAL_SIGNATURE_BYTES;
  }
  edubal_put_u32(out + end, edubal_crc32(out, end));
  return (int)total;
}

/* Decode and check a frame (same rules and order as the Python reference). */
EDUBAL_API int edubal_decode(const uint8_t *in, size_t len, const uint8_t *key, size_t key_len,
                             edubal_frame_t *f) {
  size_t expected, end;
  int signed_;
  if (len < EDUBAL_HEADER_BYTES + EDUBAL_CRC_BYTES) return EDUBAL_ERR_LENGTH;
  if (edubal_get_u16(in) != EDUBAL_MAGIC) return EDUBAL_ERR_MAGIC;
  f->type = in[3]; f->flags = in[4]; f->robot_id = edubal_get_u16(in + 5);
  f->seq = edubal_get_u32(in + 7); f->timestamp_us = edubal_get_u64(in + 11);
  f->payload_len = edubal_get_u16(in + 19);
  signed_ = (f->flags & EDUBAL_FLAG_SIGNED) != 0;
  expected = EDUBAL_HEADER_BYTES + f->payload_len + (signed_ ? EDUBAL_SIGNATURE_BYTES : 0u) + EDUBAL_CRC_BYTES;
  if (f->payload_len > EDUBAL_MAX_PAYLOAD || len != expected) return EDUBAL_ERR_LENGTH;
  if (edubal_get_u32(in + len - EDUBAL_CRC_BYTES) != edubal_crc32(in, len - EDUBAL_CRC_BYTES)) return EDUBAL_ERR_CRC;
  if (in[2] != EDUBAL_VERSION) return EDUBAL_ERR_VERSION;
  if (f->flags & ~EDUBAL_FLAG_SIGNED) return EDUBAL_ERR_FLAGS;
  end = EDUBAL_HEADER_BYTES + f->payload_len;
  if (key != NULL && key_len > 0) {
    uint8_t mac[32];
    unsigned diff = 0;
    size_t i;
    if (!signed_) return EDUBAL_ERR_UNSIGNED;
    edubal_hmac_sha256(key, key_len, in, end, mac);
    for (i = 0; i < EDUBAL_SIGNATURE_BYTES; ++i) diff |= (unsigned)(mac[i] ^ in[end + i]);
    if (diff) return EDUBAL_ERR_SIGNATURE;
  }
  if (f->type < 1 || f->type > 8) return EDUBAL_ERR_TYPE;
  if (f->payload_len != edubal_payload_size[f->type]) return EDUBAL_ERR_PAYLOAD;
  f->payload = in + EDUBAL_HEADER_BYTES;
  return EDUBAL_OK;
}

/* Is seq newer than last (32-bit serial-number arithmetic)? Drop frames that are not. */
EDUBAL_API int edubal_seq_newer(uint32_t seq, uint32_t last) {
  uint32_t d = seq - last;
  return d != 0 && d < 0x80000000u;
}

/* ------------------------------------------------------------------ payloads */
typedef struct {
  float wheel_angle[2], accel[3], gyro[3], cell_voltage[4], motor_current[2];
  uint8_t buttons, status, cells;
  uint16_t loop_time_us, loop_time_max_us;
  uint32_t ack_seq;
} edubal_telemetry_t;

EDUBAL_API void edubal_pack_telemetry(const edubal_telemetry_t *t, uint8_t p[67]) {
  int i;
  for (i = 0; i < 2; ++i) edubal_put_f32(p + 4 * i, t->wheel_angle[i]);
  for (i = 0; i < 3; ++i) edubal_put_f32(p + 8 + 4 * i, t->accel[i]);
  for (i = 0; i < 3; ++i) edubal_put_f32(p + 20 + 4 * i, t->gyro[i]);
  for (i = 0; i < 4; ++i) edubal_put_f32(p + 32 + 4 * i, t->cell_voltage[i]);
  for (i = 0; i < 2; ++i) edubal_put_f32(p + 48 + 4 * i, t->motor_current[i]);
  p[56] = t->buttons; p[57] = t->status; p[58] = t->cells;
  edubal_put_u16(p + 59, t->loop_time_us); edubal_put_u16(p + 61, t->loop_time_max_us);
  edubal_put_u32(p + 63, t->ack_seq);
}
EDUBAL_API void edubal_unpack_telemetry(const uint8_t p[67], edubal_telemetry_t *t) {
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
EDUBAL_API void edubal_pack_motor_command(const float voltage[2], uint8_t p[8]) {
  edubal_put_f32(p, voltage[0]); edubal_put_f32(p + 4, voltage[1]);
}
EDUBAL_API void edubal_unpack_motor_command(const uint8_t p[8], float voltage[2]) {
  voltage[0] = edubal_get_f32(p); voltage[1] = edubal_get_f32(p + 4);
}

/* ------------------------------------------------------------------ COBS (serial framing) */
/* Encode n bytes; out needs n + n/254 + 1 bytes; returns the length (append a 0 to frame it). */
EDUBAL_API size_t edubal_cobs_encode(const uint8_t *in, size_t n, uint8_t *out) {
  size_t code_at = 0, o = 1, i;
  uint8_t code = 1;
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
EDUBAL_API long edubal_cobs_decode(const uint8_t *in, size_t n, uint8_t *out) {
  size_t i = 0, o = 0, j, end;
  while (i < n) {
    uint8_t code = in[i];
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
/* Call on every accepted MOTOR_COMMAND. */
EDUBAL_API void edubal_watchdog_feed(edubal_watchdog_t *w, uint64_t now_us) { w->last_command_us = now_us; w->fed = 1; }
/* Nonzero: set both motor voltages to 0 (and report EDUBAL status bit 1). */
EDUBAL_API int edubal_watchdog_expired(const edubal_watchdog_t *w, uint64_t now_us) {
  return !w->fed || now_us - w->last_command_us > w->timeout_us;
}

#endif /* EDUBAL_PROTOCOL_H */
