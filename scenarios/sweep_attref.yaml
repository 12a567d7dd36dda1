# sweep_attref.yaml: how the inner loop gets the attitude-reference rate and acceleration, under
# the spec 2.5 disturbance: analytic (the project's default: differentiate the force law),
# filtered (differences through a 20 ms first-order filter, spec 3.0 rule 2) and raw (the paper's
# numerical double differencing).
# Beyond the paper: the paper names "the non-smooth attitude reference acquired ... with numerical
# differentiation" as a possible cause of the Fig 4 oscillation; this sweep puts the three side by
# side (sweep_attref_nominal.yaml: the same without disturbance).
name: sweep_attref
description: Attitude-reference derivative analytic / filtered / raw, disturbed, base paper_disturbed.yaml.
base: paper_disturbed.yaml
grid:
  controller.attitude_reference_derivative: [analytic, filtered, raw]
