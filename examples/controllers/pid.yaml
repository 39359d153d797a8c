# PID on the tilt with a P position loop around it (type pid), the paper's SISO structure
# (Sec. 3.1, Fig. 3) with integral action on the tilt error and a softer position loop:
#   theta_cmd = -kp_position r (phi + theta),  e = theta - theta_cmd,
#   u = kp e + ki integral(e) + kd theta_dot + speed_gain phi_dot   (|u| <= no-load speed)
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
