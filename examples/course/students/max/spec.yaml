# max: a spec that is not YAML (an unclosed bracket): bad input, its row says where.
name: max
base: ../../course.yaml
controller: {type: lqr, states: 4, Q: [200, 20, 100, 1], R: [[300]]
