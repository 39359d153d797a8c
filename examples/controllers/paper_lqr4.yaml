# The paper's full-state LQR (Sec. 3.2) with its printed continuous gains, sampled at 200 Hz
# with a one-sample compute delay (the example of the issue tracker).
controller: {type: lqr4, K: [-0.1, -2.04, -90.23, -14.97], rate_hz: 200, delay_samples: 1}
