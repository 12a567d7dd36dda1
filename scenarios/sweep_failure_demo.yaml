# sweep_failure_demo.yaml: a sweep with one run made to fail on purpose (acceptance check of
# `mrs sweep`): the middle run sets k_p = 0.01, inside its range (interfaces/params.py), which
# validates as a scenario but gives a design vector a with a2 < 0 (below Eq 55), so the
# controller refuses to start (DesignError). The other two
# runs must finish and the failure must be reported with that reason; `--resume` then skips the
# two finished runs and retries only the failed one.
name: sweep_failure_demo
description: Two good runs and one with a bad override (k_p = 0.01, no positive design vector), 2 s, base paper_disturbed.yaml.
base: paper_disturbed.yaml
duration_s: 2
grid:
  - {controller.c_w: 0.1}
  - {controller.k: [0.1, 0.01, 0.05, 0.05, 0.25]}
  - {controller.c_w: 0.2}
