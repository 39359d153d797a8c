# dana: lead-lag terms per signal (type transfer_function).
name: dana
base: ../../course.yaml
controller:
  type: transfer_function
  domain: s
  discretization: tustin
  terms:
    phi: {num: [0.816, 0.3], den: [1.0, 0.0]}
    phi_dot: {num: [2.38], den: [1.0]}
    theta: {num: [102.273], den: [1.0]}
    theta_dot: {num: [16.969], den: [0.003978873577297384, 1.0]}
  rate_hz: 200
  delay_samples: 1
