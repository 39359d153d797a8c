# A 15 N shove topples the robot (the LQR recovers from any tilt inside the limits): the
# angle limiter trips, the motors stay off. Contact model, so the bumpers hit the ground.
name: fall
description: a 15 N shove topples the robot, the angle limiter trips, motors stay off
duration: 2.5
plant: contact
disturbances:
  - push: {start: 0.5, duration: 0.2, force: [15.0, 0.0, 0.0], height: 0.15}
criteria:
  - trips: {fault: angle, within: 0.01, of: estimate_outside_limits}
  - motors_off_after_trip: {fault: angle}
  - final_tilt: {min_deg: 60.0}
