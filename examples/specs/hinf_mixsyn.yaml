# H-infinity mixed sensitivity: a position loop synthesized around the paper's 3-state LQR
# (examples/controllers/hinf_mixsyn.yaml).
# Passes every requirement on both models (the paper's ideal model and the loop as it runs).
name: hinf-mixsyn
controller:
  type: hinf
  W1: {num: [0.5, 0.3], den: [1.0, 0.03]}    # on S:   |S| <= 2, position bandwidth ~0.3 rad/s
  W2: {num: [0.1], den: [1.0]}               # on K S: at most 10 rad of tilt command per metre
  W3: {num: [0.2, 0.5], den: [0.002, 1.0]}   # on T:   |T| <= 2, below 1 above ~4.3 rad/s
  Wd: {num: [0.1], den: [1.0]}               # input disturbance on the tilt command (no cancellation)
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
