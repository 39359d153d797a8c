# LQG (type observer): only what the robot measures enters, the wheel angle phi and the tilt
# filter's theta; a Kalman filter on the paper's model estimates the rates, the discrete LQR
# (delay-augmented, the weights of lqr_weights.yaml) acts on the estimate, with integral action
# on the wheel angle (without it the gearbox backlash leaves the robot 25 mm short of a 200 mm
# position step: the observer trusts its backlash-free model).
controller:
  type: observer
  Q: [200.0, 20.0, 100.0, 1.0]
  R: [[300.0]]
  integral_weight: 10.0
  process_noise: [1.0e-6, 1.0, 1.0e-6, 10.0]   # per sample, on (phi, phi_dot, theta, theta_dot)
  measurement_noise: [1.0e-6, 1.0e-5]         # phi [rad^2], theta [rad^2]
  rate_hz: 200
  delay_samples: 1
