# paper_disturbed_composite.yaml: paper_disturbed.yaml with composite adaptation.
# The paper's update (Eq 61) plus the prediction error of the filtered constraint-free model
# (Slotine & Li, Automatica 25(4), 1989; docs/controller.md, "Composite adaptation"): the estimate
# converges to the payload's theta_M and theta_m2 where the paper's update with leakage stays near
# theta_hat0 = 0 (benchmarks/composite_estimate.py). Reproduces: the disturbed estimate of Fig 7
# with composite adaptation (side by side with paper_disturbed.yaml), and the UAV's own acceleration
# in the attitude reference and a disturbance observer (compiled: controller_service/rd2_dob.c).
# Everything else as paper_disturbed.yaml.
name: paper_disturbed_composite
description: Under-actuated aerial manipulator, RD2 with composite adaptation, spec 2.5 disturbance, 60 s.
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
  adaptation: composite        # [choice] Eq 61 + prediction term, projection, no leakage
  composite_filter_rad_s: 2.0  # [choice] between the reference (<= 1.5 rad/s) and the disturbance (>= 5 rad/s)
  composite_gain: 2.0          # [choice] 1/s, the least-squares estimate's rate
  composite_memory_s: 12.566370614359172  # [choice] one reference period, 4 pi s
  attitude_reference_acceleration: uav_model  # [choice] the UAV's own acceleration in the attitude reference, not the system COM's (docs/controller.md, "The position rows")
  disturbance_observer: matched               # [choice] the free rows' lumped disturbance estimated and cancelled by the inputs that reach it (docs/controller.md, "Disturbance observer")
  disturbance_observer_rad_s: 40              # [choice] Q-filter bandwidth: 4x the highest disturbance frequency, a_d kappa < 2 for the measured kappa

disturbance:
  harmonic:
    enabled: true
    scale: 1.0
    amplitudes: {w_1f: 1.0, w_1tau: 0.5, w_2tau: 0.05}   # [paper]
    frequencies_rad_s: [5, 7.5, 10]                     # [paper]
