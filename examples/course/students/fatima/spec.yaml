# fatima: an observer and LQR from two sensors (type observer, LQG).
name: fatima
base: ../../course.yaml
controller:
  type: observer
  Q: [200.0, 20.0, 100.0, 1.0]
  R: [[300.0]]
  integral_weight: 10.0
  process_noise: [1.0e-6, 1.0, 1.0e-6, 10.0]   # per sample, on (phi, phi_dot, theta, theta_dot)
  measurement_noise: [1.0e-6, 1.0e-5]         # phi [rad^2], theta [rad^2]
  rate_hz: 200
  delay_samples: 1
