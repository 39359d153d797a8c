# A 10 mAh battery at 5 % charge discharges within the run: the warning comes, then the
# cut-off, only after a cell stayed below the cut-off voltage for the persistence time.
name: low-battery
description: a nearly empty battery, warning then cut-off
duration: 8.0
plant: rolling
params: {battery.capacity_ah: 0.01, battery.initial_soc: 0.05}
criteria:
  - warns_before_cutoff: {}
  - trips: {fault: battery}
  - cutoff_only_after_persistence: {}
  - motors_off_after_trip: {fault: battery}
