name: slippery
description: a 1 m/s drive command on a slippery floor (mu 0.1), the slip monitor trips
duration: 3.0
plant: contact
ground: {friction: 0.1}
commands:
  - {at: 1.0, velocity: 1.0}
criteria:
  - wheels_slip: {at_least: 0.2}
  - trips: {fault: slip, within: 0.3, of: slip}
  - motors_off_after_trip: {fault: slip}
