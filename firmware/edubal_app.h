/*
 * edubal_app.h - the firmware's 1 kHz interrupt: HAL in, control core, HAL out.
 *
 * edubal_app_tick is what the timer interrupt calls on the robot and what the emulator calls
 * once a simulated millisecond (software in the loop): the same code in both places.
 */
#ifndef EDUBAL_APP_H
#define EDUBAL_APP_H

#include <stdint.h>

#include "edubal_fw.h"

struct edubal_link;

typedef struct edubal_app {
  edubal_fw_config_t config;
  edubal_fw_state_t state;
  edubal_fw_inputs_t inputs;   /* the last tick's, as read */
  edubal_fw_outputs_t outputs; /* the last tick's */
  int32_t config_error;        /* edubal_fw_check_config at init: nonzero keeps the motors off */
  void *hal;
  struct edubal_link *link;    /* the host link (edubal_link.h); NULL: none (simulation) */
  edubal_real motor_current[2]; /* the last tick's, as read [A] */
  edubal_real voltage_applied[2]; /* the last tick's, as written to the HAL [V] */
} edubal_app_t;

/* Boot: check and take the configuration, reset the state. Returns the configuration error
 * (0 when it can run). */
int32_t edubal_app_init(edubal_app_t *app, const edubal_fw_config_t *config, void *hal);
/* Attach the host link (after edubal_app_init): every tick then starts with its frames (the
 * setpoint becomes the command) and ends with its telemetry, and the motors run only while
 * the host has armed them, within the link's voltage limit. */
void edubal_app_attach_link(edubal_app_t *app, struct edubal_link *link);
/* The host's command (theta_ref, position_ref, velocity_ref, yaw_rate); non-finite values
 * count as 0. Takes effect at the next tick. */
void edubal_app_set_command(edubal_app_t *app, const edubal_real command[4]);
/* One 1 kHz tick: read the sensors through the HAL, run the control core, write the motor
 * voltages (0 unless the configuration is valid and every value finite) and the indicators. */
void edubal_app_tick(edubal_app_t *app);

#endif /* EDUBAL_APP_H */
