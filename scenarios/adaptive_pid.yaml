# adaptive_pid.yaml: the RD2 law without its robust term (c_w = 0), i.e. the adaptive PID
# controller, under the spec 2.5 disturbance.
# Reproduces: the c_w = 0 curve of paper Fig 6, upper row (the joint-angle error norm peaking
# above 0.5 rad). Everything else as paper_disturbed.yaml.
name: adaptive_pid
description: Adaptive PID (RD2 with c_w = 0), spec 2.5 disturbance, 60 s.
duration_s: 60
seed: 1

controller:
  variant: underactuated
  law: adaptive_pid
  c_w: 0

disturbance:
  harmonic:
    enabled: true     # spec 2.5 defaults
