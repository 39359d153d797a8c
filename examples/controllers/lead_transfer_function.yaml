# Transfer functions per signal (type transfer_function), u = sum G_i(s) y_i: the continuous LQR
# of Q = diag(200, 20, 100, 1), R = 300, with a PI on the wheel angle (0.816 + 0.3 / s: no
# position offset from backlash) and the tilt rate through a first-order lag
# 1 / (1 + s / (2 pi 40 Hz)) against gyro noise. Sampled by Tustin at 200 Hz.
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
