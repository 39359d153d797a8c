# ivan: a PID without derivative action: nothing damps the fall.
name: ivan
base: ../../course.yaml
controller: {type: pid, kp: 120.0, ki: 5.0, kd: 0.0, speed_gain: 2.5, kp_position: 0.4, rate_hz: 200, delay_samples: 1}
