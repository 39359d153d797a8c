# The SISO position loop (Sec. 3.1): 3-state LQR inside the P position loop, Kp = 0.58.
# The margin numbers apply to every point of the as-run model, where it fails them
# (docs/verification.md).
name: paper-siso
controller: {type: lqr3_siso, kp_position: 0.58, rate_hz: 200, delay_samples: 0, design: dlqr}
uncertainty:
  - {key: robot.l, low: 0.075, high: 0.095}
  - {key: servo.t_em, low: 0.085, high: 0.115}
monte_carlo: {samples: 5000, seed: 0}
requirements:
  gain_margin_upper_db: 6
  gain_margin_lower_db: 3
  phase_margin_deg: 25
  delay_margin_samples: 1
  stable_over_box: true
  min_certified_tilt_deg: 10
  scenarios: [siso-step]
