# The SISO position loop of Sec. 3.1: 3-state LQR (paper weights, discrete design) inside a
# P position loop with the paper's Kp = 0.58 rad/m (Fig. 5).
controller: {type: lqr3_siso, kp_position: 0.58, rate_hz: 200, delay_samples: 0}
