/*
 * edubal_sil.c - software in the loop: the emulator's HAL and the host's entry points.
 *
 * Built with the firmware into a shared library that Python loads with ctypes
 * (edubal_drake/systems/c_firmware.py). The simulation keeps the firmware's state in its own
 * context, as a vector of doubles in the Python firmware's layout (odometry 6 | tilt 4 or 5 |
 * supervisor 15 | controller inputs 10 | law 1+n or 4 | delay 1+d | PI 4 | ticks 1): every
 * tick unpacks it into edubal_fw_state_t, runs edubal_app_tick (the robot's interrupt body,
 * sensors through this file's HAL) and packs it again. A float value converts to double and
 * back exactly, so the state in the context is the firmware's state to the bit.
 *
 * This file is host glue, not robot code: it is the only place where double meets the float
 * firmware, at the HAL boundary (the robot's ADC and encoder conversions produce floats).
 */
#include <math.h>
#include <string.h>

#include "../edubal_app.h"
#include "../edubal_fw.h"
#include "../edubal_hal.h"
#include "../edubal_link.h"
#include "../edubal_math.h"

#define SIL_ABI 1

/* The serial line's buffers (the ESP8266 bridge's side is Python's, hardware/c_link.py). */
#define SIL_SERIAL_BYTES 65536
typedef struct {
  unsigned char bytes[SIL_SERIAL_BYTES];
  int32_t head, count, overflow, capacity; /* capacity 0: SIL_SERIAL_BYTES */
} sil_fifo_t;

/* The randomness the host hands the robot (os.urandom), used up byte by byte. */
#define SIL_RANDOM_BYTES 256

/* The emulator's hardware: what the simulated station measured, what the firmware wrote. */
typedef struct {
  double angle[2], accel[3], gyro[3], cells[EDUBAL_FW_MAX_CELLS], current[2];
  uint32_t buttons;
  double voltage[2];
  uint32_t leds;
  int32_t buzzer;
  uint32_t time_us;
  uint32_t random_state;
  unsigned char random[SIL_RANDOM_BYTES];
  int32_t random_n, random_at;
  sil_fifo_t rx, tx;
} edubal_sil_hal_t;

static int32_t fifo_room(const sil_fifo_t *q) {
  return (q->capacity > 0 && q->capacity < SIL_SERIAL_BYTES ? q->capacity : SIL_SERIAL_BYTES) -
         q->count;
}
/* All n bytes or none (a whole frame, or nothing: counted as overflow). */
static int32_t fifo_push(sil_fifo_t *q, const unsigned char *b, int32_t n) {
  int32_t i;
  if (n < 0 || n > fifo_room(q)) {
    q->overflow += n;
    return 0;
  }
  for (i = 0; i < n; ++i) q->bytes[(q->head + q->count + i) % SIL_SERIAL_BYTES] = b[i];
  q->count += n;
  return n;
}
static int32_t fifo_pop(sil_fifo_t *q, uint32_t *out_u32, unsigned char *out_u8, int32_t max) {
  int32_t i;
  for (i = 0; i < max && q->count > 0; ++i) {
    const unsigned char b = q->bytes[q->head];
    if (out_u32) out_u32[i] = b;
    if (out_u8) out_u8[i] = b;
    q->head = (q->head + 1) % SIL_SERIAL_BYTES;
    q->count--;
  }
  return i;
}

/* ---------------------------------------------------------------- the emulator's HAL */
void edubal_hal_encoders(void *hal, edubal_real angle[2]) {
  const edubal_sil_hal_t *b = (const edubal_sil_hal_t *)hal;
  angle[0] = (edubal_real)b->angle[0];
  angle[1] = (edubal_real)b->angle[1];
}
void edubal_hal_imu(void *hal, edubal_real accel[3], edubal_real gyro[3]) {
  const edubal_sil_hal_t *b = (const edubal_sil_hal_t *)hal;
  int32_t i;
  for (i = 0; i < 3; ++i) {
    accel[i] = (edubal_real)b->accel[i];
    gyro[i] = (edubal_real)b->gyro[i];
  }
}
void edubal_hal_motor_current(void *hal, edubal_real current[2]) {
  const edubal_sil_hal_t *b = (const edubal_sil_hal_t *)hal;
  current[0] = (edubal_real)b->current[0];
  current[1] = (edubal_real)b->current[1];
}
void edubal_hal_battery(void *hal, edubal_real *cells, int32_t n) {
  const edubal_sil_hal_t *b = (const edubal_sil_hal_t *)hal;
  int32_t i;
  for (i = 0; i < n && i < EDUBAL_FW_MAX_CELLS; ++i) cells[i] = (edubal_real)b->cells[i];
}
uint32_t edubal_hal_buttons(void *hal) { return ((const edubal_sil_hal_t *)hal)->buttons; }
void edubal_hal_motor_voltage(void *hal, const edubal_real voltage[2]) {
  edubal_sil_hal_t *b = (edubal_sil_hal_t *)hal;
  b->voltage[0] = (double)voltage[0];
  b->voltage[1] = (double)voltage[1];
}
void edubal_hal_indicators(void *hal, uint32_t leds, int32_t buzzer) {
  edubal_sil_hal_t *b = (edubal_sil_hal_t *)hal;
  b->leds = leds;
  b->buzzer = buzzer;
}
uint32_t edubal_hal_time_us(void *hal) { return ((const edubal_sil_hal_t *)hal)->time_us; }
int32_t edubal_hal_serial_read(void *hal, uint32_t *bytes, int32_t max) {
  return fifo_pop(&((edubal_sil_hal_t *)hal)->rx, bytes, 0, max);
}
int32_t edubal_hal_serial_write(void *hal, const uint32_t *bytes, int32_t n) {
  edubal_sil_hal_t *b = (edubal_sil_hal_t *)hal;
  unsigned char c[2 * EDUBAL_LINK_COBS_FRAME];
  int32_t k;
  if (n < 0 || n > (int32_t)sizeof c || n > fifo_room(&b->tx)) return 0; /* all or nothing */
  for (k = 0; k < n; ++k) c[k] = (unsigned char)(bytes[k] & 0xFFu);
  return fifo_push(&b->tx, c, n);
}
int32_t edubal_hal_serial_room(void *hal) { return fifo_room(&((edubal_sil_hal_t *)hal)->tx); }
uint32_t edubal_hal_random(void *hal) {
  /* The host's os.urandom bytes (edubal_sil_link_inputs), four a call. When they run out: 0,
   * which the protocol's robot side refuses to make a session of (a zero session id is
   * never taken), so no session rests on predictable bits. */
  edubal_sil_hal_t *b = (edubal_sil_hal_t *)hal;
  if (b->random_n - b->random_at >= 4) {
    const unsigned char *r = b->random + b->random_at;
    b->random_at += 4;
    return (uint32_t)r[0] | ((uint32_t)r[1] << 8) | ((uint32_t)r[2] << 16) | ((uint32_t)r[3] << 24);
  }
  return 0u;
}

/* ------------------------------------------------------------------ state layout */
static int32_t tilt_size(const edubal_fw_config_t *c) {
  return c->estimator == EDUBAL_TILT_KALMAN ? 5 : 4;
}
static int32_t law_size(const edubal_fw_config_t *c) {
  return c->law == EDUBAL_LAW_PID ? 4 : 1 + c->law_states;
}

/* Copy between the state and its vector: dir 0 state -> v, 1 v -> state. */
static void put(edubal_real *r, double *v, int32_t dir) {
  if (dir) *r = (edubal_real)*v;
  else *v = (double)*r;
}
static int32_t move_odometry(edubal_fw_state_t *s, double *v, int32_t dir) {
  put(&s->odo_angle[0], v, dir); put(&s->odo_angle[1], v + 1, dir);
  put(&s->odo_speed[0], v + 2, dir); put(&s->odo_speed[1], v + 3, dir);
  put(&s->odo_accel, v + 4, dir); put(&s->odo_started, v + 5, dir);
  return 6;
}
static int32_t move_tilt(edubal_fw_state_t *s, const edubal_fw_config_t *c, double *v, int32_t dir) {
  int32_t k = 0;
  put(&s->tilt_theta, v + k++, dir);
  if (c->estimator == EDUBAL_TILT_KALMAN) put(&s->tilt_bias, v + k++, dir);
  put(&s->tilt_started, v + k++, dir);
  put(&s->tilt_out[0], v + k++, dir);
  put(&s->tilt_out[1], v + k++, dir);
  return k;
}
static int32_t move_supervisor(edubal_supervisor_state_t *x, double *v, int32_t dir) {
  edubal_real *fields[15];
  int32_t i;
  fields[0] = &x->mode;
  for (i = 0; i < 4; ++i) fields[1 + i] = &x->fault[i];
  fields[5] = &x->battery_warning; fields[6] = &x->run_time; fields[7] = &x->still_time;
  fields[8] = &x->slip_time; fields[9] = &x->battery_time; fields[10] = &x->slip_filtered;
  fields[11] = &x->button_prev; fields[12] = &x->rate_prev; fields[13] = &x->wheel_accel_filtered;
  fields[14] = &x->slip_speed;
  for (i = 0; i < 15; ++i) put(fields[i], v + i, dir);
  return 15;
}
static int32_t move_inputs(edubal_fw_state_t *s, double *v, int32_t dir) {
  int32_t i;
  for (i = 0; i < 4; ++i) put(&s->ci_y[i], v + i, dir);
  for (i = 0; i < 4; ++i) put(&s->ci_xhat[i], v + 4 + i, dir);
  put(&s->ci_phi_origin, v + 8, dir);
  put(&s->ci_v_integral, v + 9, dir);
  return 10;
}
static int32_t move_law(edubal_fw_state_t *s, const edubal_fw_config_t *c, double *v, int32_t dir) {
  int32_t i, n = law_size(c) - 1;
  put(&s->law_u, v, dir);
  for (i = 0; i < n; ++i) put(&s->law_x[i], v + 1 + i, dir);
  return 1 + n;
}
static int32_t move_delay(edubal_fw_state_t *s, const edubal_fw_config_t *c, double *v, int32_t dir) {
  int32_t i;
  for (i = 0; i <= c->delay_samples; ++i) put(&s->delay[i], v + i, dir);
  return 1 + c->delay_samples;
}
static int32_t move_pi(edubal_fw_state_t *s, double *v, int32_t dir) {
  put(&s->pi_z[0], v, dir); put(&s->pi_z[1], v + 1, dir);
  put(&s->pi_v[0], v + 2, dir); put(&s->pi_v[1], v + 3, dir);
  return 4;
}
static void move_state(edubal_fw_state_t *s, const edubal_fw_config_t *c, double *v, int32_t dir) {
  int32_t k = 0;
  k += move_odometry(s, v + k, dir);
  k += move_tilt(s, c, v + k, dir);
  k += move_supervisor(&s->sup, v + k, dir);
  k += move_inputs(s, v + k, dir);
  k += move_law(s, c, v + k, dir);
  k += move_delay(s, c, v + k, dir);
  k += move_pi(s, v + k, dir);
  if (dir) s->tick = (uint32_t)v[k];
  else v[k] = (double)s->tick;
}

/* ------------------------------------------------------------------ entry points */
int32_t edubal_sil_abi(void) { return 100 * SIL_ABI + (int32_t)sizeof(edubal_real); }
int32_t edubal_sil_config_bytes(void) { return (int32_t)sizeof(edubal_fw_config_t); }
int32_t edubal_sil_app_bytes(void) { return (int32_t)sizeof(edubal_app_t); }
int32_t edubal_sil_hal_bytes(void) { return (int32_t)sizeof(edubal_sil_hal_t); }

int32_t edubal_sil_state_size(const edubal_fw_config_t *c) {
  return 6 + tilt_size(c) + 15 + 10 + law_size(c) + 1 + c->delay_samples + 4 + 1;
}

/* The configuration's fields by name (the names of edubal_fw_config_t and
 * edubal_supervisor_config_t, "supervisor." prefixed; "pid." for the PID's): where each is, of
 * which type and how many values. */
typedef struct { const char *name; edubal_real *real; int32_t *integer; uint32_t *u; int32_t count; } sil_field_t;

static int32_t sil_field(edubal_fw_config_t *c, const char *name, sil_field_t *out) {
  const sil_field_t f[] = {
      {"h", &c->h, 0, 0, 1}, {"imu_every", 0, &c->imu_every, 0, 1},
      {"control_every", 0, &c->control_every, 0, 1}, {"odometry_beta", &c->odometry_beta, 0, 0, 1},
      {"estimator", 0, &c->estimator, 0, 1}, {"tilt_h", &c->tilt_h, 0, 0, 1},
      {"tilt_blend", &c->tilt_blend, 0, 0, 1}, {"kalman_l0", &c->kalman_l0, 0, 0, 1},
      {"kalman_l1", &c->kalman_l1, 0, 0, 1}, {"control_period", &c->control_period, 0, 0, 1},
      {"theta_eq", &c->theta_eq, 0, 0, 1}, {"wheel_radius", &c->wheel_radius, 0, 0, 1},
      {"law", 0, &c->law, 0, 1}, {"law_states", 0, &c->law_states, 0, 1},
      {"law_inputs", 0, &c->law_inputs, 0, 1},
      {"law_a", c->law_a, 0, 0, EDUBAL_FW_MAX_LAW_STATES * EDUBAL_FW_MAX_LAW_STATES},
      {"law_b", c->law_b, 0, 0, EDUBAL_FW_MAX_LAW_STATES * EDUBAL_FW_MAX_LAW_INPUTS},
      {"law_c", c->law_c, 0, 0, EDUBAL_FW_MAX_LAW_STATES},
      {"law_d", c->law_d, 0, 0, EDUBAL_FW_MAX_LAW_INPUTS},
      {"pid.kp", &c->pid.kp, 0, 0, 1}, {"pid.ki", &c->pid.ki, 0, 0, 1},
      {"pid.kd", &c->pid.kd, 0, 0, 1}, {"pid.speed_gain", &c->pid.speed_gain, 0, 0, 1},
      {"pid.kp_position", &c->pid.kp_position, 0, 0, 1},
      {"pid.wheel_radius", &c->pid.wheel_radius, 0, 0, 1}, {"pid.u_limit", &c->pid.u_limit, 0, 0, 1},
      {"pid.derivative_rate", 0, &c->pid.derivative_rate, 0, 1}, {"pid.alpha", &c->pid.alpha, 0, 0, 1},
      {"pid.period", &c->pid.period, 0, 0, 1},
      {"delay_samples", 0, &c->delay_samples, 0, 1}, {"pi_kp", &c->pi_kp, 0, 0, 1},
      {"pi_ki", &c->pi_ki, 0, 0, 1}, {"voltage_limit", &c->voltage_limit, 0, 0, 1},
      {"yaw_gain", &c->yaw_gain, 0, 0, 1}, {"cells", 0, &c->cells, 0, 1},
      {"supervisor.h", &c->supervisor.h, 0, 0, 1},
      {"supervisor.warning_v", &c->supervisor.warning_v, 0, 0, 1},
      {"supervisor.cutoff_v", &c->supervisor.cutoff_v, 0, 0, 1},
      {"supervisor.battery_persistence", &c->supervisor.battery_persistence, 0, 0, 1},
      {"supervisor.wheel_radius", &c->supervisor.wheel_radius, 0, 0, 1},
      {"supervisor.imu_lx", &c->supervisor.imu_lx, 0, 0, 1},
      {"supervisor.imu_lz", &c->supervisor.imu_lz, 0, 0, 1},
      {"supervisor.slip_model_full", 0, &c->supervisor.slip_model_full, 0, 1},
      {"supervisor.beta_imu", &c->supervisor.beta_imu, 0, 0, 1},
      {"supervisor.beta_slip", &c->supervisor.beta_slip, 0, 0, 1},
      {"supervisor.slip_leak", &c->supervisor.slip_leak, 0, 0, 1},
      {"supervisor.rearm_button", 0, &c->supervisor.rearm_button, 0, 1},
      {"supervisor.theta_min", &c->supervisor.theta_min, 0, 0, 1},
      {"supervisor.theta_max", &c->supervisor.theta_max, 0, 0, 1},
      {"supervisor.slip_threshold", &c->supervisor.slip_threshold, 0, 0, 1},
      {"supervisor.slip_persistence", &c->supervisor.slip_persistence, 0, 0, 1},
      {"supervisor.slip_speed_threshold", &c->supervisor.slip_speed_threshold, 0, 0, 1},
      {"supervisor.theta_eq", &c->supervisor.theta_eq, 0, 0, 1},
      {"supervisor.rearm_angle", &c->supervisor.rearm_angle, 0, 0, 1},
      {"supervisor.rearm_rate", &c->supervisor.rearm_rate, 0, 0, 1},
      {"supervisor.rearm_time", &c->supervisor.rearm_time, 0, 0, 1},
      {"supervisor.soft_start_time", &c->supervisor.soft_start_time, 0, 0, 1},
      {"supervisor.start_armed", 0, &c->supervisor.start_armed, 0, 1},
      {"spec_hash_hi", 0, 0, &c->spec_hash_hi, 1}, {"spec_hash_lo", 0, 0, &c->spec_hash_lo, 1},
  };
  uint32_t i;
  for (i = 0; i < sizeof f / sizeof f[0]; ++i)
    if (strcmp(f[i].name, name) == 0) {
      *out = f[i];
      return 0;
    }
  return -1;
}

/* Set a configuration field by name. Returns 0, -1 for an unknown name, -2 for a wrong count
 * of values. */
int32_t edubal_sil_config_set(edubal_fw_config_t *c, const char *name, const double *v, int32_t n) {
  sil_field_t f;
  int32_t j;
  if (sil_field(c, name, &f) != 0) return -1;
  if (n < 0 || n > f.count || (f.count == 1 && n != 1)) return -2;
  for (j = 0; j < n; ++j) {
    if (f.real) f.real[j] = (edubal_real)v[j];
    else if (f.integer) f.integer[j] = (int32_t)v[j];
    else f.u[j] = (uint32_t)v[j];
  }
  return 0;
}

/* A field's values as the firmware holds them (at most max): their count, or -1 for an
 * unknown name; kind 0 real, 1 int32, 2 uint32. */
int32_t edubal_sil_config_get(edubal_fw_config_t *c, const char *name, double *v, int32_t max,
                              int32_t *kind) {
  sil_field_t f;
  int32_t j;
  if (sil_field(c, name, &f) != 0) return -1;
  *kind = f.real ? 0 : f.integer ? 1 : 2;
  for (j = 0; j < f.count && j < max; ++j)
    v[j] = f.real ? (double)f.real[j] : f.integer ? (double)f.integer[j] : (double)f.u[j];
  return f.count;
}

int32_t edubal_sil_config_check(const edubal_fw_config_t *c) { return edubal_fw_check_config(c); }

void edubal_sil_initial_state(const edubal_fw_config_t *c, double *x) {
  edubal_fw_state_t s;
  edubal_fw_init(&s, c);
  move_state(&s, c, x, 0);
}

int32_t edubal_sil_app_init(edubal_app_t *app, const edubal_fw_config_t *c, edubal_sil_hal_t *hal) {
  memset(hal, 0, sizeof *hal);
  return edubal_app_init(app, c, hal);
}

/* One tick of the robot's interrupt from state vector x with inputs (wheel_angle 2,
 * imu_accel 3, imu_gyro 3, cells n, buttons 4, command 4): x_next, and the voltages written to
 * the HAL. */
void edubal_sil_app_tick(edubal_app_t *app, const double *x, const double *inputs,
                         double *x_next, double *voltage) {
  edubal_sil_hal_t *hal = (edubal_sil_hal_t *)app->hal;
  const int32_t n = app->config.cells;
  edubal_real command[4];
  double *xs = x_next;
  int32_t i;
  memcpy(xs, x, sizeof(double) * (size_t)edubal_sil_state_size(&app->config));
  move_state(&app->state, &app->config, xs, 1);
  for (i = 0; i < 2; ++i) hal->angle[i] = inputs[i];
  for (i = 0; i < 3; ++i) hal->accel[i] = inputs[2 + i];
  for (i = 0; i < 3; ++i) hal->gyro[i] = inputs[5 + i];
  for (i = 0; i < n; ++i) hal->cells[i] = inputs[8 + i];
  hal->buttons = 0u;
  for (i = 0; i < EDUBAL_FW_BUTTONS; ++i)
    if (inputs[8 + n + i] > 0.5) hal->buttons |= 1u << i;
  for (i = 0; i < 4; ++i) command[i] = (edubal_real)inputs[12 + n + i];
  edubal_app_set_command(app, command);
  edubal_app_tick(app);
  move_state(&app->state, &app->config, x_next, 0);
  voltage[0] = hal->voltage[0];
  voltage[1] = hal->voltage[1];
}

/* One sample of one block, in the Python block's own state and input layout (the analyses
 * linearize the firmware block by block):
 *   0 odometry (6; wheel_angle 2)         1 tilt (4|5; imu_accel 3, imu_gyro 3)
 *   2 controller inputs (10; wheel 6, tilt 2, command 4, enable 1)
 *   3 law (1+n|4; y 4, command 4, enable 1) 4 delay (1+d; u 1, enable 1)
 *   5 PI (4; wheel_speed_ref 2, wheel_speed 2, enable 1)
 *   6 supervisor (15; tilt 2, wheel 6, imu_accel 3, cells n, buttons 4)
 * Returns the state size, or -1 for an unknown block. */
int32_t edubal_sil_block_step(const edubal_fw_config_t *c, int32_t block, const double *x,
                              const double *u, double *x_next) {
  edubal_fw_state_t s;
  edubal_real r[32];
  double tmp[32];
  int32_t i, k = 0, nu;
  static const int32_t inputs_of[7] = {2, 6, 13, 9, 2, 5, 15};
  if (block < 0 || block > 6) return -1;
  nu = inputs_of[block] + (block == 6 ? c->cells : 0);
  memset(&s, 0, sizeof s);
  for (i = 0; i < nu && i < 32; ++i) r[i] = (edubal_real)u[i];
  switch (block) {
    case 0: k = 6; break;
    case 1: k = tilt_size(c); break;
    case 2: k = 10; break;
    case 3: k = law_size(c); break;
    case 4: k = 1 + c->delay_samples; break;
    case 5: k = 4; break;
    default: k = 15; break;
  }
  if (k > 32) return -1;
  memcpy(tmp, x, sizeof(double) * (size_t)k);
  switch (block) {
    case 0: move_odometry(&s, tmp, 1); edubal_fw_odometry_step(&s, c, r); move_odometry(&s, x_next, 0); break;
    case 1: move_tilt(&s, c, tmp, 1); edubal_fw_tilt_step(&s, c, r, r[4]); move_tilt(&s, c, x_next, 0); break;
    case 2: move_inputs(&s, tmp, 1); edubal_fw_inputs_step(&s, c, r, r + 6, r + 8, r[12]);
            move_inputs(&s, x_next, 0); break;
    case 3: move_law(&s, c, tmp, 1); edubal_fw_law_step(&s, c, r, r + 4, r[8]); move_law(&s, c, x_next, 0); break;
    case 4: move_delay(&s, c, tmp, 1); edubal_fw_delay_step(&s, c, r[0], r[1]); move_delay(&s, c, x_next, 0); break;
    case 5: move_pi(&s, tmp, 1); edubal_fw_pi_step(&s, c, r, r + 2, r[4]); move_pi(&s, x_next, 0); break;
    default: move_supervisor(&s.sup, tmp, 1);
             edubal_fw_supervisor_step(&s.sup, c, r, r + 2, r + 8, r + 11, r + 11 + c->cells);
             move_supervisor(&s.sup, x_next, 0); break;
  }
  return k;
}

/* One tick's record as processor in the loop writes it (pil/edubal_pil.c): the state, the
 * outputs and the voltages the HAL was given (as edubal_real), as 32-bit words. */
int32_t edubal_sil_record_words(void) {
  return (int32_t)((sizeof(edubal_fw_state_t) + sizeof(edubal_fw_outputs_t)) / 4u + 2u);
}
void edubal_sil_app_record(const edubal_app_t *app, uint32_t *words) {
  const edubal_sil_hal_t *hal = (const edubal_sil_hal_t *)app->hal;
  const edubal_real voltage[2] = {(edubal_real)hal->voltage[0], (edubal_real)hal->voltage[1]};
  unsigned char *w = (unsigned char *)words;
  memcpy(w, &app->state, sizeof app->state);
  memcpy(w + sizeof app->state, &app->outputs, sizeof app->outputs);
  memcpy(w + sizeof app->state + sizeof app->outputs, voltage, sizeof voltage);
}

/* The float build's own functions on n arguments (tests of edubal_math.h against libm):
 * op 0 sin(x), 1 cos(x), 2 atan2(x, y); arguments rounded to float first. */
void edubal_sil_math(int32_t op, const double *x, const double *y, double *out, int32_t n) {
  int32_t i;
  for (i = 0; i < n; ++i) {
    const float a = (float)x[i], b = (float)y[i];
    out[i] = (double)(op == 0 ? edubal_sinf(a) : op == 1 ? edubal_cosf(a) : edubal_atan2f(a, b));
  }
}

/* ------------------------------------------------------------------ the host link */
int32_t edubal_sil_link_bytes(void) { return (int32_t)sizeof(edubal_link_t); }

/* Initialize `link` (edubal_sil_link_bytes of memory) and attach it to the app: from the next
 * tick on the app runs the link over the HAL's serial buffers. Returns edubal_link_init's. */
int32_t edubal_sil_link_attach(edubal_app_t *app, edubal_link_t *link, int32_t robot_id,
                               const unsigned char *key, int32_t key_len, double timeout_ms,
                               double telemetry_period_us, double voltage_limit) {
  const int32_t r = edubal_link_init(link, (uint16_t)robot_id, key_len > 0 ? key : NULL,
                                     (size_t)(key_len > 0 ? key_len : 0), app->hal,
                                     (float)timeout_ms, (float)telemetry_period_us,
                                     (float)voltage_limit);
  if (r == 0) edubal_app_attach_link(app, link);
  return r;
}

/* The link alone, without a control tick (the emulator before the first host connects: the
 * robot is off the clock, held by hand). */
void edubal_sil_link_poll(edubal_app_t *app) {
  if (app->link) edubal_link_poll(app->link, app);
}

/* The bridge's bytes to the robot (what it received over UDP); returns how many fit. */
int32_t edubal_sil_serial_push(edubal_app_t *app, const unsigned char *bytes, int32_t n) {
  return fifo_push(&((edubal_sil_hal_t *)app->hal)->rx, bytes, n);
}
/* The serial line's buffers: rx_capacity bytes from the bridge, tx_capacity bytes to it
 * (what a UART driver's rings hold; 0: SIL_SERIAL_BYTES); the room to the bridge now. */
int32_t edubal_sil_serial_capacity(edubal_app_t *app, int32_t rx_capacity, int32_t tx_capacity) {
  edubal_sil_hal_t *hal = (edubal_sil_hal_t *)app->hal;
  if (rx_capacity >= 0) hal->rx.capacity = rx_capacity;
  if (tx_capacity >= 0) hal->tx.capacity = tx_capacity;
  return fifo_room(&hal->tx);
}
/* The room for bytes from the bridge now. */
int32_t edubal_sil_serial_rx_room(edubal_app_t *app) {
  return fifo_room(&((edubal_sil_hal_t *)app->hal)->rx);
}

/* The robot's bytes to the bridge (at most max); returns how many. */
int32_t edubal_sil_serial_pull(edubal_app_t *app, unsigned char *out, int32_t max) {
  return fifo_pop(&((edubal_sil_hal_t *)app->hal)->tx, 0, out, max);
}
/* Before a tick: the clock [us], the motor currents [A], the work of the last ticks [us] (for
 * STATE), and fresh random bytes. */
void edubal_sil_link_inputs(edubal_app_t *app, uint32_t time_us, const double *current,
                            uint32_t work_us, uint32_t work_max_us, const unsigned char *random,
                            int32_t random_n) {
  edubal_sil_hal_t *hal = (edubal_sil_hal_t *)app->hal;
  hal->time_us = time_us;
  hal->current[0] = current[0];
  hal->current[1] = current[1];
  if (random_n > SIL_RANDOM_BYTES) random_n = SIL_RANDOM_BYTES;
  if (random_n > 0) {
    memcpy(hal->random, random, (size_t)random_n);
    hal->random_n = random_n;
    hal->random_at = 0;
  }
  if (app->link) {
    app->link->loop_time_us = work_us;
    app->link->loop_time_max_us = work_max_us;
  }
}
/* The link's state: armed, ever_armed, timed_out, host_lost, accepted, sessions,
 * param_writes, host_losses, setpoints, command_seq, has_session, peer tag, rx overflow,
 * frames not sent (line busy), firmware parameter writes, then the drops by reason (EDUBAL_LINK_DROP_REASONS); setpoint[4]; the link parameters
 * (timeout ms, telemetry period us, voltage limit). Returns the count of ints written. */
int32_t edubal_sil_link_state(const edubal_app_t *app, uint32_t *ints, double *setpoint,
                              double *link_params) {
  const edubal_link_t *l = app->link;
  const edubal_sil_hal_t *hal = (const edubal_sil_hal_t *)app->hal;
  int32_t i, k = 0;
  if (l == NULL) return 0;
  ints[k++] = (uint32_t)l->armed; ints[k++] = (uint32_t)l->ever_armed;
  ints[k++] = (uint32_t)l->timed_out; ints[k++] = (uint32_t)l->host_lost;
  ints[k++] = l->accepted; ints[k++] = l->sessions; ints[k++] = l->param_writes;
  ints[k++] = l->host_losses; ints[k++] = l->setpoints; ints[k++] = l->command_seq;
  ints[k++] = (uint32_t)l->robot.current.used; ints[k++] = l->robot.current.peer;
  ints[k++] = (uint32_t)hal->rx.overflow;
  ints[k++] = l->tx_dropped;
  ints[k++] = l->firmware_writes;
  for (i = 0; i < EDUBAL_LINK_DROP_REASONS; ++i) ints[k++] = l->dropped[i];
  for (i = 0; i < 4; ++i) setpoint[i] = (double)l->setpoint[i];
  link_params[0] = (double)l->command_timeout_ms;
  link_params[1] = (double)l->telemetry_period_us;
  link_params[2] = (double)l->voltage_limit;
  return k;
}
