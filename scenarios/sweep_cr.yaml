# sweep_cr.yaml: the performance weight C_R scaled by {0.5, 1, 2} (C_R1 = C_R2 = 0.75, 1.5,
# 3.0 times I) under the spec 2.5 disturbance.
# Reproduces: paper Fig 6, lower row (raising C_R reduces the position and quaternion error
# oscillation; the joint errors less so than raising c_w).
name: sweep_cr
description: C_R scale in {0.5, 1, 2}, base paper_disturbed.yaml.
base: paper_disturbed.yaml
grid:
  controller.C_R_scale: [0.5, 1, 2]
