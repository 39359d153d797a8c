# A scenario a course writes (docs/scenarios.md): pushed while driving slowly.
#   edubal simulate --scenario scenarios/drive_push.yaml [--controller controllers/pid.yaml]
description: pushed while driving slowly, then a turn on the spot
duration: 6.0
plant: rolling
disturbances:
  - push: {start: 1.0, duration: 0.1, force: [3.0, 0.0, 0.0], height: 0.1}
commands:
  - {at: 0.5, velocity: 0.1}
  - {at: 3.0, velocity: 0.0, yaw_rate_deg_s: 45.0}
criteria:
  - tilt_reaches: {deg: 0.5, after: 1.0, before: 2.0}
  - no_trip: {}
  - max_tilt: {deg: 6.0}
  - settles: {within_deg: 2.0, by: 5.0}
  - travels: {at_least: 0.1}
