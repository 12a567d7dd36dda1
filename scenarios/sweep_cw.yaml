# sweep_cw.yaml: the robustness weight c_w in {0, 0.1, 0.2} under the spec 2.5 disturbance.
# Reproduces: paper Fig 6, upper row (c_w = 0 is the adaptive PID; doubling c_w to 0.2 greatly
# reduces the joint-angle errors). Under spec 3.0 rule 1 (s_W scaling) expect the direction of
# Fig 6, not its magnitudes.
name: sweep_cw
description: c_w in {0, 0.1, 0.2}, base paper_disturbed.yaml.
base: paper_disturbed.yaml
grid:
  controller.c_w: [0, 0.1, 0.2]
