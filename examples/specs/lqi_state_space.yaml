# A dynamic state-space law: LQR with integral action on the wheel angle.
# Passes every requirement on both models (the paper's ideal model and the loop as it runs).
name: lqi-state-space
controller:
  type: state_space
  rate_hz: 200.0
  delay_samples: 1
  A:
  - [-0.06600023327766034, 0.05585880641129123]
  - [0.0, 1.0]
  B:
  - [0.8819962269287429, 2.441161708791504, 104.70879839548404, 17.373316479124064]
  - [0.005, 0, 0, 0]
  C:
  - [-0.06600023327766034, 0.05585880641129123]
  D:
  - [0.8819962269287429, 2.441161708791504, 104.70879839548404, 17.373316479124064]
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
