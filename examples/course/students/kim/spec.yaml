# kim: lead-lag terms with a tilt-rate filter of 8 ms, too slow for the loop as it runs; her spec
# loosens the course's phase margin to 5 deg, which the TA's --base course.yaml overrules.
name: kim
base: ../../course.yaml
controller:
  type: transfer_function
  domain: s
  discretization: tustin
  terms:
    phi: {num: [0.816, 0.3], den: [1.0, 0.0]}
    phi_dot: {num: [2.38], den: [1.0]}
    theta: {num: [102.273], den: [1.0]}
    theta_dot: {num: [16.969], den: [0.008, 1.0]}
  rate_hz: 200
  delay_samples: 1
requirements:
  phase_margin_deg: {min: 5, model: both}
