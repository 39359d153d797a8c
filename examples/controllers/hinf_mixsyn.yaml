# H-infinity mixed sensitivity (type hinf): the paper's SISO structure (Sec. 3.1, Fig. 3), its
# 3-state LQR inside, with the P position gain replaced by a law K(s) that python-control's hinfsyn
# synthesizes on the paper's transfer function G(s) = P / theta_ref: mixed sensitivity with the
# weights W1 on S, W2 on K S, W3 on T of the position loop and an input disturbance Wd on the tilt
# command (the achieved gamma is in the report; docs/controllers.md).
controller:
  type: hinf
  W1: {num: [0.5, 0.3], den: [1.0, 0.03]}    # on S:   |S| <= 2, position bandwidth ~0.3 rad/s
  W2: {num: [0.1], den: [1.0]}               # on K S: at most 10 rad of tilt command per metre
  W3: {num: [0.2, 0.5], den: [0.002, 1.0]}   # on T:   |T| <= 2, below 1 above ~4.3 rad/s
  Wd: {num: [0.1], den: [1.0]}               # input disturbance on the tilt command (no cancellation)
  rate_hz: 200
  delay_samples: 1
