# paper_nominal.yaml: the standard RD2 controller without disturbance.
# Reproduces: paper Fig 4, upper row (position errors, zero disturbance) and Fig 7 (the estimate
# theta_hat in the undisturbed run). Plant: spec 2.1-2.4 (the true plant carries theta_M = 2 kg
# and the 0.25 kg payload); controller: paper Table 2 (the schema defaults, docs/scenarios.md).
name: paper_nominal
description: Under-actuated aerial manipulator, RD2 (Table 2 gains), no disturbance, 60 s.
duration_s: 60
seed: 1

plant:
  fmu: build/AerialManipulator.fmu

controller:
  variant: underactuated
  law: rd2
  rate_hz: 200        # [paper]
  c_w: 0.1            # [paper]
  c1: 2               # [paper]

disturbance:
  harmonic:
    enabled: false    # w = 0
