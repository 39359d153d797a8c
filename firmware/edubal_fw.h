/*
 * edubal_fw.h - the EduBal firmware's control core in portable C99 (docs/firmware.md).
 *
 * One call a 1 kHz tick (edubal_fw_tick), in the timer interrupt's order:
 *   1. odometry from the encoder angles; the tilt estimator (Kalman or complementary) every
 *      imu_every ticks; every control_every ticks the controller's inputs, the law (LTI or PID)
 *      and the compute delay line - all with the supervisor's enable of the previous tick;
 *   2. the per-wheel speed references (yaw mixing) and the two PI voltages (limit, anti-windup);
 *   3. the safety supervisor's sample from this tick's estimates.
 * It is the same algorithm, operation for operation, as the Python firmware's kernels
 * (edubal_drake/systems/fused_firmware.py), so the two can be compared tick by tick.
 *
 * Arithmetic: edubal_real, which is float (32 bit, what the robot's single-precision FPU
 * computes) unless EDUBAL_REAL is defined (the host's equivalence build uses double). Literals
 * go through EDUBAL_R() so that no expression is promoted to double (-Wdouble-promotion).
 * No allocation, no globals, no libc beyond <stdint.h>, <string.h>, <math.h>; nothing assumes
 * an 8-bit char (the C2000 has 16-bit char and no uint8_t): only int32_t/uint32_t and reals.
 */
#ifndef EDUBAL_FW_H
#define EDUBAL_FW_H

#include <stdint.h>

#ifndef EDUBAL_REAL
#define EDUBAL_REAL float
#define EDUBAL_REAL_IS_FLOAT 1
#endif
typedef EDUBAL_REAL edubal_real;

#ifdef EDUBAL_REAL_IS_FLOAT
#define EDUBAL_R(x) ((float)(x##f))
#else
#define EDUBAL_R(x) ((edubal_real)(x))
#endif

/* Fixed capacities (no allocation): a law of at most 16 states on at most 8 inputs
 * (y and the command), a compute delay of at most 16 controller samples, 8 battery cells. */
#define EDUBAL_FW_MAX_LAW_STATES 16
#define EDUBAL_FW_MAX_LAW_INPUTS 8
#define EDUBAL_FW_MAX_DELAY 16
#define EDUBAL_FW_MAX_CELLS 8
#define EDUBAL_FW_BUTTONS 4

enum edubal_estimator { EDUBAL_TILT_COMPLEMENTARY = 0, EDUBAL_TILT_KALMAN = 1 };
enum edubal_law_kind { EDUBAL_LAW_LTI = 0, EDUBAL_LAW_PID = 1 };
enum edubal_mode { EDUBAL_MODE_OFF = 0, EDUBAL_MODE_RUNNING = 1 };
enum edubal_fault { EDUBAL_FAULT_ANGLE = 0, EDUBAL_FAULT_SLIP = 1, EDUBAL_FAULT_BATTERY = 2,
                    EDUBAL_FAULT_SENSOR = 3 };

/* PID on the tilt with a P position loop (edubal_drake/systems/controllers.py, PidController). */
typedef struct {
  edubal_real kp, ki, kd, speed_gain, kp_position, wheel_radius, u_limit;
  int32_t derivative_rate; /* 1: e_d is the measured rate; 0: filtered difference */
  edubal_real alpha;       /* derivative low-pass pole exp(-2 pi f h) */
  edubal_real period;      /* [s] */
} edubal_pid_config_t;

/* Safety supervisor (edubal_drake/systems/supervisor.py). */
typedef struct {
  edubal_real h;                      /* its sample period: the PI period [s] */
  edubal_real warning_v, cutoff_v;    /* cell voltages [V] */
  edubal_real battery_persistence;    /* [s] */
  edubal_real wheel_radius;           /* [m] */
  edubal_real imu_lx, imu_lz;         /* IMU position in the body frame [m] */
  int32_t slip_model_full;            /* 1: body rotation in the expected acceleration */
  edubal_real beta_imu, beta_slip;    /* first-order filter poles */
  edubal_real slip_leak;              /* exp(-h / slip_speed_window) */
  int32_t rearm_button;               /* index of the re-arm button (0..3) */
  edubal_real theta_min, theta_max;   /* angle limiter [rad] */
  edubal_real slip_threshold;         /* [m/s^2] */
  edubal_real slip_persistence;       /* [s] */
  edubal_real slip_speed_threshold;   /* [m/s] */
  edubal_real theta_eq;               /* [rad] */
  edubal_real rearm_angle, rearm_rate, rearm_time; /* [rad], [rad/s], [s] */
  edubal_real soft_start_time;        /* [s] */
  int32_t start_armed;                /* boot RUNNING, already through the soft start */
} edubal_supervisor_config_t;

/* Everything the firmware is built with: rates, filters, the law, limits. */
typedef struct {
  edubal_real h;                  /* PI / odometry period: one tick [s] */
  int32_t imu_every;              /* ticks per IMU sample (>= 1) */
  int32_t control_every;          /* ticks per controller sample (>= 1) */
  edubal_real odometry_beta;      /* speed filter pole exp(-2 pi f h) */
  int32_t estimator;              /* enum edubal_estimator */
  edubal_real tilt_h;             /* the estimator's period [s] */
  edubal_real tilt_blend;         /* complementary: T / (T + h) */
  edubal_real kalman_l0, kalman_l1;
  edubal_real control_period;     /* [s] */
  edubal_real theta_eq;           /* equilibrium body pitch [rad] */
  edubal_real wheel_radius;       /* [m] */
  int32_t law;                    /* enum edubal_law_kind */
  int32_t law_states;             /* n of xc+ = A xc + B y, u = C xc + D y */
  int32_t law_inputs;             /* 4 (y) or 8 (y and the command) */
  edubal_real law_a[EDUBAL_FW_MAX_LAW_STATES * EDUBAL_FW_MAX_LAW_STATES]; /* row major n x n */
  edubal_real law_b[EDUBAL_FW_MAX_LAW_STATES * EDUBAL_FW_MAX_LAW_INPUTS]; /* row major n x m */
  edubal_real law_c[EDUBAL_FW_MAX_LAW_STATES];
  edubal_real law_d[EDUBAL_FW_MAX_LAW_INPUTS];
  edubal_pid_config_t pid;
  int32_t delay_samples;          /* compute delay [controller samples] */
  edubal_real pi_kp, pi_ki;       /* wheel-speed PI [V s/rad, V/rad] */
  edubal_real voltage_limit;      /* [V] */
  edubal_real yaw_gain;           /* track / (2 r) */
  int32_t cells;                  /* battery cells (1..8) */
  edubal_supervisor_config_t supervisor;
  uint32_t spec_hash_hi, spec_hash_lo; /* the verified spec's content hash (export) */
} edubal_fw_config_t;

/* The supervisor's state (the Python layout, in order). */
typedef struct {
  edubal_real mode;
  edubal_real fault[4];
  edubal_real battery_warning;
  edubal_real run_time, still_time, slip_time, battery_time;
  edubal_real slip_filtered, button_prev, rate_prev, wheel_accel_filtered, slip_speed;
} edubal_supervisor_state_t;

/* The firmware's whole state. */
typedef struct {
  /* odometry: last angles, filtered speeds, filtered mean acceleration, started */
  edubal_real odo_angle[2], odo_speed[2], odo_accel, odo_started;
  /* tilt estimator: theta, gyro bias (Kalman), started, last (theta, theta_dot) */
  edubal_real tilt_theta, tilt_bias, tilt_started, tilt_out[2];
  edubal_supervisor_state_t sup;
  /* controller inputs: y, x_hat, phi origin, integrated velocity reference */
  edubal_real ci_y[4], ci_xhat[4], ci_phi_origin, ci_v_integral;
  /* law: u and its states (PID: z, e_d, e_prev) */
  edubal_real law_u, law_x[EDUBAL_FW_MAX_LAW_STATES];
  /* delay line: applied value, pending values oldest first */
  edubal_real delay[EDUBAL_FW_MAX_DELAY + 1];
  /* PI: integrators, voltages */
  edubal_real pi_z[2], pi_v[2];
  uint32_t tick; /* ticks taken */
} edubal_fw_state_t;

/* One tick's inputs: the station's sensors (SI units) and the host's command. */
typedef struct {
  edubal_real wheel_angle[2];   /* encoder angles (left, right) [rad] */
  edubal_real accel[3];         /* specific force, body frame [m/s^2] */
  edubal_real gyro[3];          /* body rates [rad/s] */
  edubal_real cells[EDUBAL_FW_MAX_CELLS]; /* cell voltages [V] (cfg.cells used) */
  edubal_real buttons[EDUBAL_FW_BUTTONS]; /* 1 while pressed */
  edubal_real command[4];       /* theta_ref [rad], position_ref [m], velocity_ref [m/s], yaw_rate [rad/s] */
} edubal_fw_inputs_t;

/* One tick's outputs (the Python firmware's output ports). */
typedef struct {
  edubal_real motor_voltage[2];
  edubal_real status[8];        /* enabled, mode, 4 faults, battery warning, enable scale */
  edubal_real estimated_state[4];
  edubal_real tilt[2];
  edubal_real wheel_speed_ref;
} edubal_fw_outputs_t;

/* Configuration check results (0: fine; otherwise the field that is wrong). */
enum edubal_fw_config_error {
  EDUBAL_CFG_OK = 0, EDUBAL_CFG_PERIOD, EDUBAL_CFG_RATES, EDUBAL_CFG_ESTIMATOR, EDUBAL_CFG_LAW,
  EDUBAL_CFG_LAW_SIZE, EDUBAL_CFG_DELAY, EDUBAL_CFG_CELLS, EDUBAL_CFG_LIMIT, EDUBAL_CFG_BUTTON,
  EDUBAL_CFG_NOT_FINITE
};

/* 0 if cfg can run, else the first problem (a robot that boots with one stays off). */
int32_t edubal_fw_check_config(const edubal_fw_config_t *cfg);
/* The boot state of cfg. */
void edubal_fw_init(edubal_fw_state_t *s, const edubal_fw_config_t *cfg);
/* One tick: s advances; out (may be NULL) holds the tick's outputs, the status that of the
 * supervisor after this tick's sample. */
void edubal_fw_tick(edubal_fw_state_t *s, const edubal_fw_config_t *cfg,
                    const edubal_fw_inputs_t *in, edubal_fw_outputs_t *out);

/* The blocks, each one sample (the analyses linearize them one by one). */
void edubal_fw_odometry_step(edubal_fw_state_t *s, const edubal_fw_config_t *cfg,
                             const edubal_real angle[2]);
void edubal_fw_odometry_output(const edubal_fw_state_t *s, edubal_real wheel[6]);
void edubal_fw_tilt_step(edubal_fw_state_t *s, const edubal_fw_config_t *cfg,
                         const edubal_real accel[3], edubal_real pitch_rate);
void edubal_fw_inputs_step(edubal_fw_state_t *s, const edubal_fw_config_t *cfg,
                           const edubal_real wheel[6], const edubal_real tilt[2],
                           const edubal_real command[4], edubal_real enable);
void edubal_fw_law_step(edubal_fw_state_t *s, const edubal_fw_config_t *cfg,
                        const edubal_real y[4], const edubal_real command[4], edubal_real enable);
void edubal_fw_delay_step(edubal_fw_state_t *s, const edubal_fw_config_t *cfg, edubal_real u,
                          edubal_real enable);
void edubal_fw_pi_step(edubal_fw_state_t *s, const edubal_fw_config_t *cfg,
                       const edubal_real ref[2], const edubal_real speed[2], edubal_real enable);
void edubal_fw_supervisor_step(edubal_supervisor_state_t *x, const edubal_fw_config_t *cfg,
                               const edubal_real tilt[2], const edubal_real wheel[6],
                               const edubal_real accel[3], const edubal_real *cells,
                               const edubal_real buttons[4]);
edubal_real edubal_fw_enable_scale(const edubal_supervisor_state_t *x,
                                   const edubal_fw_config_t *cfg);
void edubal_fw_status(const edubal_supervisor_state_t *x, const edubal_fw_config_t *cfg,
                      edubal_real status[8]);

#endif /* EDUBAL_FW_H */
