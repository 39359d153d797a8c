# The paper's full-state LQR (Sec. 3.2) as the firmware runs it: discrete LQR at 200 Hz with a
# one-sample compute delay, checked over +-10 % parameter uncertainty. The margin numbers apply
# to every loop-breaking point of the as-run model (motors, sensors, estimators, 1 kHz PI
# loops): this spec FAILS there (upper gain and delay margins, and the phase margin at the
# wheel-speed sensor falls just short of 30 deg: the table in docs/verification.md, generated
# by tools/docs_numbers.py), the finding of docs/verification.md. paper_lqr4_ideal.yaml holds
# the paper's own model to them.
name: paper-lqr4
controller: {type: lqr4, rate_hz: 200, delay_samples: 1, design: dlqr}
uncertainty:
  - {key: robot.l, low: 0.075, high: 0.095}
  - {key: robot.m, low: 0.85, high: 1.05}
  - {key: servo.t_em, low: 0.085, high: 0.115}
  - {key: servo.K, low: 0.9, high: 1.1}
monte_carlo: {samples: 20000, seed: 0}
requirements:
  gain_margin_upper_db: 6
  gain_margin_lower_db: 3
  phase_margin_deg: 30
  delay_margin_samples: 1
  disk_margin: 0.3
  multiloop_disk_margin: 0.1
  stable_over_box: true
  min_stability_probability: 0.999
  min_certified_tilt_deg: 10
  scenarios: [paper-fig7]
