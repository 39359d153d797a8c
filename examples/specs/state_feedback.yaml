# A given state-feedback row.
# Passes every requirement on both models (the paper's ideal model and the loop as it runs).
name: state-feedback
controller:
  type: state_feedback
  K: [-0.816, -2.38, -102.273, -16.969]
  rate_hz: 200
  delay_samples: 1
uncertainty:
  - {key: robot.l, low: 0.080, high: 0.095}
  - {key: robot.m, low: 0.90, high: 1.00}
  - {key: servo.t_em, low: 0.09, high: 0.11}
monte_carlo: {samples: 2000, seed: 0}
requirements:
  gain_margin_upper_db: {min: 1.5, model: both}   # every loop-breaking point of both models
  gain_margin_lower_db: {min: 2, model: both}
  phase_margin_deg: {min: 18, model: both}
  disk_margin: {min: 0.15, model: both}
  multiloop_disk_margin: 0.1
  stable_over_box: true
  min_stability_probability: 0.99
  scenarios: [paper-fig7, siso-step]
