# paper_disturbed.yaml: the standard RD2 controller under the paper's harmonic disturbance.
# Reproduces: paper Fig 4, lower row (position errors under disturbance), Fig 5 (rotor thrusts
# below 40 N, joint torques below 2 N m), the c_w = 0.1 / C_R = 1.5 I curves of Fig 6 and the
# disturbed estimate of Fig 7. Disturbance: spec 2.5, s(t) = sin 5t + sin 7.5t + sin 10t,
# w_1f = s 1_3 N, w_1tau = 0.5 s 1_3 N m, w_2tau = 0.05 s 1_3 N m.
# Base of sweep_cw.yaml and sweep_cr.yaml.
name: paper_disturbed
description: Under-actuated aerial manipulator, RD2 (Table 2 gains), spec 2.5 disturbance, 60 s.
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
    enabled: true
    scale: 1.0
    amplitudes: {w_1f: 1.0, w_1tau: 0.5, w_2tau: 0.05}   # [paper]
    frequencies_rad_s: [5, 7.5, 10]                     # [paper]
