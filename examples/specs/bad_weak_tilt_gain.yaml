# A deliberately bad controller: the tilt gains are far too weak. Its sampled-data loop with
# the compute delay is unstable, and it fails the requirements a course would set.
name: bad-weak-tilt-gain
controller: {type: lqr4, K: [-0.1, -2.0, -40.0, -6.0], rate_hz: 200, delay_samples: 1}
uncertainty:
  - {key: robot.l, low: 0.075, high: 0.095}
  - {key: servo.t_em, low: 0.085, high: 0.115}
monte_carlo: {samples: 5000, seed: 0}
requirements:
  gain_margin_lower_db: 3
  phase_margin_deg: 30
  disk_margin: 0.3
  stable_over_box: true
  min_certified_tilt_deg: 10
  scenarios: [paper-fig7]
