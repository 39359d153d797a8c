/* edubal_link.c - the robot side of the link (see edubal_link.h). */
#include "edubal_link.h"

#include <math.h>
#include <string.h>

#include "edubal_app.h"
#include "edubal_hal.h"

#define DEG_PER_RAD 57.295779513082320876798f
#define RAD_PER_DEG 0.017453292519943295769237f
#define READ_CHUNK 256

static void link_random(edubal_byte_t *out, size_t n, void *user) {
  edubal_link_t *link = (edubal_link_t *)user;
  size_t i;
  uint32_t bits = 0u;
  for (i = 0; i < n; ++i) {
    if (i % 4u == 0u) bits = edubal_hal_random(link->hal);
    out[i] = EDUBAL_BYTE(bits >> (8u * (uint32_t)(i % 4u)));
  }
}

int32_t edubal_link_init(edubal_link_t *link, uint16_t robot_id, const edubal_byte_t *key,
                         size_t key_len, void *hal, float command_timeout_ms,
                         float telemetry_period_us, float voltage_limit) {
  memset(link, 0, sizeof *link);
  if (key_len > EDUBAL_LINK_MAX_KEY) return -1;
  if (key != NULL && key_len > 0u && key_len < EDUBAL_MIN_KEY_BYTES) return -3;
  if (!(command_timeout_ms >= 5.0f && command_timeout_ms <= 1000.0f) ||
      !(telemetry_period_us >= 1000.0f && telemetry_period_us <= 100000.0f) ||
      !(voltage_limit >= 0.0f && voltage_limit <= 12.0f))
    return -2; /* NaN fails every comparison */
  if (key != NULL && key_len > 0u) memcpy(link->key, key, key_len);
  link->key_len = key != NULL ? key_len : 0u;
  link->hal = hal;
  edubal_robot_init(&link->robot, robot_id, link->key_len ? link->key : NULL, link->key_len,
                    EDUBAL_LOOP_ROBOT, link_random, link);
  link->command_timeout_ms = command_timeout_ms;
  link->telemetry_period_us = telemetry_period_us;
  link->voltage_limit = voltage_limit;
  edubal_bucket_init(&link->cookies_out, EDUBAL_LINK_COOKIES_RATE, EDUBAL_LINK_COOKIES_BURST);
  edubal_bucket_init(&link->cookies_new, EDUBAL_LINK_NEW_COOKIES_RATE, 2u);
  return 0;
}

uint32_t edubal_link_status(const edubal_link_t *link) {
  return (link->armed ? EDUBAL_STATUS_ARMED : 0u) |
         (link->timed_out ? EDUBAL_STATUS_COMMAND_TIMEOUT : 0u) |
         (link->host_lost ? EDUBAL_STATUS_HOST_LOST : 0u);
}

/* ------------------------------------------------------------ the bridge's framing */
/* Send one datagram to the bridge's peer `tag`: COBS of {tag | datagram}, then a 0, whole or
 * not at all (counted); `reserve`: bytes of the line to leave free (telemetry leaves room
 * for a reply). */
static void bridge_send(edubal_link_t *link, uint32_t tag, const edubal_byte_t *data, int32_t n,
                        int32_t reserve) {
  edubal_byte_t plain[EDUBAL_LINK_BRIDGE_FRAME], coded[EDUBAL_LINK_COBS_FRAME];
  uint32_t wire[EDUBAL_LINK_COBS_FRAME];
  size_t m, i;
  if (n <= 0 || (size_t)n > EDUBAL_MAX_FRAME) return;
  edubal_put_u32(plain, tag);
  memcpy(plain + EDUBAL_LINK_TAG_BYTES, data, (size_t)n);
  m = edubal_cobs_encode(plain, EDUBAL_LINK_TAG_BYTES + (size_t)n, coded);
  for (i = 0; i < m; ++i) wire[i] = (uint32_t)coded[i] & 0xFFu;
  wire[m] = 0u;
  if (edubal_hal_serial_room(link->hal) < (int32_t)(m + 1u) + reserve ||
      edubal_hal_serial_write(link->hal, wire, (int32_t)(m + 1u)) != (int32_t)(m + 1u))
    link->tx_dropped++;
}

/* Room a STATE leaves on the line for a reply (a PARAM_VALUE or HEARTBEAT frame, coded). */
#define REPLY_RESERVE 64

/* The session's next frame of `type` to its host. */
static void link_send(edubal_link_t *link, int32_t type, const edubal_byte_t *payload,
                      uint16_t n) {
  edubal_byte_t frame[EDUBAL_MAX_FRAME];
  const int32_t reserve = type == EDUBAL_STATE ? REPLY_RESERVE : 0;
  int total;
  if (type == EDUBAL_STATE && edubal_hal_serial_room(link->hal) <
                                  (int32_t)(EDUBAL_LINK_COBS_FRAME + REPLY_RESERVE)) {
    link->tx_dropped++; /* the line is busy: this STATE is skipped, its sequence number kept */
    return;
  }
  total = edubal_robot_encode(&link->robot, frame, sizeof frame, (edubal_byte_t)type,
                              link->now_us, payload, n);
  if (total > 0) bridge_send(link, link->robot.current.peer, frame, total, reserve);
}

static void count_drop(edubal_link_t *link, int result) {
  const int32_t reason = result < 0 ? -result : 0;
  if (reason < EDUBAL_LINK_DROP_REASONS) link->dropped[reason]++;
}

/* ----------------------------------------------------------------------- parameters */
static int32_t gain_count(const edubal_fw_config_t *c) {
  /* a static row on y (u = -K y): only then is D alone the whole law */
  return c->law == EDUBAL_LAW_LTI && c->law_states == 0 && c->law_inputs == 4 ? 4 : 0;
}

/* (result, value in force) of reading parameter id: 0 read, 1 unknown, 4 not available. */
static int32_t param_get(const edubal_link_t *link, const edubal_app_t *app, uint32_t id,
                         float *value) {
  const edubal_fw_config_t *c = &app->config;
  *value = NAN;
  switch (id) {
    case EDUBAL_P_COMMAND_TIMEOUT_MS: *value = link->command_timeout_ms; return 0;
    case EDUBAL_P_TELEMETRY_PERIOD_US: *value = link->telemetry_period_us; return 0;
    case EDUBAL_P_VOLTAGE_LIMIT: *value = link->voltage_limit; return 0;
    case EDUBAL_P_PI_KP: *value = (float)c->pi_kp; return 0;
    case EDUBAL_P_PI_KI: *value = (float)c->pi_ki; return 0;
    case EDUBAL_P_COMPLEMENTARY_T:
      if (c->estimator != EDUBAL_TILT_COMPLEMENTARY) return 4;
      /* a = T / (T + h): T = a h / (1 - a) */
      *value = (float)(c->tilt_blend * c->tilt_h / (EDUBAL_R(1.0) - c->tilt_blend));
      return 0;
    case EDUBAL_P_THETA_MIN_DEG: *value = (float)c->supervisor.theta_min * DEG_PER_RAD; return 0;
    case EDUBAL_P_THETA_MAX_DEG: *value = (float)c->supervisor.theta_max * DEG_PER_RAD; return 0;
    case EDUBAL_P_SLIP_THRESHOLD: *value = (float)c->supervisor.slip_threshold; return 0;
    default: break;
  }
  if (id >= EDUBAL_P_GAIN_BASE && id < EDUBAL_P_GAIN_BASE + EDUBAL_P_GAINS) {
    if ((int32_t)(id - EDUBAL_P_GAIN_BASE) >= gain_count(c)) return 4;
    *value = -(float)c->law_d[id - EDUBAL_P_GAIN_BASE];
    return 0;
  }
  if (id >= EDUBAL_P_SPEC_HASH && id < EDUBAL_P_SPEC_HASH + 4u) {
    const uint32_t word = id < EDUBAL_P_SPEC_HASH + 2u ? c->spec_hash_hi : c->spec_hash_lo;
    *value = (float)((id - EDUBAL_P_SPEC_HASH) % 2u == 0u ? word >> 16 : word & 0xFFFFu);
    return 0;
  }
  if (id == EDUBAL_P_RETUNED) {
    *value = (float)(link->firmware_writes > 16777216u ? 16777216u : link->firmware_writes);
    return 0;
  }
  return 1;
}

/* A write, checked here, applied to the running configuration at this sample boundary:
 * 0 applied, 1 unknown, 2 out of range, 3 not finite, 4 not available (read only). */
static int32_t param_set(edubal_link_t *link, edubal_app_t *app, uint32_t id, float value,
                         float *in_force) {
  edubal_fw_config_t *c = &app->config;
  float low = 0.0f, high = 0.0f;
  const int32_t known = param_get(link, app, id, in_force);
  if (known != 0) return known;
  if ((id >= EDUBAL_P_SPEC_HASH && id < EDUBAL_P_SPEC_HASH + 4u) || id == EDUBAL_P_RETUNED) {
    *in_force = NAN; /* read only: as the protocol answers an unavailable id */
    return 4;
  }
  if (!isfinite(value)) return 3;
  switch (id) { /* the ranges of edubal_drake.hardware.robot_params */
    case EDUBAL_P_COMMAND_TIMEOUT_MS: low = 5.0f; high = 1000.0f; break;
    case EDUBAL_P_TELEMETRY_PERIOD_US: low = 1000.0f; high = 100000.0f; break;
    case EDUBAL_P_VOLTAGE_LIMIT: low = 0.0f; high = fminf(12.0f, (float)c->voltage_limit); break;
    case EDUBAL_P_PI_KP: low = 0.0f; high = 100.0f; break;
    case EDUBAL_P_PI_KI: low = 0.0f; high = 1.0e4f; break;
    case EDUBAL_P_COMPLEMENTARY_T: low = 1e-3f; high = 10.0f; break;
    case EDUBAL_P_THETA_MIN_DEG:
    case EDUBAL_P_THETA_MAX_DEG: low = -90.0f; high = 90.0f; break;
    case EDUBAL_P_SLIP_THRESHOLD: low = 0.1f; high = 100.0f; break;
    default: low = -1.0e6f; high = 1.0e6f; break; /* the gains */
  }
  if (value < low || value > high) return 2;
  switch (id) {
    case EDUBAL_P_COMMAND_TIMEOUT_MS: link->command_timeout_ms = value; break;
    case EDUBAL_P_TELEMETRY_PERIOD_US: link->telemetry_period_us = value; break;
    case EDUBAL_P_VOLTAGE_LIMIT: link->voltage_limit = value; break;
    case EDUBAL_P_PI_KP: c->pi_kp = (edubal_real)value; break;
    case EDUBAL_P_PI_KI: c->pi_ki = (edubal_real)value; break;
    case EDUBAL_P_COMPLEMENTARY_T:
      c->tilt_blend = (edubal_real)value / ((edubal_real)value + c->tilt_h);
      break;
    case EDUBAL_P_THETA_MIN_DEG:
    case EDUBAL_P_THETA_MAX_DEG: {
      const edubal_real rad = (edubal_real)(value * RAD_PER_DEG);
      /* the equilibrium tilt must stay inside the limits (Params' own rule) */
      const edubal_real lo = id == EDUBAL_P_THETA_MIN_DEG ? rad : c->supervisor.theta_min;
      const edubal_real hi = id == EDUBAL_P_THETA_MAX_DEG ? rad : c->supervisor.theta_max;
      if (!(lo < c->supervisor.theta_eq && c->supervisor.theta_eq < hi)) return 2;
      c->supervisor.theta_min = lo;
      c->supervisor.theta_max = hi;
      break;
    }
    case EDUBAL_P_SLIP_THRESHOLD: c->supervisor.slip_threshold = (edubal_real)value; break;
    default: c->law_d[id - EDUBAL_P_GAIN_BASE] = -(edubal_real)value; break;
  }
  link->param_writes++;
  if (id >= EDUBAL_P_GAIN_BASE) link->firmware_writes++; /* not the exported configuration now */
  (void)param_get(link, app, id, in_force);
  return 0;
}

/* ------------------------------------------------------------------ the messages */
static void new_session(edubal_link_t *link) {
  /* another host (or the same after a restart): nothing of the old session's commands stays;
   * the firmware on board keeps balancing, references at zero */
  int32_t i;
  link->command_seq = 0u;
  link->arm_seq = 0u;
  for (i = 0; i < 4; ++i) link->setpoint[i] = EDUBAL_R(0.0);
  if (link->armed) {
    link->last_command_us = link->now_us;
    link->commanded = 1;
  }
  link->sessions++;
}

static void handle(edubal_link_t *link, edubal_app_t *app, const edubal_frame_t *f) {
  edubal_byte_t reply[16];
  int32_t i;
  switch (f->type) {
    case EDUBAL_SETPOINT:
      link->setpoints++;
      if (f->seq > link->command_seq) { /* a reordered older setpoint changes nothing */
        link->command_seq = f->seq;
        link->last_command_us = link->now_us;
        link->commanded = 1;
        link->host_lost = 0;
        for (i = 0; i < 4; ++i) {
          const float v = edubal_get_f32(f->payload + 4 * i);
          link->setpoint[i] = isfinite(v) ? (edubal_real)v : EDUBAL_R(0.0);
        }
      }
      break;
    case EDUBAL_ARM: {
      const int32_t arm = f->payload[0] != 0u;
      if (f->seq <= link->arm_seq) break; /* older than the ARM in force (held back): ignored */
      link->arm_seq = f->seq;
      if (arm && !link->armed) { /* arming starts one command-timeout window */
        link->last_command_us = link->now_us;
        link->commanded = 1;
      }
      link->armed = arm;
      link->ever_armed |= arm;
      link->timed_out = 0;
      break;
    }
    case EDUBAL_HEARTBEAT:
      link_send(link, EDUBAL_HEARTBEAT, f->payload, f->payload_len); /* echo */
      break;
    case EDUBAL_PARAM_GET:
    case EDUBAL_PARAM_SET: {
      const uint32_t id = edubal_get_u16(f->payload);
      float value = NAN;
      const int32_t result = f->type == EDUBAL_PARAM_GET
                                 ? param_get(link, app, id, &value)
                                 : param_set(link, app, id, edubal_get_f32(f->payload + 2), &value);
      edubal_put_u16(reply, (uint16_t)id);
      edubal_put_f32(reply + 2, value);
      reply[6] = EDUBAL_BYTE(result);
      edubal_put_u32(reply + 7, f->seq);
      link_send(link, EDUBAL_PARAM_VALUE, reply, 11u);
      break;
    }
    default: break; /* MOTOR_COMMAND: the loop runs on board; TELEMETRY, STATE: robot's own */
  }
}

/* Whether a bridge datagram (after its tag) is a first HELLO: session 0, type HELLO, a zero
 * cookie (what the robot answers with a COOKIE). */
static int first_hello(const edubal_byte_t *in, long n) {
  uint32_t any = 0u;
  size_t k;
  if (n < (long)(EDUBAL_HEADER_BYTES + EDUBAL_NONCE_BYTES + EDUBAL_COOKIE_BYTES) ||
      in[3] != EDUBAL_HELLO || edubal_get_u32(in + 7) != 0u)
    return 0;
  for (k = 0; k < EDUBAL_COOKIE_BYTES; ++k)
    any |= EDUBAL_BYTE(in[EDUBAL_HEADER_BYTES + EDUBAL_NONCE_BYTES + k]);
  return any == 0u;
}

/* The COOKIE budget a first HELLO from `tag` draws on: the shared one if one of the last
 * COOKIEs went to it, else the one kept for new tags (while it has credit). */
static edubal_bucket_t *cookie_bucket(edubal_link_t *link, uint32_t tag) {
  int32_t i;
  for (i = 0; i < EDUBAL_LINK_ANSWERED; ++i)
    if (link->answered[i] == tag && tag != 0u) return &link->cookies_out;
  return edubal_bucket_ready(&link->cookies_new, link->now_us) ? &link->cookies_new
                                                                : &link->cookies_out;
}

/* One bridge frame (COBS bytes without the 0): decode, accept, handle. */
static void bridge_frame(edubal_link_t *link, edubal_app_t *app) {
  edubal_byte_t plain[EDUBAL_LINK_COBS_FRAME], reply[EDUBAL_MAX_FRAME];
  edubal_frame_t f;
  int reply_len = 0, r;
  long n;
  uint32_t tag;
  edubal_bucket_t *bucket;
  if (link->rx_overflow || link->rx_n == 0) {
    count_drop(link, 0);
    return;
  }
  n = edubal_cobs_decode(link->rx, (size_t)link->rx_n, plain);
  if (n < (long)(EDUBAL_LINK_TAG_BYTES + EDUBAL_HEADER_BYTES + EDUBAL_CRC_BYTES) ||
      n > (long)EDUBAL_LINK_BRIDGE_FRAME) {
    count_drop(link, 0);
    return;
  }
  tag = edubal_get_u32(plain);
  bucket = NULL;
  if (first_hello(plain + EDUBAL_LINK_TAG_BYTES, n - (long)EDUBAL_LINK_TAG_BYTES)) {
    bucket = cookie_bucket(link, tag);
    if (!edubal_bucket_ready(bucket, link->now_us)) {
      /* its COOKIEs' share of the line is used up: dropped before any HMAC */
      count_drop(link, EDUBAL_ERR_RATE);
      return;
    }
  }
  r = edubal_robot_accept(&link->robot, plain + EDUBAL_LINK_TAG_BYTES,
                          (size_t)n - EDUBAL_LINK_TAG_BYTES, tag, link->now_us, &f, reply,
                          sizeof reply, &reply_len);
  if (r == EDUBAL_HANDSHAKE) {
    /* a COOKIE (the robot answers every HELLO with a valid tag, recordings too) within its
     * share of the line, leaving room for a reply as a STATE does; the WELCOME as it comes */
    if (reply[3] == EDUBAL_COOKIE) {
      if (bucket == NULL) return; /* (a COOKIE answers a first HELLO only) */
      edubal_bucket_take(bucket); /* ready: checked above, at this same time */
      link->answered[link->answered_next] = tag;
      link->answered_next = (link->answered_next + 1) % EDUBAL_LINK_ANSWERED;
    }
    bridge_send(link, tag, reply, reply_len, reply[3] == EDUBAL_COOKIE ? REPLY_RESERVE : 0);
    return;
  }
  if (r != EDUBAL_OK) {
    count_drop(link, r);
    return;
  }
  link->accepted++;
  if (link->robot.switched) new_session(link);
  handle(link, app, &f);
}

void edubal_link_poll(edubal_link_t *link, edubal_app_t *app) {
  uint32_t chunk[READ_CHUNK];
  const uint32_t t = edubal_hal_time_us(link->hal);
  int32_t frames = 0, got, i;
  if (!link->time_started) {
    link->time_started = 1;
    link->last_hal_us = t;
  }
  link->now_us += (uint32_t)(t - link->last_hal_us); /* the 32-bit clock wraps every 71 min */
  link->last_hal_us = t;
  /* frames up to EDUBAL_LINK_FRAMES_PER_TICK; a byte read is never put back, so the chunk
   * that completes the last frame is finished into the receive buffer */
  while (frames < EDUBAL_LINK_FRAMES_PER_TICK &&
         (got = edubal_hal_serial_read(link->hal, chunk, READ_CHUNK)) > 0) {
    for (i = 0; i < got; ++i) {
      const edubal_byte_t b = EDUBAL_BYTE(chunk[i]);
      if (b == 0u) {
        if (link->rx_n > 0 || link->rx_overflow) {
          bridge_frame(link, app);
          frames++;
        }
        link->rx_n = 0;
        link->rx_overflow = 0;
      } else if (link->rx_n < (int32_t)sizeof link->rx) {
        link->rx[link->rx_n++] = b;
      } else {
        link->rx_overflow = 1;
      }
    }
  }
  /* the command watchdog: no SETPOINT for the timeout -> references to zero, keep balancing */
  if (link->ever_armed && !link->host_lost &&
      (!link->commanded || link->now_us - link->last_command_us >
                               (uint64_t)(uint32_t)(link->command_timeout_ms * 1000.0f))) {
    link->host_lost = 1;
    link->host_losses++;
    for (i = 0; i < 4; ++i) link->setpoint[i] = EDUBAL_R(0.0);
  }
  edubal_app_set_command(app, link->setpoint);
}

void edubal_link_after_tick(edubal_link_t *link, edubal_app_t *app) {
  edubal_byte_t p[92];
  const edubal_fw_outputs_t *o = &app->outputs;
  uint32_t flags = 0u, divider;
  int32_t i;
  static const int32_t flag_of[6] = {0, 2, 3, 4, 5, 6}; /* enabled, 4 faults, battery warning */
  divider = (uint32_t)(link->telemetry_period_us / 1000.0f + 0.5f);
  if (divider < 1u) divider = 1u;
  if (link->ticks++ % divider != 0u) return;
  for (i = 0; i < 6; ++i)
    if (o->status[flag_of[i]] > EDUBAL_R(0.5)) flags |= 1u << i;
  for (i = 0; i < 4; ++i) edubal_put_f32(p + 4 * i, (float)o->estimated_state[i]);
  for (i = 0; i < 2; ++i) edubal_put_f32(p + 16 + 4 * i, (float)o->tilt[i]);
  for (i = 0; i < 2; ++i) edubal_put_f32(p + 24 + 4 * i, (float)app->voltage_applied[i]);
  edubal_put_f32(p + 32, (float)o->wheel_speed_ref);
  for (i = 0; i < 4; ++i) edubal_put_f32(p + 36 + 4 * i, (float)link->setpoint[i]);
  p[52] = EDUBAL_BYTE((uint32_t)o->status[1]);
  p[53] = EDUBAL_BYTE(flags);
  edubal_put_f32(p + 54, (float)o->status[7]);
  for (i = 0; i < 4; ++i)
    edubal_put_f32(p + 58 + 4 * i, i < app->config.cells ? (float)app->inputs.cells[i] : 0.0f);
  for (i = 0; i < 2; ++i) edubal_put_f32(p + 74 + 4 * i, (float)app->motor_current[i]);
  p[82] = EDUBAL_BYTE((uint32_t)app->config.cells);
  p[83] = EDUBAL_BYTE(edubal_link_status(link));
  edubal_put_u16(p + 84, (uint16_t)(link->loop_time_us > 65535u ? 65535u : link->loop_time_us));
  edubal_put_u16(p + 86, (uint16_t)(link->loop_time_max_us > 65535u ? 65535u
                                                                    : link->loop_time_max_us));
  /* what it acknowledges: the newest SETPOINT or ARM applied */
  edubal_put_u32(p + 88, link->command_seq > link->arm_seq ? link->command_seq : link->arm_seq);
  link_send(link, EDUBAL_STATE, p, 92u);
}
