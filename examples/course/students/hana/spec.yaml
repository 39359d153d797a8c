# hana: the paper's LQR gains as they are (type lqr4): the position step (siso-step) fails as it runs.
name: hana
base: ../../course.yaml
controller: {type: lqr4, rate_hz: 200, delay_samples: 1, design: dlqr}
