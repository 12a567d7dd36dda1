# sweep_attref_nominal.yaml: sweep_attref.yaml without the disturbance (w = 0, Fig 4 upper row):
# attitude-reference derivative analytic / filtered / raw (the paper's numerical differentiation).
name: sweep_attref_nominal
description: Attitude-reference derivative analytic / filtered / raw, w = 0, base paper_disturbed.yaml.
base: paper_disturbed.yaml
overrides:
  disturbance.harmonic.enabled: false
grid:
  controller.attitude_reference_derivative: [analytic, filtered, raw]
