name: push
description: a 4 N push for 0.1 s at 12 cm while balancing (LQR 4-state)
duration: 5.0
plant: rolling
disturbances:
  - push: {start: 1.0, duration: 0.1, force: [4.0, 0.0, 0.0], height: 0.12}
criteria:
  - tilt_reaches: {deg: 1.0, after: 1.0, before: 2.0}
  - no_trip: {faults: [angle]}
  - settles: {within_deg: 1.5, by: 3.0}
