# anna: an LQR from weights (type lqr), discrete design at 200 Hz.
name: anna
base: ../../course.yaml
controller:
  type: lqr
  states: 4
  Q: [200.0, 20.0, 100.0, 1.0]
  R: [[300.0]]
  design: dlqr
  rate_hz: 200
  delay_samples: 1
