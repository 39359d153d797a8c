# LQR with your own weights (type lqr): Q on (phi, phi_dot, theta, theta_dot) as its diagonal,
# R on the wheel-speed reference; a discrete LQR of the ZOH-sampled paper model at 200 Hz,
# augmented with the one-sample compute delay. A much heavier weight on phi than the paper's:
# the robot holds and reaches its position within seconds (the paper's LQR needs tens).
controller:
  type: lqr
  states: 4
  Q: [200.0, 20.0, 100.0, 1.0]
  R: [[300.0]]
  design: dlqr
  rate_hz: 200
  delay_samples: 1
