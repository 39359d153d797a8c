# gus: his own Drake LeafSystem (type python), a filtered gyro rate.
name: gus
base: ../../course.yaml
controller:
  type: python
  class: filtered_rate_controller.py:FilteredRateController
  options: {K: [-0.816, -2.38, -102.273, -16.969], rate_filter_hz: 40.0}
  rate_hz: 200
  delay_samples: 1
