# A given state-feedback row (type state_feedback), u = -K (phi, phi_dot, theta, theta_dot):
# the continuous LQR of Q = diag(200, 20, 100, 1), R = 300, run at 200 Hz with one sample of delay.
controller:
  type: state_feedback
  K: [-0.816, -2.38, -102.273, -16.969]
  rate_hz: 200
  delay_samples: 1
