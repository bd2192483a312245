# Ridge strengths of the linear baseline (core/stream_setup.py: fit_ridge, sweep_ridge_alphas),
# chosen on streams of 12 clips of the val split of data/bandai_all.npz (both Bandai folders, group
# split, seed 0), each played by the bodies of SWEEP_BODIES (x1, x0.85, x1.15, x1 with segments
# +-10 %), with the online body estimate and the bone fit (bone_fit) the evaluation gives every
# method: every fixed joint set and random 4-joint sets (R4M, the alpha of every set that is not
# named). errors_cm: mean filled-joint error per alpha of the grid, over the clips and bodies.
# Reuse with: evaluate stream --ridge-alphas config/ridge_alphas.yaml
alphas: {RA: 1.0e-03, LL: 1.0e-03, RA+LL: 1.0e-03}
default_alpha: 1.0e-02
sweep:
  grid: [1.0e-09, 1.0e-08, 1.0e-07, 1.0e-06, 1.0e-05, 1.0e-04, 1.0e-03, 1.0e-02, 1.0e-01, 1.0e+00, 1.0e+01, 1.0e+02]
  errors_cm:
    RA: [11.02, 11.00, 10.84, 10.02, 8.03, 7.43, 7.39, 7.93, 8.62, 9.67, 12.06, 14.21]
    LL: [9.88, 9.82, 9.29, 7.47, 6.44, 6.23, 6.15, 6.33, 7.09, 7.92, 10.17, 11.82]
    RA+LL: [10.08, 10.04, 9.73, 8.61, 7.11, 6.77, 6.71, 7.20, 8.07, 9.04, 11.31, 13.00]
    R4M: [4.02, 3.57, 3.33, 3.12, 3.01, 3.02, 3.01, 2.93, 3.11, 4.56, 7.02, 8.22]
  chosen: {RA: 1.0e-03, LL: 1.0e-03, RA+LL: 1.0e-03, R4M: 1.0e-02}
  at_edge: []
  clips: 48
