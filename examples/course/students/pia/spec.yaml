# pia: an H-infinity position loop around the paper's 3-state LQR (type hinf), mixed sensitivity
# on the position loop with a disturbance on the tilt command.
name: pia
base: ../../course.yaml
controller:
  type: hinf
  W1: {num: [0.5, 0.3], den: [1.0, 0.03]}
  W2: {num: [0.1], den: [1.0]}
  W3: {num: [0.2, 0.5], den: [0.002, 1.0]}
  Wd: {num: [0.1], den: [1.0]}
  rate_hz: 200
  delay_samples: 1
