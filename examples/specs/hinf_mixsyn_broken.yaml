# An H-infinity position loop asked for a fast position response (W1: bandwidth ~6 rad/s,
# near the plant's right-half-plane zero at 6.8 rad/s) with cheap control (W2 = 0.001) and no
# roll-off (no W3): stable on the paper's model, unstable as the robot runs it.
# A broken variant: edubal verify must fail it (exit 1).
name: hinf-mixsyn-broken
controller:
  type: hinf
  W1: {num: [0.5, 6.0], den: [1.0, 0.6]}
  W2: {num: [0.001], den: [1.0]}
  W3: null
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
