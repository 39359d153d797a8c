/* edubal_app.c - the 1 kHz interrupt body (see edubal_app.h). */
#include "edubal_app.h"

#include <math.h>
#include <string.h>

#include "edubal_hal.h"
#include "edubal_link.h"

int32_t edubal_app_init(edubal_app_t *app, const edubal_fw_config_t *config, void *hal) {
  memset(app, 0, sizeof *app);
  app->config = *config;
  app->hal = hal;
  app->config_error = edubal_fw_check_config(config);
  edubal_fw_init(&app->state, &app->config);
  return app->config_error;
}

void edubal_app_attach_link(edubal_app_t *app, struct edubal_link *link) { app->link = link; }

void edubal_app_set_command(edubal_app_t *app, const edubal_real command[4]) {
  int32_t i;
  for (i = 0; i < 4; ++i) app->inputs.command[i] = isfinite(command[i]) ? command[i] : EDUBAL_R(0.0);
}

void edubal_app_tick(edubal_app_t *app) {
  edubal_fw_inputs_t *in = &app->inputs;
  edubal_real voltage[2] = {EDUBAL_R(0.0), EDUBAL_R(0.0)};
  uint32_t buttons;
  int32_t i, cells = app->config.cells;
  if (cells < 1 || cells > EDUBAL_FW_MAX_CELLS) cells = 1;
  if (app->link) edubal_link_poll(app->link, app); /* the sample boundary: the host's frames */
  edubal_hal_encoders(app->hal, in->wheel_angle);
  edubal_hal_imu(app->hal, in->accel, in->gyro);
  edubal_hal_battery(app->hal, in->cells, cells);
  edubal_hal_motor_current(app->hal, app->motor_current);
  buttons = edubal_hal_buttons(app->hal);
  for (i = 0; i < EDUBAL_FW_BUTTONS; ++i)
    in->buttons[i] = ((buttons >> i) & 1u) ? EDUBAL_R(1.0) : EDUBAL_R(0.0);
  if (app->config_error == EDUBAL_CFG_OK) {
    const edubal_real limit = app->config.voltage_limit;
    edubal_fw_tick(&app->state, &app->config, in, &app->outputs);
    for (i = 0; i < 2; ++i) {
      const edubal_real v = app->outputs.motor_voltage[i];
      /* Fail safe: only finite voltages within the limit reach the bridge. */
      voltage[i] = (isfinite(v) && v <= limit && v >= -limit) ? v : EDUBAL_R(0.0);
      if (app->link != NULL) { /* the host's gate: armed, and its voltage limit */
        const edubal_real host_limit = (edubal_real)app->link->voltage_limit;
        voltage[i] = !app->link->armed ? EDUBAL_R(0.0)
                     : voltage[i] > host_limit ? host_limit
                     : voltage[i] < -host_limit ? -host_limit : voltage[i];
      }
    }
  }
  edubal_hal_motor_voltage(app->hal, voltage);
  app->voltage_applied[0] = voltage[0];
  app->voltage_applied[1] = voltage[1];
  edubal_hal_indicators(app->hal,
                        (app->outputs.status[0] > EDUBAL_R(0.5) ? 1u : 0u) |
                            (app->config_error != EDUBAL_CFG_OK ? 2u : 0u),
                        app->outputs.status[6] > EDUBAL_R(0.5));
  if (app->link) edubal_link_after_tick(app->link, app);
}
