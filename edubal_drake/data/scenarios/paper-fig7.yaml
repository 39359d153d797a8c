# Paper Fig. 7: the 4-state LQR recovers from x0 = (phi, phi_dot, theta, theta_dot) =
# (-55 deg, 0, 5 deg, 0), with an overshoot in phi. No backlash, as in the paper's simulation.
name: paper-fig7
description: LQR 4-state recovers from x0 = (-55 deg, 0, 5 deg, 0) (paper Fig. 7)
duration: 12.0
plant: rolling
controller: {type: lqr4}
params: {motor.backlash_deg: 0.0}
initial: {tilt_deg: 5.0, wheel_angle_deg: -55.0}
criteria:
  - no_trip: {faults: [angle, slip]}
  # Whether a controller overshoots is its linear model's to say; where it does, the peaks
  # must coincide.
  - matches_linear_model: {overshoot_deg: 1.0, peak_time_tolerance: 0.5}
  - settles: {within_deg: 1.0, by: 1.5}
  # Recovers: |phi(end)| < |phi0| / 2.
  - final_wheel_angle: {max_deg: 27.5}
