/*
 * hal_f28069m.c - skeleton of the HAL (edubal_hal.h) on TI's LAUNCHXL-F28069M with EduBal's
 * board stack (paper Sec. 5: Motor Control Board, Power Supply Board, Logic Board).
 *
 * NOT BUILT HERE: it needs TI's C2000Ware headers (F2806x_Device.h) and the C28x compiler
 * (cl2000), neither of which Debian packages. Each function says what it maps to; the pin and
 * channel numbers must be taken from the EduBal schematics. Written for the C2000's 16-bit
 * char: bytes travel in the low 8 bits of uint32_t elements, nothing uses uint8_t.
 *
 * Build outline (docs/firmware.md): cl2000 -v28 -ml -mt --float_support=fpu32 -O2
 *   --fp_mode=strict edubal_fw.c edubal_app.c port/f28069m/hal_f28069m.c main_f28069m.c
 *   -l F28069M.cmd; main_f28069m.c configures the clocks (90 MHz), CPU Timer 0 at 1 kHz and
 *   calls edubal_app_tick from its interrupt.
 */
#ifdef EDUBAL_TARGET_F28069M
#include "F2806x_Device.h"
#include "edubal_hal.h"

/* 2 pi / counts per wheel revolution (encoder counts x gear ratio 30:1), from the robot's
 * parameters (edubal export writes it). */
#define RAD_PER_COUNT (6.2831853f / EDUBAL_COUNTS_PER_REV)

void edubal_hal_encoders(void *hal, edubal_real angle[2]) {
  (void)hal;
  /* eQEP1 and eQEP2 position counters (QPOSCNT, 32 bit, quadrature of the magnetic encoders),
   * read as signed, times RAD_PER_COUNT; the right wheel's sign flipped (mirror mounted). */
  angle[0] = (edubal_real)(int32_t)EQep1Regs.QPOSCNT * RAD_PER_COUNT;
  angle[1] = -(edubal_real)(int32_t)EQep2Regs.QPOSCNT * RAD_PER_COUNT;
}

void edubal_hal_imu(void *hal, edubal_real accel[3], edubal_real gyro[3]) {
  (void)hal;
  /* The Logic Board's 9-axis IMU over SPI-A (a burst read of the accelerometer and gyro
   * registers started by the previous tick, so the tick never waits): raw 16-bit values
   * times the full-scale factors, rotated into the body frame (x forward, z up) with the
   * calibration of the IMU calibration procedure. */
  (void)accel; (void)gyro;
}

void edubal_hal_motor_current(void *hal, edubal_real current[2]) {
  (void)hal;
  /* The Motor Control Board's shunt amplifiers on two ADC channels (sampled with the PWM
   * centre, amplifier gain and shunt from the schematics), signed by the H-bridge direction. */
  (void)current;
}

void edubal_hal_battery(void *hal, edubal_real *cells, int32_t n) {
  (void)hal;
  /* ADC channels on the balancer cable's taps (12-bit, 3.3 V reference, the divider ratios
   * of the Power Supply Board); cell i = tap i - tap i-1. */
  (void)cells; (void)n;
}

uint32_t edubal_hal_buttons(void *hal) {
  (void)hal;
  /* The four front buttons on GPIO inputs (active low), debounced by the tick. */
  return 0u;
}

void edubal_hal_motor_voltage(void *hal, const edubal_real voltage[2]) {
  (void)hal;
  /* ePWM1/ePWM2 drive the two H-bridges of the Motor Control Board: duty = |V| / V_supply
   * (the 12 V line of the Power Supply Board), direction pins by the sign. */
  (void)voltage;
}

void edubal_hal_indicators(void *hal, uint32_t leds, int32_t buzzer) {
  (void)hal;
  /* The three front LEDs and the buzzer on GPIO outputs. */
  (void)leds; (void)buzzer;
}

uint32_t edubal_hal_time_us(void *hal) {
  (void)hal;
  /* CPU Timer 1, free running at 90 MHz: counts / 90. */
  return (0xFFFFFFFFu - CpuTimer1Regs.TIM.all) / 90u;
}

int32_t edubal_hal_serial_read(void *hal, uint32_t *bytes, int32_t max) {
  (void)hal;
  /* SCI-A receive FIFO (the ESP8266 bridge, 921600 baud): drain at most max bytes, one per
   * element (SCIRXBUF.bit.RXDT, the low 8 bits). Never blocks. */
  int32_t n = 0;
  while (n < max && SciaRegs.SCIFFRX.bit.RXFFST != 0) bytes[n++] = SciaRegs.SCIRXBUF.bit.RXDT & 0xFFu;
  return n;
}

int32_t edubal_hal_serial_room(void *hal) {
  (void)hal;
  /* Free bytes of the transmit ring that SCI-A's TX FIFO interrupt drains (921600 baud: about
   * 92 bytes a millisecond); edubal_hal_serial_write queues a frame whole or not at all. */
  return 0;
}

int32_t edubal_hal_serial_write(void *hal, const uint32_t *bytes, int32_t n) {
  (void)hal;
  /* All n bytes into the transmit ring, or none when they do not fit (return 0); the SCI-A TX
   * FIFO interrupt moves the ring into SCITXBUF, four bytes at a time. */
  (void)bytes;
  return n <= edubal_hal_serial_room(hal) ? n : 0;
}

uint32_t edubal_hal_random(void *hal) {
  (void)hal;
  /* No hardware RNG on the F28069M: hash (SHA-256, from edubal_protocol.h) the low bits of
   * ADC conversions of a floating input and of the temperature sensor, the timer, and a boot
   * counter kept in flash (incremented before first use), so values never repeat across
   * restarts. */
  return 0u;
}
#endif /* EDUBAL_TARGET_F28069M */
