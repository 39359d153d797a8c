/*
 * edubal_pil.c - processor in the loop: the firmware core cross-compiled for a Cortex-M4F,
 * run in QEMU (mps2-an386), fed a recorded simulation's sensor readings tick by tick.
 *
 * Bare metal: a two-entry vector table, the FPU enabled, .data/.bss set up, then main. All
 * input and output goes through ARM semihosting (QEMU -semihosting-config enable=on), on two
 * files in QEMU's working directory:
 *   pil_in.bin  - header {magic 'EPIL', version, config bytes, values per tick, ticks,
 *                 repeats, link (0 none, 1 unsigned, 2 signed), key bytes, robot id, command
 *                 timeout [ms], telemetry period [us], voltage limit [V] (floats as bits)},
 *                 the configuration (edubal_fw_config_t as the host laid it out: 32-bit
 *                 fields only, so the layout is the same), the key (padded to 4 bytes), then
 *                 per tick the HAL's readings as float32: wheel angles 2, accel 3, gyro 3,
 *                 cells n, buttons 4 (1 pressed), command 4; with a link also {time [us],
 *                 motor current 2 (float32), work [us], work max [us], transmit room [bytes],
 *                 serial bytes n}, the n bytes (padded to 4) and 256 random bytes;
 *   pil_out.bin - a header {SysTick counts of the calibration loop, of `repeats` state
 *                 copies alone, bytes of the state, bytes of the outputs}, then per tick the
 *                 state (edubal_fw_state_t), the outputs (edubal_fw_outputs_t) and the
 *                 voltages written to the HAL (2 floats), bit for bit, with a link the count
 *                 of serial bytes the robot wrote and the bytes (padded to 4), then the tick's
 *                 cost in SysTick counts (uint32) of `repeats` runs of the tick (with a link,
 *                 its state and the serial line restored before each).
 * The exit status is 0, or the step that failed (QEMU returns it: SYS_EXIT_EXTENDED): 1-11
 * input/output, 12 main returned, 13 a fault, 14 an exported configuration that is not the
 * host's.
 *
 * Cost: QEMU run with -icount shift=0 advances its virtual clock by exactly 1 ns an
 * instruction, so the SysTick (clocked by the virtual clock) counts instructions, one count
 * per sysclk period. A tick is run `repeats` times from the same state (the same path each
 * time) between two SysTick reads; the counts are calibrated on a loop of known length
 * (pil_calibrate) and the copies' own cost measured alone, by the host side
 * (edubal_drake/hardware/pil.py).
 *
 * Host glue, not robot code (like sil/edubal_sil.c): the robot's firmware is the core
 * (edubal_fw.c, edubal_math.c, edubal_app.c, edubal_link.c), built with the flags of
 * `make cross`.
 */
#include <stdint.h>
#include <string.h>

#include "../edubal_app.h"
#include "../edubal_fw.h"
#include "../edubal_hal.h"
#include "../edubal_link.h"

#ifdef EDUBAL_PIL_EXPORTED_CONFIG
/* An exported controller (edubal firmware): its compiled-in configuration runs, and it must
 * equal, byte for byte, the one the host put in pil_in.bin (the export is what was verified). */
#include "edubal_config.h"
#endif

#define PIL_MAGIC 0x4C495045u /* "EPIL" little endian */
#define PIL_VERSION 2u
#define PIL_HEADER_WORDS 12
#define PIL_RANDOM_BYTES 256
#define PIL_MAX_RX 16384
#define PIL_MAX_VALUES (2 + 3 + 3 + EDUBAL_FW_MAX_CELLS + EDUBAL_FW_BUTTONS + 4)

/* ------------------------------------------------------------------- semihosting */
static int32_t semihost(int32_t op, void *arg) {
  register int32_t r0 __asm__("r0") = op;
  register void *r1 __asm__("r1") = arg;
  __asm__ volatile("bkpt 0xAB" : "+r"(r0) : "r"(r1) : "memory");
  return r0;
}
static int32_t sh_open(const char *name, int32_t mode) {
  uint32_t a[3];
  a[0] = (uint32_t)name;
  a[1] = (uint32_t)mode; /* 1 "rb", 5 "wb" */
  a[2] = (uint32_t)strlen(name);
  return semihost(0x01, a);
}
static int32_t sh_read(int32_t fd, void *buf, uint32_t n) { /* 0 when all n were read */
  uint32_t a[3];
  a[0] = (uint32_t)fd; a[1] = (uint32_t)buf; a[2] = n;
  return semihost(0x06, a);
}
static int32_t sh_write(int32_t fd, const void *buf, uint32_t n) {
  uint32_t a[3];
  a[0] = (uint32_t)fd; a[1] = (uint32_t)buf; a[2] = n;
  return semihost(0x05, a);
}
static void sh_close(int32_t fd) {
  uint32_t a[1];
  a[0] = (uint32_t)fd;
  (void)semihost(0x02, a);
}
static void sh_exit(uint32_t code) {
  uint32_t a[2];
  a[0] = 0x20026u; /* ADP_Stopped_ApplicationExit */
  a[1] = code;
  (void)semihost(0x20, a); /* SYS_EXIT_EXTENDED */
  for (;;) {
  }
}

/* ------------------------------------------------------------------- SysTick */
#define SYST_CSR (*(volatile uint32_t *)0xE000E010u)
#define SYST_RVR (*(volatile uint32_t *)0xE000E014u)
#define SYST_CVR (*(volatile uint32_t *)0xE000E018u)
static void systick_start(void) {
  SYST_RVR = 0x00FFFFFFu;
  SYST_CVR = 0u;
  SYST_CSR = 5u; /* enabled, processor clock, no interrupt */
}
static uint32_t systick_now(void) { return SYST_CVR; }
static uint32_t systick_elapsed(uint32_t start, uint32_t end) { /* a 24-bit down counter */
  return (start - end) & 0x00FFFFFFu;
}

/* --------------------------------------------------------------------------- HAL */
typedef struct {
  float values[PIL_MAX_VALUES];
  int32_t cells;
  edubal_real voltage[2];
  float current[2];
  uint32_t time_us;
  /* the tick's serial bytes from the bridge, and what the robot wrote */
  uint32_t rx[PIL_MAX_RX / 4];
  uint32_t rx_n, rx_at;
  uint32_t tx[PIL_MAX_RX / 4];
  uint32_t tx_n, tx_room; /* tx_room: the transmit buffer's room at the tick's start */
  /* the host's random bytes (the emulator's os.urandom), then 0 as in the SIL */
  uint32_t random[PIL_RANDOM_BYTES / 4];
  uint32_t random_at;
} pil_hal_t;

static uint32_t byte_at(const uint32_t *words, uint32_t i) { return (words[i / 4u] >> (8u * (i % 4u))) & 0xFFu; }

void edubal_hal_encoders(void *hal, edubal_real angle[2]) {
  const pil_hal_t *b = (const pil_hal_t *)hal;
  angle[0] = b->values[0];
  angle[1] = b->values[1];
}
void edubal_hal_imu(void *hal, edubal_real accel[3], edubal_real gyro[3]) {
  const pil_hal_t *b = (const pil_hal_t *)hal;
  int32_t i;
  for (i = 0; i < 3; ++i) {
    accel[i] = b->values[2 + i];
    gyro[i] = b->values[5 + i];
  }
}
void edubal_hal_motor_current(void *hal, edubal_real current[2]) {
  const pil_hal_t *b = (const pil_hal_t *)hal;
  current[0] = b->current[0];
  current[1] = b->current[1];
}
void edubal_hal_battery(void *hal, edubal_real *cells, int32_t n) {
  const pil_hal_t *b = (const pil_hal_t *)hal;
  int32_t i;
  for (i = 0; i < n && i < b->cells; ++i) cells[i] = b->values[8 + i];
}
uint32_t edubal_hal_buttons(void *hal) {
  const pil_hal_t *b = (const pil_hal_t *)hal;
  uint32_t bits = 0u;
  int32_t i;
  for (i = 0; i < EDUBAL_FW_BUTTONS; ++i)
    if (b->values[8 + b->cells + i] > 0.5f) bits |= 1u << i;
  return bits;
}
void edubal_hal_motor_voltage(void *hal, const edubal_real voltage[2]) {
  pil_hal_t *b = (pil_hal_t *)hal;
  b->voltage[0] = voltage[0];
  b->voltage[1] = voltage[1];
}
void edubal_hal_indicators(void *hal, uint32_t leds, int32_t buzzer) {
  (void)hal; (void)leds; (void)buzzer;
}
uint32_t edubal_hal_time_us(void *hal) { return ((const pil_hal_t *)hal)->time_us; }
int32_t edubal_hal_serial_read(void *hal, uint32_t *bytes, int32_t max) {
  pil_hal_t *b = (pil_hal_t *)hal;
  int32_t i;
  for (i = 0; i < max && b->rx_at < b->rx_n; ++i) bytes[i] = byte_at(b->rx, b->rx_at++);
  return i;
}
int32_t edubal_hal_serial_room(void *hal) {
  const pil_hal_t *b = (const pil_hal_t *)hal;
  const uint32_t room = b->tx_room < PIL_MAX_RX ? b->tx_room : PIL_MAX_RX;
  return room > b->tx_n ? (int32_t)(room - b->tx_n) : 0;
}
int32_t edubal_hal_serial_write(void *hal, const uint32_t *bytes, int32_t n) {
  pil_hal_t *b = (pil_hal_t *)hal;
  int32_t i;
  if (n < 0 || n > edubal_hal_serial_room(hal)) return 0; /* all or nothing */
  for (i = 0; i < n; ++i, ++b->tx_n) {
    if (b->tx_n % 4u == 0u) b->tx[b->tx_n / 4u] = 0u;
    b->tx[b->tx_n / 4u] |= (bytes[i] & 0xFFu) << (8u * (b->tx_n % 4u));
  }
  return i;
}
uint32_t edubal_hal_random(void *hal) {
  /* the host's bytes four at a time, then 0: the SIL's sequence exactly */
  pil_hal_t *b = (pil_hal_t *)hal;
  if (b->random_at + 4u <= PIL_RANDOM_BYTES) {
    const uint32_t r = b->random[b->random_at / 4u];
    b->random_at += 4u;
    return r;
  }
  return 0u;
}

/* ---------------------------------------------------------------------- the run */
static edubal_app_t app;
static edubal_fw_config_t config;
static edubal_fw_state_t saved;
static pil_hal_t board;
static edubal_link_t link, saved_link;
static edubal_byte_t key[EDUBAL_LINK_MAX_KEY];

/* A loop of exactly 2 * 65536 + 2 instructions (movw, movt, then subs and bne a turn): the
 * calibration of SysTick counts to instructions (PIL_CALIBRATION_INSTRUCTIONS). */
static uint32_t pil_calibrate(void) {
  uint32_t t0, t1;
  t0 = systick_now();
  __asm__ volatile(
      "movw r2, #0\n"
      "movt r2, #1\n"
      "1: subs r2, r2, #1\n"
      "bne 1b\n"
      :
      :
      : "r2", "cc");
  t1 = systick_now();
  return systick_elapsed(t0, t1);
}

static void restore(int32_t with_link) {
  app.state = saved;
  if (with_link) {
    link = saved_link;
    board.rx_at = 0u;
    board.tx_n = 0u;
    board.random_at = 0u;
  }
  __asm__ volatile("" ::: "memory");
}

int main(void) {
  uint32_t header[PIL_HEADER_WORDS], t0, t1, tick, k, record[4], copies, words[6], i;
  uint32_t key_words[EDUBAL_LINK_MAX_KEY / 4];
  int32_t in, out, values, with_link;
  float f[3];
  systick_start();
  in = sh_open("pil_in.bin", 1);
  if (in < 0) sh_exit(1);
  if (sh_read(in, header, sizeof header) != 0) sh_exit(2);
  if (header[0] != PIL_MAGIC || header[1] != PIL_VERSION) sh_exit(3);
  if (header[2] != sizeof config) sh_exit(4);
  if (sh_read(in, &config, sizeof config) != 0) sh_exit(5);
#ifdef EDUBAL_PIL_EXPORTED_CONFIG
  if (memcmp(&config, &edubal_exported_config, sizeof config) != 0) sh_exit(14);
  config = edubal_exported_config;
#endif
  values = (int32_t)header[3];
  board.cells = config.cells;
  with_link = header[6] != 0u;
  if (header[5] < 1u || config.cells < 1 || config.cells > EDUBAL_FW_MAX_CELLS ||
      values != 2 + 3 + 3 + config.cells + EDUBAL_FW_BUTTONS + 4 || header[6] > 2u ||
      header[7] > EDUBAL_LINK_MAX_KEY)
    sh_exit(6);
  if (header[7] && sh_read(in, key_words, (header[7] + 3u) / 4u * 4u) != 0) sh_exit(5);
  for (i = 0; i < header[7]; ++i) key[i] = EDUBAL_BYTE(byte_at(key_words, i));
  memcpy(f, &header[9], sizeof f);
  out = sh_open("pil_out.bin", 5);
  if (out < 0) sh_exit(7);
  if (edubal_app_init(&app, &config, &board) != 0) sh_exit(8);
  if (with_link) {
    if (edubal_link_init(&link, (uint16_t)header[8], header[6] == 2u ? key : NULL,
                         header[6] == 2u ? header[7] : 0u, &board, f[0], f[1], f[2]) != 0)
      sh_exit(15);
    edubal_app_attach_link(&app, &link);
  }
  /* the calibration and the cost of the copies alone, first in the output */
  record[0] = pil_calibrate();
  saved = app.state;
  saved_link = link;
  t0 = systick_now();
  for (k = 0; k < header[5]; ++k) restore(with_link);
  t1 = systick_now();
  copies = systick_elapsed(t0, t1);
  record[1] = copies;
  record[2] = (uint32_t)sizeof app.state;
  record[3] = (uint32_t)sizeof app.outputs;
  if (sh_write(out, record, sizeof record) != 0) sh_exit(9);
  for (tick = 0; tick < header[4]; ++tick) {
    if (sh_read(in, board.values, (uint32_t)values * 4u) != 0) sh_exit(10);
    if (with_link) {
      if (sh_read(in, words, sizeof words) != 0 || sh_read(in, &board.rx_n, 4u) != 0 ||
          board.rx_n > PIL_MAX_RX)
        sh_exit(10);
      board.time_us = words[0];
      memcpy(board.current, &words[1], sizeof board.current);
      link.loop_time_us = words[3];
      link.loop_time_max_us = words[4];
      board.tx_room = words[5];
      if ((board.rx_n && sh_read(in, board.rx, (board.rx_n + 3u) / 4u * 4u) != 0) ||
          sh_read(in, board.random, PIL_RANDOM_BYTES) != 0)
        sh_exit(10);
      board.rx_at = board.tx_n = board.random_at = 0u;
    }
    {
      float command[4];
      memcpy(command, &board.values[values - 4], sizeof command);
      edubal_app_set_command(&app, command);
    }
    saved = app.state;
    saved_link = link;
    t0 = systick_now();
    for (k = 0; k < header[5]; ++k) {
      restore(with_link);
      edubal_app_tick(&app);
    }
    t1 = systick_now();
    record[0] = systick_elapsed(t0, t1);
    if (sh_write(out, &app.state, sizeof app.state) != 0 ||
        sh_write(out, &app.outputs, sizeof app.outputs) != 0 ||
        sh_write(out, board.voltage, sizeof board.voltage) != 0)
      sh_exit(11);
    if (with_link && (sh_write(out, &board.tx_n, 4u) != 0 ||
                      (board.tx_n && sh_write(out, board.tx, (board.tx_n + 3u) / 4u * 4u) != 0)))
      sh_exit(11);
    if (sh_write(out, record, 4u) != 0) sh_exit(11);
  }
  sh_close(out);
  sh_close(in);
  sh_exit(0);
  return 0;
}

/* ------------------------------------------------------------------ boot */
extern uint32_t __data_load, __data_start, __data_end, __bss_start, __bss_end;
void pil_reset(void);
void pil_fault(void);

/* The reset handler (startup_m4.s's vector table points here). */
void pil_reset(void) {
  uint32_t *src = &__data_load, *dst = &__data_start;
  /* CPACR: full access to CP10 and CP11 (the FPU) before any float instruction */
  *(volatile uint32_t *)0xE000ED88u |= 0xFu << 20;
  __asm__ volatile("dsb\n isb" ::: "memory");
  while (dst < &__data_end) *dst++ = *src++;
  for (dst = &__bss_start; dst < &__bss_end;) *dst++ = 0u;
  (void)main();
  sh_exit(12);
}

void pil_fault(void) { sh_exit(13); }
