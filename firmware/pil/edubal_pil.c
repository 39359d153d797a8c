/*
 * edubal_pil.c - processor in the loop: the firmware core cross-compiled for a Cortex-M4F,
 * run in QEMU (mps2-an386), fed a recorded simulation's sensor readings tick by tick.
 *
 * Bare metal: a two-entry vector table, the FPU enabled, .data/.bss set up, then main. All
 * input and output goes through ARM semihosting (QEMU -semihosting-config enable=on), on two
 * files in QEMU's working directory:
 *   pil_in.bin  - header {magic 'EPIL', version, config bytes, values per tick, ticks,
 *                 repeats}, the configuration (edubal_fw_config_t as the host laid it out:
 *                 32-bit fields only, so the layout is the same), then per tick the HAL's
 *                 readings as float32: wheel angles 2, accel 3, gyro 3, cells n, buttons 4
 *                 (1 pressed), command 4;
 *   pil_out.bin - a header {SysTick counts of the calibration loop, of `repeats` state
 *                 copies alone, bytes of the state, bytes of the outputs}, then per tick the
 *                 state (edubal_fw_state_t), the outputs (edubal_fw_outputs_t) and the
 *                 voltages written to the HAL (2 floats), bit for bit, then the tick's cost in
 *                 SysTick counts (uint32) of `repeats` runs of the tick.
 * The exit status is 0, or the step that failed (QEMU returns it: SYS_EXIT_EXTENDED): 1-11
 * input/output, 12 main returned, 13 a fault, 14 an exported configuration that is not the
 * host's.
 *
 * Cost: QEMU run with -icount shift=0 advances its virtual clock by exactly 1 ns an
 * instruction, so the SysTick (clocked by the virtual clock) counts instructions, one count
 * per sysclk period. A tick is run `repeats` times from the same state (the same path each
 * time) between two SysTick reads; the counts are calibrated on a loop of known length
 * (pil_calibrate) and the copies' own cost measured alone, by the host side
 * (edubal_drake/systems/c_firmware_pil.py).
 *
 * Host glue, not robot code (like sil/edubal_sil.c): the robot's firmware is edubal_fw.c and
 * edubal_app.c, built with the same flags as `make cross`.
 */
#include <stdint.h>
#include <string.h>

#include "../edubal_app.h"
#include "../edubal_fw.h"
#include "../edubal_hal.h"

#ifdef EDUBAL_PIL_EXPORTED_CONFIG
/* An exported controller (edubal firmware): its compiled-in configuration runs, and it must
 * equal, byte for byte, the one the host put in pil_in.bin (the export is what was verified). */
#include "edubal_config.h"
#endif

#define PIL_MAGIC 0x4C495045u /* "EPIL" little endian */
#define PIL_VERSION 1u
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
} pil_hal_t;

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
  (void)hal;
  current[0] = 0.0f;
  current[1] = 0.0f;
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
uint32_t edubal_hal_time_us(void *hal) {
  (void)hal;
  return 0u;
}
int32_t edubal_hal_serial_read(void *hal, uint32_t *bytes, int32_t max) {
  (void)hal; (void)bytes; (void)max;
  return 0;
}
int32_t edubal_hal_serial_write(void *hal, const uint32_t *bytes, int32_t n) {
  (void)hal; (void)bytes;
  return n;
}
uint32_t edubal_hal_random(void *hal) {
  (void)hal;
  return 0u;
}

/* ---------------------------------------------------------------------- the run */
static edubal_app_t app;
static edubal_fw_config_t config;
static edubal_fw_state_t saved;
static pil_hal_t board;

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

int main(void) {
  uint32_t header[6], t0, t1, tick, k, record[4], copies;
  int32_t in, out, values;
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
  if (header[5] < 1u || config.cells < 1 || config.cells > EDUBAL_FW_MAX_CELLS ||
      values != 2 + 3 + 3 + config.cells + EDUBAL_FW_BUTTONS + 4)
    sh_exit(6);
  out = sh_open("pil_out.bin", 5);
  if (out < 0) sh_exit(7);
  if (edubal_app_init(&app, &config, &board) != 0) sh_exit(8);
  /* the calibration and the cost of the copies alone, first in the output */
  record[0] = pil_calibrate();
  saved = app.state;
  t0 = systick_now();
  for (k = 0; k < header[5]; ++k) {
    app.state = saved;
    __asm__ volatile("" ::: "memory");
  }
  t1 = systick_now();
  copies = systick_elapsed(t0, t1);
  record[1] = copies;
  record[2] = (uint32_t)sizeof app.state;
  record[3] = (uint32_t)sizeof app.outputs;
  if (sh_write(out, record, sizeof record) != 0) sh_exit(9);
  for (tick = 0; tick < header[4]; ++tick) {
    if (sh_read(in, board.values, (uint32_t)values * 4u) != 0) sh_exit(10);
    {
      float command[4];
      memcpy(command, &board.values[values - 4], sizeof command);
      edubal_app_set_command(&app, command);
    }
    saved = app.state;
    t0 = systick_now();
    for (k = 0; k < header[5]; ++k) {
      app.state = saved;
      __asm__ volatile("" ::: "memory");
      edubal_app_tick(&app);
    }
    t1 = systick_now();
    record[0] = systick_elapsed(t0, t1);
    if (sh_write(out, &app.state, sizeof app.state) != 0 ||
        sh_write(out, &app.outputs, sizeof app.outputs) != 0 ||
        sh_write(out, board.voltage, sizeof board.voltage) != 0 ||
        sh_write(out, record, 4u) != 0)
      sh_exit(11);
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
