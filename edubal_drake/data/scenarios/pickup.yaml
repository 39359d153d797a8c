# Lifted by a hand while balancing (contact model): the slip monitor trips before it is set
# down, and the motors stay off after set-down (no automatic re-arm).
name: pickup
description: lifted by a hand while balancing, the slip monitor trips (contact model)
duration: 5.0
plant: contact
disturbances:
  - hand_lift: {grab: 1.0, lifted: 1.5, set_down: 3.0, release: 3.5, height: 0.15}
criteria:
  - axle_rises: {at_least: 0.1}
  - trips: {fault: slip, after: 1.0, before: 3.0, within: 0.2, of: liftoff}
  - motors_off_after_trip: {fault: slip}
