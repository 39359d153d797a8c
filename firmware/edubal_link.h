/*
 * edubal_link.h - the robot side of the link in the firmware: protocol v3 over the serial bytes
 * of the ESP8266 bridge (docs/firmware.md, docs/protocol.md).
 *
 * The bridge checks no tags (it holds no key; it drops only repeats and what this side would
 * refuse for its layout, session or age alone): each UDP datagram travels the serial line as one COBS frame,
 * 0-terminated, of {tag u32 LE | datagram}; the tag is the bridge's number for the datagram's
 * source address (replies carry the destination's tag). The robot never sees an address; the
 * protocol's source checks use the tag.
 *
 * edubal_link_poll runs at the start of the 1 kHz tick (a sample boundary): it reads at most
 * EDUBAL_LINK_FRAMES_PER_TICK frames (a flood cannot stretch the loop; the rest waits in the
 * bridge's buffer, whose overflow the bridge drops), accepts them by the protocol's rules
 * (edubal_robot_accept: sessions, replay window, HMAC), and applies ARM, SETPOINT, PARAM_GET,
 * PARAM_SET and HEARTBEAT; then the command watchdog. edubal_link_after_tick sends the STATE
 * telemetry every telemetry period when the serial line has room for it (replies first: a
 * STATE leaves room for a reply; a frame is written whole or not at all). The firmware runs its loop on board (loop robot): without
 * a SETPOINT for the command timeout the references go to zero and the robot keeps balancing
 * (status HOST_LOST); the motors run only while armed.
 */
#ifndef EDUBAL_LINK_H
#define EDUBAL_LINK_H

#include <stddef.h>
#include <stdint.h>

#include "edubal_fw.h"
#include "edubal_protocol.h"

#define EDUBAL_LINK_MAX_KEY 64
/* A serial line at 921600 baud carries about 92 bytes a millisecond, under one frame: 8 frames
 * a tick drain any burst the bridge buffered and bound the HMAC work a tick takes. */
#define EDUBAL_LINK_FRAMES_PER_TICK 8
#define EDUBAL_LINK_TAG_BYTES 4u
#define EDUBAL_LINK_BRIDGE_FRAME (EDUBAL_LINK_TAG_BYTES + EDUBAL_MAX_FRAME)
#define EDUBAL_LINK_COBS_FRAME (EDUBAL_LINK_BRIDGE_FRAME + EDUBAL_LINK_BRIDGE_FRAME / 254u + 2u)
#define EDUBAL_LINK_DROP_REASONS 19 /* -1 .. -18 of enum edubal_error, and 0: bad bridge frame */

/* status bits of STATE (edubal_drake.hardware.protocol STATUS_*) */
#define EDUBAL_STATUS_ARMED 0x01u
#define EDUBAL_STATUS_COMMAND_TIMEOUT 0x02u
#define EDUBAL_STATUS_HOST_LOST 0x08u

/* The link parameters' ids (PARAM_SET/GET), docs/protocol.md */
enum edubal_link_param {
  EDUBAL_P_COMMAND_TIMEOUT_MS = 1, EDUBAL_P_TELEMETRY_PERIOD_US = 2, EDUBAL_P_VOLTAGE_LIMIT = 3,
  EDUBAL_P_GAIN_BASE = 16, EDUBAL_P_GAINS = 16, EDUBAL_P_PI_KP = 32, EDUBAL_P_PI_KI = 33,
  EDUBAL_P_COMPLEMENTARY_T = 40, EDUBAL_P_THETA_MIN_DEG = 48, EDUBAL_P_THETA_MAX_DEG = 49,
  EDUBAL_P_SLIP_THRESHOLD = 50, EDUBAL_P_SPEC_HASH = 60, /* 60..63: 16 bits each, read only */
  EDUBAL_P_RETUNED = 64 /* read only: firmware parameter writes since boot */
};

#define EDUBAL_LINK_ANSWERED 8 /* the tags the last COOKIEs went to */

typedef struct edubal_link {
  edubal_robot_t robot;
  edubal_byte_t key[EDUBAL_LINK_MAX_KEY];
  size_t key_len;
  void *hal;
  /* the bridge frame being received (COBS bytes up to the next 0) */
  edubal_byte_t rx[EDUBAL_LINK_COBS_FRAME];
  int32_t rx_n, rx_overflow;
  /* what the host asked for */
  int32_t armed, ever_armed, timed_out, host_lost, commanded;
  uint32_t command_seq, arm_seq; /* the newest SETPOINT and ARM applied (newest wins) */
  uint64_t last_command_us;
  edubal_real setpoint[4];
  /* link parameters */
  float command_timeout_ms, telemetry_period_us, voltage_limit;
  /* time: the HAL's 32-bit microseconds extended to 64 bits */
  uint64_t now_us;
  uint32_t last_hal_us;
  int32_t time_started;
  uint32_t ticks, loop_time_us, loop_time_max_us;
  /* counters */
  uint32_t accepted, dropped[EDUBAL_LINK_DROP_REASONS], sessions, param_writes, host_losses,
      setpoints, firmware_writes, tx_dropped;
  /* COOKIEs onto the line: EDUBAL_LINK_COOKIES_RATE a second at most (the robot answers every
   * HELLO with a valid tag, recordings too: these keep the telemetry's share of the line), of
   * them EDUBAL_LINK_NEW_COOKIES_RATE kept for tags none of the last EDUBAL_LINK_ANSWERED
   * COOKIEs went to (a flood from a few addresses does not use up a new host's) */
  edubal_bucket_t cookies_out, cookies_new;
  uint32_t answered[EDUBAL_LINK_ANSWERED];
  int32_t answered_next;
} edubal_link_t;

#define EDUBAL_LINK_COOKIES_RATE 250u /* with the new tags' 50: 25 % of the 921600-baud line */
#define EDUBAL_LINK_NEW_COOKIES_RATE 50u
#define EDUBAL_LINK_COOKIES_BURST 8u


/* key NULL or key_len 0: an unsigned link (a closed lab network only). Returns 0, -1 for a
 * key longer than EDUBAL_LINK_MAX_KEY, -2 for a link parameter outside its range (the
 * table of docs/protocol.md: timeout 5..1000 ms, telemetry 1000..100000 us, 0..12 V), -3 for
 * a key shorter than EDUBAL_MIN_KEY_BYTES (a short key falls to an offline search). */
int32_t edubal_link_init(edubal_link_t *link, uint16_t robot_id, const edubal_byte_t *key,
                         size_t key_len, void *hal, float command_timeout_ms,
                         float telemetry_period_us, float voltage_limit);

struct edubal_app;
/* The start of a tick: the frames that arrived, applied at this sample boundary; then the
 * command watchdog. */
void edubal_link_poll(edubal_link_t *link, struct edubal_app *app);
/* The end of a tick: STATE telemetry every telemetry period. */
void edubal_link_after_tick(edubal_link_t *link, struct edubal_app *app);
/* The status bits of STATE. */
uint32_t edubal_link_status(const edubal_link_t *link);

#endif /* EDUBAL_LINK_H */
