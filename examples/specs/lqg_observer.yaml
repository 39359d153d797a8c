# LQG: Kalman filter on phi and theta only, LQR with integral action.
# Passes every requirement on both models (the paper's ideal model and the loop as it runs).
name: lqg-observer
controller:
  type: observer
  Q: [200.0, 20.0, 100.0, 1.0]
  R: [[300.0]]
  integral_weight: 10.0
  process_noise: [1.0e-6, 1.0, 1.0e-6, 10.0]   # per sample, on (phi, phi_dot, theta, theta_dot)
  measurement_noise: [1.0e-6, 1.0e-5]         # phi [rad^2], theta [rad^2]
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
