# lea: anna's LQR, but her controller code takes two samples (10 ms) before its output applies:
# the upper gain margin of the loop as it runs is too small.
name: lea
base: ../../course.yaml
controller:
  type: lqr
  states: 4
  Q: [200.0, 20.0, 100.0, 1.0]
  R: [[300.0]]
  design: dlqr
  rate_hz: 200
  delay_samples: 2
