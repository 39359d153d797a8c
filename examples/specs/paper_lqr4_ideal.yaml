# The paper's full-state LQR judged on the paper's own model only (first-order servo, exact
# states, sampled at 200 Hz with a one-sample compute delay): what the paper's analysis can
# promise. examples/specs/paper_lqr4.yaml judges the same controller as the firmware runs it.
name: paper-lqr4-ideal
controller: {type: lqr4, rate_hz: 200, delay_samples: 1, design: dlqr}
uncertainty:
  - {key: robot.l, low: 0.075, high: 0.095}
  - {key: servo.t_em, low: 0.085, high: 0.115}
monte_carlo: {samples: 5000, seed: 0}
requirements:
  gain_margin_upper_db: {min: 6, at: [plant_input], model: ideal}
  gain_margin_lower_db: {min: 3, at: [plant_input], model: ideal}
  phase_margin_deg: {min: 30, at: [plant_input, "sensor:theta"], model: ideal}
  delay_margin_samples: {min: 1, at: [plant_input], model: ideal}
  disk_margin: {min: 0.3, at: [plant_input], model: ideal}
  stable_over_box: true
  stable_over_box_model: ideal
  scenarios: [paper-fig7]
