# jo: LQR weights with a very expensive input (R = 30000): a sluggish robot that drifts away.
name: jo
base: ../../course.yaml
controller:
  type: lqr
  states: 4
  Q: [200.0, 20.0, 100.0, 1.0]
  R: [[30000.0]]
  design: dlqr
  rate_hz: 200
  delay_samples: 1
