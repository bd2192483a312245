# Ridge strengths of the linear baseline (core/stream_setup.py: sweep_ridge_alphas), chosen on
# streams of 12 clips of the val split of data/bandai_all.npz (both Bandai folders, group split,
# seed 0) at the data's own body, with the online body estimate and the bone fit (bone_fit) the
# evaluation gives every method: every fixed joint set and random 4-joint sets (R4M, the alpha of
# every set that is not named). errors_cm: mean filled-joint error per alpha of the grid.
# Reuse with: evaluate stream --ridge-alphas config/ridge_alphas.yaml
alphas: {RA: 1.0e-05, LL: 1.0e-03, RA+LL: 1.0e-06}
default_alpha: 1.0e-05
sweep:
  grid: [1.0e-09, 1.0e-08, 1.0e-07, 1.0e-06, 1.0e-05, 1.0e-04, 1.0e-03, 1.0e-02, 1.0e-01, 1.0e+00, 1.0e+01, 1.0e+02]
  errors_cm:
    RA: [7.36, 7.36, 7.35, 7.31, 7.28, 7.28, 7.38, 7.98, 8.64, 9.68, 12.07, 14.21]
    LL: [6.20, 6.20, 6.20, 6.19, 6.19, 6.17, 6.15, 6.36, 7.11, 7.94, 10.19, 11.85]
    RA+LL: [6.60, 6.60, 6.60, 6.59, 6.61, 6.61, 6.68, 7.24, 8.09, 9.06, 11.32, 13.02]
    R4M: [1.94, 1.93, 1.93, 1.92, 1.92, 1.93, 1.96, 2.01, 2.13, 3.27, 4.86, 5.82]
  chosen: {RA: 1.0e-05, LL: 1.0e-03, RA+LL: 1.0e-06, R4M: 1.0e-05}
  at_edge: []
  clips: 12
