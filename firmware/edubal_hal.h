/*
 * edubal_hal.h - the one small hardware layer the firmware talks to (docs/firmware.md).
 *
 * Every board implements these functions; the firmware never touches a register. `hal` is the
 * board's own context (the emulator keeps its buffers there; a microcontroller port may
 * ignore it). Implementations:
 *   sil/edubal_sil.c        - the emulator's: buffers filled and read by the simulation;
 *   port/f28069m/hal_f28069m.c - the TI LAUNCHXL-F28069M skeleton (what each call maps to).
 * All quantities in SI units; nothing here assumes an 8-bit char.
 */
#ifndef EDUBAL_HAL_H
#define EDUBAL_HAL_H

#include <stdint.h>

#include "edubal_fw.h"

/* Encoder angles of the wheels relative to the body (left, right) [rad]. */
void edubal_hal_encoders(void *hal, edubal_real angle[2]);
/* IMU: specific force [m/s^2] and body rates [rad/s] in the body frame. */
void edubal_hal_imu(void *hal, edubal_real accel[3], edubal_real gyro[3]);
/* Motor currents [A] (left, right): reported in the telemetry only. */
void edubal_hal_motor_current(void *hal, edubal_real current[2]);
/* Battery cell voltages [V], n cells. */
void edubal_hal_battery(void *hal, edubal_real *cells, int32_t n);
/* Buttons: bit i set while button i is pressed. */
uint32_t edubal_hal_buttons(void *hal);
/* Motor armature voltages [V] (left, right); the HAL turns them into PWM duty cycles of the
 * measured supply. Called once a tick, always with finite values within the limit. */
void edubal_hal_motor_voltage(void *hal, const edubal_real voltage[2]);
/* LEDs (bit mask) and buzzer (on/off). */
void edubal_hal_indicators(void *hal, uint32_t leds, int32_t buzzer);
/* Microseconds since boot (wraps). */
uint32_t edubal_hal_time_us(void *hal);
/* Serial bytes to and from the link (the ESP8266 bridge); each element holds one byte in its
 * low 8 bits. Never blocks. read returns the number of bytes moved; write queues all n bytes
 * in the transmit buffer, or none when they do not fit (returns n or 0); room is what fits. */
int32_t edubal_hal_serial_read(void *hal, uint32_t *bytes, int32_t max);
int32_t edubal_hal_serial_write(void *hal, const uint32_t *bytes, int32_t n);
int32_t edubal_hal_serial_room(void *hal);
/* Unpredictable random bits that never repeat across restarts (nonces, session ids). */
uint32_t edubal_hal_random(void *hal);

#endif /* EDUBAL_HAL_H */
