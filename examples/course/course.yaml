# The course's requirements, shared by every student spec (each names it: base: ../../course.yaml).
# Alone, a student's spec may add to them; the TA verifies with --base course.yaml, which takes
# only each spec's name and controller and judges everything else by this file (docs/course.md).
# The Python firmware is judged, so every controller type (gus's LeafSystem too) can be handed
# in; a course whose students run their controllers on real EduBals adds `firmware: c` (the C
# firmware in float32, as the robot runs it), which takes only linear and PID laws.
uncertainty:                       # the lab's robots differ: length, mass, servo time constant
  - {key: robot.l, low: 0.080, high: 0.095}
  - {key: robot.m, low: 0.90, high: 1.00}
  - {key: servo.t_em, low: 0.09, high: 0.11}
monte_carlo: {samples: 2000, seed: 0, as_run_samples: 100}
requirements:
  gain_margin_upper_db: {min: 1.5, model: both}   # every loop-breaking point of both models
  gain_margin_lower_db: {min: 2, model: both}
  phase_margin_deg: {min: 18, model: both}
  disk_margin: {min: 0.15, model: both}
  multiloop_disk_margin: 0.1                       # all four sensors at once, both models
  stable_over_box: true                            # ideal worst case and the firmware on the box
  min_stability_probability: 0.99
  scenarios: [paper-fig7, siso-step]               # the firmware on the nonlinear robot
