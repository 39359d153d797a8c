# The gyro stops answering (reads NaN) while balancing: the supervisor's sensor check trips
# at the next IMU sample, the motors go off and stay off.
name: gyro-dropout
description: the gyro stops answering at 1 s, the sensor check trips, motors off
duration: 2.0
plant: rolling
sensor_faults:
  - {sensor: gyro, kind: dead, start: 1.0}
criteria:
  - no_trip: {faults: [angle, slip, battery]}
  - trips: {fault: sensor, after: 1.0, before: 1.02}
  - motors_off_after_trip: {fault: sensor}
