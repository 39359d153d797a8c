/*
 * edubal_fw.c - the firmware's control core (see edubal_fw.h and docs/firmware.md).
 *
 * Each block mirrors its Python kernel in edubal_drake/systems/ operation for operation (the
 * same order of additions and products), so that the double build reproduces the Python
 * firmware to rounding and the float build differs from it by float32 rounding only.
 * min/max follow Python's builtins (the first argument unless the second is strictly
 * greater/smaller), NaN included, and sign() numpy's (0 at 0).
 */
#include "edubal_fw.h"

#include <math.h>
#include <string.h>

#include "edubal_math.h"

/* float: the firmware's own functions, the same bits on every target (edubal_math.h);
 * double (the equivalence build): libm's */
#ifdef EDUBAL_REAL_IS_FLOAT
#define FW_ATAN2 edubal_atan2f
#define FW_SIN edubal_sinf
#define FW_COS edubal_cosf
#define FW_ABS fabsf
#else
#define FW_ATAN2 atan2
#define FW_SIN sin
#define FW_COS cos
#define FW_ABS fabs
#endif

static edubal_real fw_max(edubal_real a, edubal_real b) { return b > a ? b : a; }
static edubal_real fw_min(edubal_real a, edubal_real b) { return b < a ? b : a; }
static int32_t fw_sign(edubal_real a) { return (a > EDUBAL_R(0.0)) - (a < EDUBAL_R(0.0)); }

int32_t edubal_fw_check_config(const edubal_fw_config_t *cfg) {
  const edubal_real reals[] = {cfg->h, cfg->odometry_beta, cfg->tilt_h, cfg->tilt_blend,
                               cfg->kalman_l0, cfg->kalman_l1, cfg->control_period, cfg->theta_eq,
                               cfg->wheel_radius, cfg->pi_kp, cfg->pi_ki, cfg->voltage_limit,
                               cfg->yaw_gain};
  uint32_t i;
  int32_t n = cfg->law_states, m = cfg->law_inputs;
  const edubal_supervisor_config_t *sv = &cfg->supervisor;
  const edubal_pid_config_t *p = &cfg->pid;
  const edubal_real supervisor[] = {sv->h, sv->warning_v, sv->cutoff_v, sv->battery_persistence,
                                    sv->wheel_radius, sv->imu_lx, sv->imu_lz, sv->beta_imu,
                                    sv->beta_slip, sv->slip_leak, sv->theta_min, sv->theta_max,
                                    sv->slip_threshold, sv->slip_persistence,
                                    sv->slip_speed_threshold, sv->theta_eq, sv->rearm_angle,
                                    sv->rearm_rate, sv->rearm_time, sv->soft_start_time};
  const edubal_real pid[] = {p->kp, p->ki, p->kd, p->speed_gain, p->kp_position, p->wheel_radius,
                             p->u_limit, p->alpha, p->period};
  for (i = 0; i < sizeof reals / sizeof reals[0]; ++i)
    if (!isfinite(reals[i])) return EDUBAL_CFG_NOT_FINITE;
  /* A threshold that is not a number never trips: the supervisor's must all be numbers. */
  for (i = 0; i < sizeof supervisor / sizeof supervisor[0]; ++i)
    if (!isfinite(supervisor[i])) return EDUBAL_CFG_NOT_FINITE;
  if (cfg->law == EDUBAL_LAW_PID)
    for (i = 0; i < sizeof pid / sizeof pid[0]; ++i)
      if (!isfinite(pid[i])) return EDUBAL_CFG_NOT_FINITE;
  if (!(cfg->h > EDUBAL_R(0.0)) || !(cfg->control_period > EDUBAL_R(0.0))) return EDUBAL_CFG_PERIOD;
  if (cfg->imu_every < 1 || cfg->control_every < 1) return EDUBAL_CFG_RATES;
  if (cfg->estimator != EDUBAL_TILT_COMPLEMENTARY && cfg->estimator != EDUBAL_TILT_KALMAN)
    return EDUBAL_CFG_ESTIMATOR;
  if (cfg->law != EDUBAL_LAW_LTI && cfg->law != EDUBAL_LAW_PID) return EDUBAL_CFG_LAW;
  if (cfg->law == EDUBAL_LAW_LTI && (n < 0 || n > EDUBAL_FW_MAX_LAW_STATES || (m != 4 && m != 8)))
    return EDUBAL_CFG_LAW_SIZE;
  if (cfg->law == EDUBAL_LAW_LTI) {
    for (i = 0; i < (uint32_t)(n * n); ++i)
      if (!isfinite(cfg->law_a[i])) return EDUBAL_CFG_NOT_FINITE;
    for (i = 0; i < (uint32_t)(n * m); ++i)
      if (!isfinite(cfg->law_b[i])) return EDUBAL_CFG_NOT_FINITE;
    for (i = 0; i < (uint32_t)n; ++i)
      if (!isfinite(cfg->law_c[i])) return EDUBAL_CFG_NOT_FINITE;
    for (i = 0; i < (uint32_t)m; ++i)
      if (!isfinite(cfg->law_d[i])) return EDUBAL_CFG_NOT_FINITE;
  }
  if (cfg->delay_samples < 0 || cfg->delay_samples > EDUBAL_FW_MAX_DELAY) return EDUBAL_CFG_DELAY;
  if (cfg->cells < 1 || cfg->cells > EDUBAL_FW_MAX_CELLS) return EDUBAL_CFG_CELLS;
  if (!(cfg->voltage_limit > EDUBAL_R(0.0))) return EDUBAL_CFG_LIMIT;
  if (cfg->supervisor.rearm_button < 0 || cfg->supervisor.rearm_button >= EDUBAL_FW_BUTTONS)
    return EDUBAL_CFG_BUTTON;
  return EDUBAL_CFG_OK;
}

void edubal_fw_init(edubal_fw_state_t *s, const edubal_fw_config_t *cfg) {
  memset(s, 0, sizeof *s);
  s->tilt_theta = cfg->theta_eq;
  s->tilt_out[0] = cfg->theta_eq;
  if (cfg->supervisor.start_armed) {
    s->sup.mode = (edubal_real)EDUBAL_MODE_RUNNING;
    s->sup.run_time = cfg->supervisor.soft_start_time; /* already through the soft start */
  }
}

/* ------------------------------------------------------------------------- odometry */
void edubal_fw_odometry_step(edubal_fw_state_t *s, const edubal_fw_config_t *cfg,
                             const edubal_real angle[2]) {
  const edubal_real beta = cfg->odometry_beta, h = cfg->h;
  edubal_real s0, s1, accel_raw;
  if (s->odo_started == EDUBAL_R(0.0)) {
    s->odo_angle[0] = angle[0];
    s->odo_angle[1] = angle[1];
    s->odo_started = EDUBAL_R(1.0);
    return;
  }
  s0 = beta * s->odo_speed[0] + (EDUBAL_R(1.0) - beta) * (angle[0] - s->odo_angle[0]) / h;
  s1 = beta * s->odo_speed[1] + (EDUBAL_R(1.0) - beta) * (angle[1] - s->odo_angle[1]) / h;
  accel_raw = EDUBAL_R(0.5) * ((s0 + s1) - (s->odo_speed[0] + s->odo_speed[1])) / h;
  s->odo_angle[0] = angle[0];
  s->odo_angle[1] = angle[1];
  s->odo_speed[0] = s0;
  s->odo_speed[1] = s1;
  s->odo_accel = beta * s->odo_accel + (EDUBAL_R(1.0) - beta) * accel_raw;
}

void edubal_fw_odometry_output(const edubal_fw_state_t *s, edubal_real wheel[6]) {
  wheel[0] = EDUBAL_R(0.5) * (s->odo_angle[0] + s->odo_angle[1]);
  wheel[1] = EDUBAL_R(0.5) * (s->odo_speed[0] + s->odo_speed[1]);
  wheel[2] = s->odo_accel;
  wheel[3] = s->odo_speed[0];
  wheel[4] = s->odo_speed[1];
  wheel[5] = EDUBAL_R(0.0);
}

/* --------------------------------------------------------------------- tilt estimator */
void edubal_fw_tilt_step(edubal_fw_state_t *s, const edubal_fw_config_t *cfg,
                         const edubal_real accel[3], edubal_real w) {
  const edubal_real theta_acc = FW_ATAN2(-accel[0], accel[2]);
  const edubal_real h = cfg->tilt_h;
  edubal_real theta = s->tilt_theta, bias = s->tilt_bias;
  if (cfg->estimator == EDUBAL_TILT_KALMAN) {
    if (s->tilt_started == EDUBAL_R(0.0)) {
      theta = theta_acc;
    } else {
      const edubal_real theta_pred = theta + h * (w - bias);
      const edubal_real innovation = theta_acc - theta_pred;
      theta = theta_pred + cfg->kalman_l0 * innovation;
      bias = bias + cfg->kalman_l1 * innovation;
    }
    s->tilt_theta = theta;
    s->tilt_bias = bias;
    s->tilt_out[0] = theta;
    s->tilt_out[1] = w - bias;
  } else {
    const edubal_real a = cfg->tilt_blend;
    theta = s->tilt_started == EDUBAL_R(0.0)
                ? theta_acc
                : a * (s->tilt_theta + h * w) + (EDUBAL_R(1.0) - a) * theta_acc;
    s->tilt_theta = theta;
    s->tilt_out[0] = theta;
    s->tilt_out[1] = w;
  }
  s->tilt_started = EDUBAL_R(1.0);
}

/* ---------------------------------------------------------------- controller chain */
void edubal_fw_inputs_step(edubal_fw_state_t *s, const edubal_fw_config_t *cfg,
                           const edubal_real wheel[6], const edubal_real tilt[2],
                           const edubal_real command[4], edubal_real enable) {
  const edubal_real theta = tilt[0], theta_dot = tilt[1];
  const edubal_real theta_ref = command[0], p_ref = command[1], v_ref = command[2];
  const edubal_real phi = wheel[0], phi_dot = wheel[1];
  edubal_real target;
  int32_t i;
  if (enable <= EDUBAL_R(0.0)) {
    for (i = 0; i < 4; ++i) s->ci_y[i] = EDUBAL_R(0.0);
    s->ci_v_integral = EDUBAL_R(0.0);
    s->ci_phi_origin = phi;
    s->ci_xhat[0] = EDUBAL_R(0.0);
    s->ci_xhat[1] = phi_dot;
    s->ci_xhat[2] = theta - cfg->theta_eq;
    s->ci_xhat[3] = theta_dot;
    return;
  }
  s->ci_v_integral += v_ref * cfg->control_period;
  target = p_ref + s->ci_v_integral;
  s->ci_xhat[0] = phi - s->ci_phi_origin;
  s->ci_xhat[1] = phi_dot;
  s->ci_xhat[2] = theta - cfg->theta_eq;
  s->ci_xhat[3] = theta_dot;
  s->ci_y[0] = s->ci_xhat[0] - target / cfg->wheel_radius;
  s->ci_y[1] = s->ci_xhat[1] - v_ref / cfg->wheel_radius;
  s->ci_y[2] = s->ci_xhat[2] - theta_ref;
  s->ci_y[3] = s->ci_xhat[3];
}

static void fw_lti_step(edubal_fw_state_t *s, const edubal_fw_config_t *cfg,
                        const edubal_real y[EDUBAL_FW_MAX_LAW_INPUTS]) {
  const int32_t n = cfg->law_states, m = cfg->law_inputs;
  edubal_real next[EDUBAL_FW_MAX_LAW_STATES];
  edubal_real u = EDUBAL_R(0.0);
  int32_t i, j;
  for (j = 0; j < m; ++j) u += cfg->law_d[j] * y[j];
  for (i = 0; i < n; ++i) u += cfg->law_c[i] * s->law_x[i];
  for (i = 0; i < n; ++i) {
    edubal_real acc = EDUBAL_R(0.0);
    for (j = 0; j < n; ++j) acc += cfg->law_a[i * n + j] * s->law_x[j];
    for (j = 0; j < m; ++j) acc += cfg->law_b[i * m + j] * y[j];
    next[i] = acc;
  }
  s->law_u = u;
  for (i = 0; i < n; ++i) s->law_x[i] = next[i];
}

static void fw_pid_step(edubal_fw_state_t *s, const edubal_pid_config_t *c, const edubal_real y[4]) {
  const edubal_real h = c->period;
  const edubal_real z = s->law_x[0], e_d_prev = s->law_x[1], e_prev = s->law_x[2];
  const edubal_real theta_cmd = -c->kp_position * c->wheel_radius * (y[0] + y[2]);
  const edubal_real e = y[2] - theta_cmd;
  edubal_real e_d, u_unsat, u;
  int32_t winding_up, hold;
  if (c->derivative_rate)
    e_d = y[3];
  else
    e_d = c->alpha * e_d_prev + (EDUBAL_R(1.0) - c->alpha) * (e - e_prev) / h;
  u_unsat = c->kp * e + c->ki * z + c->kd * e_d + c->speed_gain * y[1];
  u = fw_min(fw_max(u_unsat, -c->u_limit), c->u_limit);
  winding_up = FW_ABS(u_unsat) > c->u_limit && fw_sign(e) == fw_sign(u_unsat);
  /* No integral action: the integrator stays at zero (no hidden marginal mode). */
  hold = winding_up || c->ki == EDUBAL_R(0.0);
  s->law_u = u;
  s->law_x[0] = hold ? z : z + h * e;
  s->law_x[1] = e_d;
  s->law_x[2] = e;
}

void edubal_fw_law_step(edubal_fw_state_t *s, const edubal_fw_config_t *cfg,
                        const edubal_real y[4], const edubal_real command[4], edubal_real enable) {
  int32_t i;
  if (enable <= EDUBAL_R(0.0)) {
    s->law_u = EDUBAL_R(0.0);
    for (i = 0; i < EDUBAL_FW_MAX_LAW_STATES; ++i) s->law_x[i] = EDUBAL_R(0.0);
    return;
  }
  if (cfg->law == EDUBAL_LAW_PID) {
    fw_pid_step(s, &cfg->pid, y);
  } else {
    edubal_real yc[EDUBAL_FW_MAX_LAW_INPUTS];
    for (i = 0; i < 4; ++i) {
      yc[i] = y[i];
      yc[4 + i] = command[i];
    }
    fw_lti_step(s, cfg, yc);
  }
}

void edubal_fw_delay_step(edubal_fw_state_t *s, const edubal_fw_config_t *cfg, edubal_real u,
                          edubal_real enable) {
  const int32_t d = cfg->delay_samples;
  int32_t i;
  if (enable <= EDUBAL_R(0.0)) {
    for (i = 0; i <= d; ++i) s->delay[i] = EDUBAL_R(0.0);
    return;
  }
  if (d == 0) {
    s->delay[0] = u;
    return;
  }
  for (i = 0; i < d; ++i) s->delay[i] = s->delay[i + 1];
  s->delay[d] = u;
}

/* ------------------------------------------------------------------ wheel-speed PI */
void edubal_fw_pi_step(edubal_fw_state_t *s, const edubal_fw_config_t *cfg,
                       const edubal_real ref[2], const edubal_real speed[2], edubal_real enable) {
  const edubal_real scale = fw_min(fw_max(enable, EDUBAL_R(0.0)), EDUBAL_R(1.0));
  const edubal_real limit = cfg->voltage_limit;
  int32_t j;
  if (scale <= EDUBAL_R(0.0) || scale != scale) {
    for (j = 0; j < 2; ++j) s->pi_z[j] = s->pi_v[j] = EDUBAL_R(0.0);
    return;
  }
  for (j = 0; j < 2; ++j) {
    const edubal_real e = ref[j] - speed[j];
    const edubal_real z = s->pi_z[j];
    const edubal_real v_unsat = cfg->pi_kp * e + z;
    const edubal_real v = fw_min(fw_max(v_unsat, -limit), limit);
    const int32_t winding_up = FW_ABS(v_unsat) > limit && fw_sign(e) == fw_sign(v_unsat);
    s->pi_z[j] = winding_up ? z : z + cfg->pi_ki * cfg->h * e;
    /* Fail safe: a voltage that is not a number is no voltage. */
    s->pi_v[j] = isfinite(v) ? scale * v : EDUBAL_R(0.0);
  }
}

/* ------------------------------------------------------------------- supervisor */
edubal_real edubal_fw_enable_scale(const edubal_supervisor_state_t *x,
                                   const edubal_fw_config_t *cfg) {
  const edubal_real soft = cfg->supervisor.soft_start_time;
  if (x->mode != (edubal_real)EDUBAL_MODE_RUNNING) return EDUBAL_R(0.0);
  if (soft <= EDUBAL_R(0.0)) return EDUBAL_R(1.0);
  return fw_min(EDUBAL_R(1.0), x->run_time / soft);
}

void edubal_fw_status(const edubal_supervisor_state_t *x, const edubal_fw_config_t *cfg,
                      edubal_real status[8]) {
  int32_t i;
  status[0] = x->mode == (edubal_real)EDUBAL_MODE_RUNNING ? EDUBAL_R(1.0) : EDUBAL_R(0.0);
  status[1] = x->mode;
  for (i = 0; i < 4; ++i) status[2 + i] = x->fault[i];
  status[6] = x->battery_warning;
  status[7] = edubal_fw_enable_scale(x, cfg);
}

void edubal_fw_supervisor_step(edubal_supervisor_state_t *x, const edubal_fw_config_t *cfg,
                               const edubal_real tilt[2], const edubal_real wheel[6],
                               const edubal_real accel[3], const edubal_real *cells,
                               const edubal_real buttons[4]) {
  const edubal_supervisor_config_t *c = &cfg->supervisor;
  const edubal_real h = c->h;
  const edubal_real theta = tilt[0], theta_dot = tilt[1];
  const int32_t n_cells = cfg->cells;
  int32_t sensor_ok = 1, button, pressed, inside, battery_empty, i;
  edubal_real low;
  for (i = 0; i < 2; ++i) sensor_ok &= isfinite(tilt[i]) != 0;
  for (i = 0; i < 6; ++i) sensor_ok &= isfinite(wheel[i]) != 0;
  for (i = 0; i < 3; ++i) sensor_ok &= isfinite(accel[i]) != 0;
  for (i = 0; i < n_cells; ++i) sensor_ok &= isfinite(cells[i]) != 0;
  for (i = 0; i < 4; ++i) sensor_ok &= isfinite(buttons[i]) != 0;
  low = cells[0];
  for (i = 1; i < n_cells; ++i) {
    if (cells[i] != cells[i]) low = cells[i]; /* numpy's min: NaN wins */
    else if (cells[i] < low) low = cells[i];
  }
  /* Battery warning with 50 mV hysteresis, independent of the mode. */
  if (low < c->warning_v)
    x->battery_warning = EDUBAL_R(1.0);
  else if (low > c->warning_v + EDUBAL_R(0.05))
    x->battery_warning = EDUBAL_R(0.0);
  x->battery_time = (sensor_ok && low < c->cutoff_v) ? x->battery_time + h : EDUBAL_R(0.0);
  battery_empty = x->battery_time >= c->battery_persistence;
  /* Slip monitor: world-horizontal IMU acceleration against the wheels' acceleration. */
  if (sensor_ok) {
    const edubal_real cs = FW_COS(theta), sn = FW_SIN(theta);
    const edubal_real a_imu = accel[0] * cs + accel[2] * sn;
    edubal_real a_wheels = c->wheel_radius * wheel[2];
    if (c->slip_model_full) {
      const edubal_real theta_dd = (theta_dot - x->rate_prev) / h;
      a_wheels += (theta_dd * (c->wheel_radius + c->imu_lz * cs - c->imu_lx * sn) -
                   theta_dot * theta_dot * (c->imu_lx * cs + c->imu_lz * sn));
    }
    x->rate_prev = theta_dot;
    x->wheel_accel_filtered =
        c->beta_imu * x->wheel_accel_filtered + (EDUBAL_R(1.0) - c->beta_imu) * a_wheels;
    x->slip_filtered = c->beta_slip * x->slip_filtered +
                       (EDUBAL_R(1.0) - c->beta_slip) * (a_imu - x->wheel_accel_filtered);
    x->slip_speed = c->slip_leak * x->slip_speed + h * (a_imu - x->wheel_accel_filtered);
  }
  button = sensor_ok && buttons[c->rearm_button] > EDUBAL_R(0.5);
  pressed = button && x->button_prev < EDUBAL_R(0.5);
  x->button_prev = button ? EDUBAL_R(1.0) : EDUBAL_R(0.0);
  inside = sensor_ok && c->theta_min < theta && theta < c->theta_max;

  if (x->mode == (edubal_real)EDUBAL_MODE_RUNNING) {
    int32_t slipping, sensor_fault, angle_fault, slip_fault;
    x->run_time += h;
    x->slip_time = FW_ABS(x->slip_filtered) > c->slip_threshold ? x->slip_time + h : EDUBAL_R(0.0);
    slipping = x->slip_time >= c->slip_persistence || FW_ABS(x->slip_speed) > c->slip_speed_threshold;
    sensor_fault = !sensor_ok;
    angle_fault = sensor_ok && !inside;
    slip_fault = sensor_ok && slipping;
    if (sensor_fault || angle_fault || slip_fault || battery_empty) {
      x->fault[EDUBAL_FAULT_SENSOR] = sensor_fault ? EDUBAL_R(1.0) : EDUBAL_R(0.0);
      x->fault[EDUBAL_FAULT_ANGLE] = angle_fault ? EDUBAL_R(1.0) : EDUBAL_R(0.0);
      x->fault[EDUBAL_FAULT_SLIP] = slip_fault ? EDUBAL_R(1.0) : EDUBAL_R(0.0);
      x->fault[EDUBAL_FAULT_BATTERY] = battery_empty ? EDUBAL_R(1.0) : EDUBAL_R(0.0);
      x->mode = (edubal_real)EDUBAL_MODE_OFF;
      x->run_time = x->still_time = x->slip_time = EDUBAL_R(0.0);
    }
    return;
  }
  /* OFF: wait for an explicit re-arm. */
  {
    const int32_t upright = sensor_ok && FW_ABS(theta - c->theta_eq) < c->rearm_angle;
    const int32_t still = sensor_ok && FW_ABS(theta_dot) < c->rearm_rate &&
                          FW_ABS(wheel[1]) < c->rearm_rate;
    const int32_t battery_ok = sensor_ok && low >= c->cutoff_v;
    const int32_t auto_ok = x->fault[EDUBAL_FAULT_SLIP] == EDUBAL_R(0.0) &&
                            x->fault[EDUBAL_FAULT_BATTERY] == EDUBAL_R(0.0);
    x->still_time = (upright && still) ? x->still_time + h : EDUBAL_R(0.0);
    if (battery_ok && ((auto_ok && x->still_time >= c->rearm_time) || (pressed && inside))) {
      x->mode = (edubal_real)EDUBAL_MODE_RUNNING;
      x->run_time = x->still_time = x->slip_time = x->slip_speed = EDUBAL_R(0.0);
      for (i = 0; i < 4; ++i) x->fault[i] = EDUBAL_R(0.0);
    }
  }
}

/* ------------------------------------------------------------------------ one tick */
void edubal_fw_tick(edubal_fw_state_t *s, const edubal_fw_config_t *cfg,
                    const edubal_fw_inputs_t *in, edubal_fw_outputs_t *out) {
  const edubal_real enable = edubal_fw_enable_scale(&s->sup, cfg);
  const uint32_t k = s->tick;
  edubal_real wheel[6], refs[2], u;
  int32_t i;
  edubal_fw_odometry_step(s, cfg, in->wheel_angle);
  edubal_fw_odometry_output(s, wheel);
  if (k % (uint32_t)cfg->imu_every == 0u) edubal_fw_tilt_step(s, cfg, in->accel, in->gyro[1]);
  if (k % (uint32_t)cfg->control_every == 0u) {
    edubal_fw_inputs_step(s, cfg, wheel, s->tilt_out, in->command, enable);
    edubal_fw_law_step(s, cfg, s->ci_y, in->command, enable);
    edubal_fw_delay_step(s, cfg, s->law_u, enable);
  }
  u = s->delay[0];
  refs[0] = u - cfg->yaw_gain * in->command[3];
  refs[1] = u + cfg->yaw_gain * in->command[3];
  edubal_fw_pi_step(s, cfg, refs, wheel + 3, enable);
  edubal_fw_supervisor_step(&s->sup, cfg, s->tilt_out, wheel, in->accel, in->cells, in->buttons);
  s->tick = k + 1u;
  if (out) {
    for (i = 0; i < 2; ++i) out->motor_voltage[i] = s->pi_v[i];
    edubal_fw_status(&s->sup, cfg, out->status);
    for (i = 0; i < 4; ++i) out->estimated_state[i] = s->ci_xhat[i];
    out->tilt[0] = s->tilt_out[0];
    out->tilt[1] = s->tilt_out[1];
    out->wheel_speed_ref = s->delay[0];
  }
}
