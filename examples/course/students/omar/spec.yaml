# omar: the paper's SISO design (type lqr3_siso): the tilt loop and an outer position loop.
name: omar
base: ../../course.yaml
controller: {type: lqr3_siso, kp_position: 0.58, rate_hz: 200, delay_samples: 1, design: dlqr}
