# emil: a PID on the tilt with wheel-speed and position loops (type pid).
name: emil
base: ../../course.yaml
controller:
  type: pid
  kp: 120.0
  ki: 5.0
  kd: 15.0
  derivative: rate
  speed_gain: 2.5
  kp_position: 0.4
  rate_hz: 200
  delay_samples: 1
