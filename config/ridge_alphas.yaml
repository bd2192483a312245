# Ridge strengths of the linear baseline (core/stream_setup.py: sweep_ridge_alphas), chosen on
# streams of 12 clips of the val split of data/bandai_all.npz (both Bandai folders, group split,
# seed 0) at the data's own body: every fixed joint set and random 4-joint sets (R4M, the alpha of
# every set that is not named). errors_cm: mean filled-joint error per alpha of the grid.
# Reuse with: evaluate stream --ridge-alphas config/ridge_alphas.yaml
alphas: {RA: 1.0e-05, LL: 0.001, RA+LL: 1.0e-05}
default_alpha: 0.01
sweep:
  grid: [1.0e-06, 1.0e-05, 0.0001, 0.001, 0.01, 0.1, 1.0, 10.0, 100.0]
  errors_cm:
    RA: [8.02, 7.98, 8.0, 8.08, 8.51, 9.06, 10.04, 12.72, 14.72]
    LL: [6.47, 6.45, 6.43, 6.4, 6.58, 7.27, 8.0, 10.19, 11.8]
    RA+LL: [7.05, 7.04, 7.06, 7.14, 7.66, 8.42, 9.25, 11.61, 13.24]
    R4M: [3.07, 3.05, 3.0, 2.86, 2.75, 2.9, 4.17, 6.78, 8.5]
  chosen: {RA: 1.0e-05, LL: 0.001, RA+LL: 1.0e-05, R4M: 0.01}
  at_edge: []
  clips: 12
