# Your own Drake LeafSystem (type python): the class in filtered_rate_controller.py (path
# relative to this file), built as FilteredRateController(period, options). The gains are the
# continuous LQR of Q = diag(200, 20, 100, 1), R = 300 (edubal_drake.design.lqr).
controller:
  type: python
  class: filtered_rate_controller.py:FilteredRateController
  options: {K: [-0.816, -2.38, -102.273, -16.969], rate_filter_hz: 40.0}
  rate_hz: 200
  delay_samples: 1
