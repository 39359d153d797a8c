# An LQR that chases the position with a cheap input (Q_phi = 1000, R = 1): stable on the
# paper's model with thin margins, unstable as the robot runs it.
# A broken variant: edubal verify must fail it (exit 1).
name: lqr-weights-broken
controller: {type: lqr, states: 4, Q: [1000.0, 1.0, 1.0, 0.01], R: [[1.0]], rate_hz: 200, delay_samples: 1}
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
