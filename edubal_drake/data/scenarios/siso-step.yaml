# Paper Sec. 3.1: the P position loop (Kp = 0.58) around the 3-state LQR, a 0.2 m step:
# the axle first moves back (the non-minimum-phase zero of G(s)), then reaches the target.
name: siso-step
description: P position loop (Kp = 0.58) on the 3-state LQR, 0.2 m step (Sec. 3.1)
duration: 10.0
plant: rolling
controller: {type: lqr3_siso}
commands:
  - {at: 0.0, position: 0.0}
  - {at: 1.0, position: 0.2}
criteria:
  - no_trip: {faults: [angle]}
  - nonminimum_phase_undershoot: {at_least: 0.002, ratio_min: 0.5, ratio_max: 2.0}
  - final_position: {target: 0.2, tolerance: 0.02}
