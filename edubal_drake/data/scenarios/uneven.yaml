name: uneven
description: driving at 0.3 m/s over two 2 mm bumps (contact model)
duration: 5.5
plant: contact
ground:
  bumps:
    - {x: 0.3, height: 0.002, length: 0.2}
    - {x: 0.8, height: 0.002, length: 0.2}
commands:
  - {at: 0.5, velocity: 0.3}
criteria:
  # Over both bumps: past the second one's far edge (0.9 m) and up on them.
  - travels: {at_least: 1.0}
  - axle_rises: {at_least: 0.0015}
  - no_trip: {faults: [angle, slip]}
  - tilt_beside_flat_floor: {max_extra_deg: 3.0}
