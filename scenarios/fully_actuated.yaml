# fully_actuated.yaml: the fully actuated variant, u = [u_vf, u_vtau, u_tau], the virtual torque
# sharing the input Jacobian of w_1tau (paper Sec. 4.2, spec 3.2); w = 0; 2000 Hz; 600 s.
# Reproduces: paper Fig 8 (the estimate error theta_hat - theta becomes small over
# t in [300, 600] s). The metrics window starts at 300 s to match that figure.
name: fully_actuated
description: Fully actuated variant, RD2, no disturbance, 2000 Hz control, 600 s.
duration_s: 600
seed: 1

controller:
  variant: fully_actuated
  law: rd2
  rate_hz: 2000       # [paper, Fig 8]
  leakage_sigma: 0.0  # w = 0: no sigma-modification, so the estimate can converge (docs/controller.md)
  leakage_e: 0.0      # nor e-modification (both are robustness terms for the disturbed runs)

disturbance:
  harmonic:
    enabled: false    # w = 0 [paper, Fig 8]

metrics:
  steady_state_start_s: 300

output:
  csv_decimation: 10  # 200 Hz in the CSV
