# sweep_fig4.yaml: the standard RD2 controller with the disturbance scaled by {0, 0.5, 1}.
# Reproduces: paper Fig 4 (position errors, upper row w = 0: scale 0; lower row disturbed: scale 1),
# Fig 5 (control inputs of the disturbed run) and Fig 7 (theta_hat against the true theta, nominal
# and disturbed). Scale 0 gives w = 0 exactly (the same plant inputs as paper_nominal.yaml); the
# half-disturbance run shows the trend between the two rows. `mrs report reproduction` reads the
# runs of this sweep by their disturbance.harmonic.scale.
name: sweep_fig4
description: RD2 (Table 2), disturbance scale 0 (nominal), 0.5 and 1 (spec 2.5), base paper_disturbed.yaml.
base: paper_disturbed.yaml
grid:
  disturbance.harmonic.scale: [0, 0.5, 1]
