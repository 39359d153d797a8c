# ben: a gain row of his own (type state_feedback).
name: ben
base: ../../course.yaml
controller:
  type: state_feedback
  K: [-0.816, -2.38, -102.273, -16.969]
  rate_hz: 200
  delay_samples: 1
