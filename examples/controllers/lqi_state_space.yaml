# LQR with integral action on the wheel angle (LQI), as a dynamic state-space law (type
# state_space), xc = (u of the last sample, integral of phi): designed in docs/controllers.md.
controller:
  type: state_space
  rate_hz: 200.0
  delay_samples: 1
  A:
  - [-0.06600023327766034, 0.05585880641129123]
  - [0.0, 1.0]
  B:
  - [0.8819962269287429, 2.441161708791504, 104.70879839548404, 17.373316479124064]
  - [0.005, 0, 0, 0]
  C:
  - [-0.06600023327766034, 0.05585880641129123]
  D:
  - [0.8819962269287429, 2.441161708791504, 104.70879839548404, 17.373316479124064]
