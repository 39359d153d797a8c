# A sensor fault a course studies: a gyro bias of 0.02 rad/s (about 1 deg/s) on the pitch axis
# from 1 s on. The tilt estimator's accelerometer correction bounds the drift: the robot stays
# up, its estimate about a degree off (the summary's estimator RMS error).
#   edubal simulate --scenario scenarios/gyro_bias.yaml --png gyro_bias.png
description: a 0.02 rad/s gyro bias on the pitch axis from 1 s, the robot stays up
duration: 8.0
plant: rolling
sensor_faults:
  - {sensor: gyro, kind: bias, value: 0.02, channel: y, start: 1.0}
criteria:
  - no_trip: {}
  - max_tilt: {deg: 3.0}
  - stays_within: {distance: 0.5}
