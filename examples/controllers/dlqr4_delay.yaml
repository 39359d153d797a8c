# Full-state LQR with the paper's weights, designed as a discrete LQR of the ZOH-sampled model
# augmented with the one-sample compute delay (5 gains: the last one acts on the delayed input).
controller: {type: lqr4, rate_hz: 200, delay_samples: 1, design: dlqr}
