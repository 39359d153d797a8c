name: backlash
description: 1 deg gearbox backlash while balancing, a limit cycle
duration: 6.0
plant: rolling
params: {motor.backlash_deg: 1.0}
criteria:
  - no_trip: {faults: [angle]}
  - limit_cycle: {after: 2.0, at_least: 0.2, times_without_backlash: 5.0}
  - stays_within: {distance: 0.3}
