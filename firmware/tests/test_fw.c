/*
 * test_fw.c - the firmware core under hostile inputs, built with AddressSanitizer and
 * UndefinedBehaviorSanitizer (make -C firmware test) and, with clang, as a libFuzzer target
 * (make -C firmware fuzz: -DEDUBAL_LIBFUZZER).
 *
 * Properties checked for every input sequence (bytes -> sensor values, NaN, infinities and
 * huge values included, and configurations with broken fields):
 *   - a configuration that edubal_fw_check_config refuses never drives a motor;
 *   - the motor voltages the HAL receives are finite and within the voltage limit;
 *   - a non-finite sensor value while running switches the motors off at that tick's
 *     supervisor sample (the next tick's voltage is 0) and latches the sensor fault;
 *   - with the host link attached (half the cases; edubal_link.c), hostile serial bytes
 *     (random bridge frames, often with the right magic, robot id and CRC) never arm a robot
 *     whose link is signed, the motors never run unarmed, and every byte written is a byte;
 *   - no out-of-bounds access, no undefined behaviour (the sanitizers).
 * Without libFuzzer, main() runs a seeded corpus of random sequences.
 */
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <string.h>

#include "../edubal_app.h"
#include "../edubal_fw.h"
#include "../edubal_hal.h"
#include "../edubal_link.h"

typedef struct {
  edubal_real angle[2], accel[3], gyro[3], cells[EDUBAL_FW_MAX_CELLS];
  uint32_t buttons;
  edubal_real voltage[2];
  uint8_t serial[8192];
  size_t serial_n, serial_at;
  uint32_t now_us, bad_bytes_written;
} test_hal_t;

void edubal_hal_encoders(void *hal, edubal_real angle[2]) {
  memcpy(angle, ((test_hal_t *)hal)->angle, sizeof(edubal_real) * 2);
}
void edubal_hal_imu(void *hal, edubal_real accel[3], edubal_real gyro[3]) {
  memcpy(accel, ((test_hal_t *)hal)->accel, sizeof(edubal_real) * 3);
  memcpy(gyro, ((test_hal_t *)hal)->gyro, sizeof(edubal_real) * 3);
}
void edubal_hal_motor_current(void *hal, edubal_real current[2]) {
  (void)hal;
  current[0] = EDUBAL_R(0.0);
  current[1] = EDUBAL_R(0.0);
}
void edubal_hal_battery(void *hal, edubal_real *cells, int32_t n) {
  memcpy(cells, ((test_hal_t *)hal)->cells, sizeof(edubal_real) * (size_t)n);
}
uint32_t edubal_hal_buttons(void *hal) { return ((test_hal_t *)hal)->buttons; }
void edubal_hal_motor_voltage(void *hal, const edubal_real voltage[2]) {
  memcpy(((test_hal_t *)hal)->voltage, voltage, sizeof(edubal_real) * 2);
}
void edubal_hal_indicators(void *hal, uint32_t leds, int32_t buzzer) { (void)hal; (void)leds; (void)buzzer; }
uint32_t edubal_hal_time_us(void *hal) { return ((test_hal_t *)hal)->now_us; }
int32_t edubal_hal_serial_read(void *hal, uint32_t *b, int32_t m) {
  test_hal_t *h = (test_hal_t *)hal;
  int32_t i;
  for (i = 0; i < m && h->serial_at < h->serial_n; ++i) b[i] = h->serial[h->serial_at++];
  return i;
}
int32_t edubal_hal_serial_room(void *hal) { (void)hal; return 4096; }
int32_t edubal_hal_serial_write(void *hal, const uint32_t *b, int32_t n) {
  test_hal_t *h = (test_hal_t *)hal;
  int32_t i;
  for (i = 0; i < n; ++i) h->bad_bytes_written += b[i] > 255u;
  return n;
}
uint32_t edubal_hal_random(void *hal) { (void)hal; return 4u; }

static int failures = 0;
#define CHECK(cond, what)                                                     \
  do {                                                                        \
    if (!(cond)) {                                                            \
      fprintf(stderr, "test_fw: %s (%s:%d)\n", what, __FILE__, __LINE__);     \
      ++failures;                                                             \
      return -1;                                                              \
    }                                                                         \
  } while (0)

/* A plausible configuration: the paper's robot, an LQR row, a one-sample delay. */
static void paper_config(edubal_fw_config_t *c) {
  memset(c, 0, sizeof *c);
  c->h = EDUBAL_R(0.001);
  c->imu_every = 1;
  c->control_every = 5;
  c->odometry_beta = EDUBAL_R(0.778);
  c->estimator = EDUBAL_TILT_KALMAN;
  c->tilt_h = EDUBAL_R(0.001);
  c->tilt_blend = EDUBAL_R(0.998);
  c->kalman_l0 = EDUBAL_R(0.004);
  c->kalman_l1 = EDUBAL_R(-0.0001);
  c->control_period = EDUBAL_R(0.005);
  c->theta_eq = EDUBAL_R(0.183);
  c->wheel_radius = EDUBAL_R(0.04);
  c->law = EDUBAL_LAW_LTI;
  c->law_states = 0;
  c->law_inputs = 4;
  c->law_d[0] = EDUBAL_R(0.1);
  c->law_d[1] = EDUBAL_R(2.04);
  c->law_d[2] = EDUBAL_R(90.23);
  c->law_d[3] = EDUBAL_R(14.97);
  c->delay_samples = 1;
  c->pi_kp = EDUBAL_R(0.2);
  c->pi_ki = EDUBAL_R(4.0);
  c->voltage_limit = EDUBAL_R(12.0);
  c->yaw_gain = EDUBAL_R(1.5);
  c->cells = 3;
  c->supervisor.h = EDUBAL_R(0.001);
  c->supervisor.warning_v = EDUBAL_R(3.5);
  c->supervisor.cutoff_v = EDUBAL_R(3.3);
  c->supervisor.battery_persistence = EDUBAL_R(0.5);
  c->supervisor.wheel_radius = EDUBAL_R(0.04);
  c->supervisor.slip_model_full = 1;
  c->supervisor.beta_imu = EDUBAL_R(0.5);
  c->supervisor.beta_slip = EDUBAL_R(0.94);
  c->supervisor.slip_leak = EDUBAL_R(0.999);
  c->supervisor.theta_min = EDUBAL_R(-0.52);
  c->supervisor.theta_max = EDUBAL_R(0.70);
  c->supervisor.slip_threshold = EDUBAL_R(5.0);
  c->supervisor.slip_persistence = EDUBAL_R(0.05);
  c->supervisor.slip_speed_threshold = EDUBAL_R(0.3);
  c->supervisor.theta_eq = EDUBAL_R(0.183);
  c->supervisor.rearm_angle = EDUBAL_R(0.05);
  c->supervisor.rearm_rate = EDUBAL_R(0.5);
  c->supervisor.rearm_time = EDUBAL_R(1.0);
  c->supervisor.soft_start_time = EDUBAL_R(0.5);
  c->supervisor.start_armed = 1;
}

static uint32_t take(const uint8_t **data, size_t *size) {
  uint32_t v = 0;
  int i;
  for (i = 0; i < 4; ++i) {
    v = (v << 8) | (*size ? **data : 0u);
    if (*size) { ++*data; --*size; }
  }
  return v;
}

/* A sensor value from 4 bytes: mostly plausible, sometimes NaN, infinite or huge. */
static edubal_real value(const uint8_t **data, size_t *size, edubal_real typical) {
  const uint32_t v = take(data, size);
  switch (v & 15u) {
    case 0: return (edubal_real)NAN;
    case 1: return (edubal_real)INFINITY;
    case 2: return -(edubal_real)INFINITY;
    case 3: return (edubal_real)((int32_t)v) * EDUBAL_R(1e30);
    default: return typical * ((edubal_real)((int32_t)(v >> 4) % 2001) / EDUBAL_R(1000.0));
  }
}

/* This tick's hostile bridge frames from the input: up to 3 datagrams of random bytes, most
 * with the protocol's magic, version, robot id 1 and a correct CRC, COBS-framed with a tag. */
static void hostile_serial(test_hal_t *hal, const uint8_t **data, size_t *size) {
  edubal_byte_t plain[4 + EDUBAL_MAX_FRAME], coded[EDUBAL_LINK_COBS_FRAME];
  const uint32_t frames = take(data, size) % 4u;
  uint32_t k, i, n;
  size_t m;
  hal->serial_n = hal->serial_at = 0;
  for (k = 0; k < frames; ++k) {
    const uint32_t shape = take(data, size);
    n = EDUBAL_HEADER_BYTES + EDUBAL_CRC_BYTES + shape % 64u;
    edubal_put_u32(plain, shape >> 24); /* the bridge's tag */
    for (i = 0; i < n; ++i) plain[4 + i] = (edubal_byte_t)(*size ? (--*size, *(*data)++) : 0u);
    if (shape & 0x100u) {
      edubal_put_u16(plain + 4, (uint16_t)EDUBAL_MAGIC);
      plain[6] = EDUBAL_VERSION;
      edubal_put_u16(plain + 9, 1u);
      edubal_put_u16(plain + 4 + 23, (uint16_t)(n - EDUBAL_HEADER_BYTES - EDUBAL_CRC_BYTES -
                                                (plain[8] & 1u ? EDUBAL_SIGNATURE_BYTES : 0u)));
      edubal_put_u32(plain + 4 + n - 4, edubal_crc32(plain + 4, n - 4));
    }
    m = edubal_cobs_encode(plain, 4 + n, coded);
    if (hal->serial_n + m + 1 > sizeof hal->serial) break;
    memcpy(hal->serial + hal->serial_n, coded, m);
    hal->serial_n += m;
    hal->serial[hal->serial_n++] = 0u;
  }
}

static int run_case(const uint8_t *data, size_t size) {
  static edubal_app_t app;
  static edubal_link_t link;
  static const edubal_byte_t key[16] = {'e', 'd', 'u', 'b', 'a', 'l', '-', 't',
                                        'e', 's', 't', '-', 'k', 'e', 'y', '1'};
  static test_hal_t hal;
  edubal_fw_config_t cfg;
  int32_t tick, i, error;
  const uint32_t mutate = take(&data, &size);
  paper_config(&cfg);
  /* Break one configuration field now and then: a refused configuration must stay off. */
  switch (mutate % 23u) {
    case 0: cfg.law_states = (int32_t)(mutate >> 8); break;
    case 1: cfg.delay_samples = (int32_t)(mutate >> 8) - 5; break;
    case 2: cfg.cells = (int32_t)(mutate >> 8) % 20 - 5; break;
    case 3: cfg.voltage_limit = (edubal_real)NAN; break;
    case 4: cfg.imu_every = 0; break;
    case 5: cfg.law = 7; break;
    case 6: cfg.supervisor.rearm_button = 9; break;
    case 7: cfg.law_d[2] = (edubal_real)INFINITY; break;
    case 8: cfg.law = EDUBAL_LAW_PID; cfg.pid.kp = EDUBAL_R(30.0); cfg.pid.ki = EDUBAL_R(5.0);
            cfg.pid.kd = EDUBAL_R(2.0); cfg.pid.u_limit = EDUBAL_R(30.0);
            cfg.pid.period = EDUBAL_R(0.005); cfg.pid.alpha = EDUBAL_R(0.5); break;
    case 9: cfg.law_states = 16; cfg.law_inputs = 8; for (i = 0; i < 16; ++i) cfg.law_a[i * 17] = EDUBAL_R(0.5); break;
    case 10: cfg.delay_samples = EDUBAL_FW_MAX_DELAY; break;
    case 11: cfg.estimator = EDUBAL_TILT_COMPLEMENTARY; break;
    case 12: cfg.supervisor.slip_threshold = (edubal_real)NAN; break;
    case 13: cfg.supervisor.soft_start_time = (edubal_real)INFINITY; break;
    default: break;
  }
  const int32_t with_link = (mutate >> 16) & 1u, signed_link = (mutate >> 17) & 1u;
  memset(&hal, 0, sizeof hal);
  error = edubal_app_init(&app, &cfg, &hal);
  CHECK(error == edubal_fw_check_config(&cfg), "init returns the configuration check");
  if (with_link) {
    CHECK(edubal_link_init(&link, 1u, signed_link ? key : NULL, signed_link ? sizeof key : 0u,
                           &hal, 50.0f, 1000.0f, 12.0f) == 0, "the link refused a 16-byte key");
    edubal_app_attach_link(&app, &link);
  }
  for (tick = 0; tick < 400 && size > 0; ++tick) {
    int32_t faulty = 0;
    edubal_real command[4];
    const int32_t was_running = app.state.sup.mode == (edubal_real)EDUBAL_MODE_RUNNING;
    for (i = 0; i < 2; ++i) hal.angle[i] = value(&data, &size, EDUBAL_R(100.0));
    for (i = 0; i < 3; ++i) hal.accel[i] = value(&data, &size, EDUBAL_R(20.0));
    for (i = 0; i < 3; ++i) hal.gyro[i] = value(&data, &size, EDUBAL_R(10.0));
    for (i = 0; i < EDUBAL_FW_MAX_CELLS; ++i) hal.cells[i] = value(&data, &size, EDUBAL_R(4.2));
    hal.buttons = take(&data, &size);
    for (i = 0; i < 4; ++i) command[i] = value(&data, &size, EDUBAL_R(1.0));
    edubal_app_set_command(&app, command);
    hal.now_us += 1000u;
    if (with_link) hostile_serial(&hal, &data, &size);
    for (i = 0; i < 2; ++i) faulty |= !isfinite(hal.angle[i]);
    for (i = 0; i < 3; ++i) faulty |= !isfinite(hal.accel[i]);
    faulty |= !isfinite(hal.gyro[1]); /* the pitch rate: the one axis the firmware reads */
    for (i = 0; i < (error == 0 ? cfg.cells : 0); ++i) faulty |= !isfinite(hal.cells[i]);
    edubal_app_tick(&app);
    for (i = 0; i < 2; ++i) {
      CHECK(isfinite(hal.voltage[i]), "a motor voltage is not finite");
      if (error == 0) {
        CHECK(hal.voltage[i] <= cfg.voltage_limit && hal.voltage[i] >= -cfg.voltage_limit,
              "a motor voltage beyond the limit");
      } else {
        CHECK(hal.voltage[i] == EDUBAL_R(0.0), "a refused configuration drove a motor");
      }
    }
    if (with_link) {
      CHECK(!(signed_link && link.armed), "hostile bytes armed a signed robot");
      CHECK(link.armed || (hal.voltage[0] == EDUBAL_R(0.0) && hal.voltage[1] == EDUBAL_R(0.0)),
            "the motors ran unarmed");
      CHECK(hal.bad_bytes_written == 0u, "the link wrote a value beyond a byte");
    }
    if (error == 0 && was_running && faulty) {
      /* The supervisor's sample of this tick saw a non-finite estimate or sensor value. */
      CHECK(app.state.sup.mode == (edubal_real)EDUBAL_MODE_OFF, "a sensor fault left the motors on");
    }
  }
  return 0;
}

#ifdef EDUBAL_LIBFUZZER
int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);
int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size) {
  if (run_case(data, size) != 0) __builtin_trap();
  return 0;
}
#else
/* Fields whose breaking must make the configuration refused. */
static int refused_configurations(void) {
  edubal_fw_config_t c;
  paper_config(&c);
  CHECK(edubal_fw_check_config(&c) == EDUBAL_CFG_OK, "the paper's configuration is refused");
  c.supervisor.slip_threshold = (edubal_real)NAN;
  CHECK(edubal_fw_check_config(&c) == EDUBAL_CFG_NOT_FINITE, "a NaN slip threshold is taken");
  paper_config(&c);
  c.supervisor.theta_max = (edubal_real)INFINITY;
  CHECK(edubal_fw_check_config(&c) == EDUBAL_CFG_NOT_FINITE, "an infinite angle limit is taken");
  paper_config(&c);
  c.law = EDUBAL_LAW_PID;
  c.pid.period = EDUBAL_R(0.005);
  c.pid.kd = (edubal_real)NAN;
  CHECK(edubal_fw_check_config(&c) == EDUBAL_CFG_NOT_FINITE, "a NaN PID gain is taken");
  paper_config(&c);
  c.delay_samples = EDUBAL_FW_MAX_DELAY + 1;
  CHECK(edubal_fw_check_config(&c) == EDUBAL_CFG_DELAY, "a delay beyond the capacity is taken");
  return 0;
}

int main(void) {
  static uint8_t buffer[40000];
  uint32_t seed = 12345u;
  int n;
  size_t i;
  refused_configurations();
  for (n = 0; n < 300; ++n) {
    for (i = 0; i < sizeof buffer; ++i) {
      seed = seed * 1664525u + 1013904223u;
      buffer[i] = (uint8_t)(seed >> 24);
    }
    run_case(buffer, sizeof buffer);
  }
  printf("test_fw: %d cases, %d failed\n", n, failures);
  return failures != 0;
}
#endif
