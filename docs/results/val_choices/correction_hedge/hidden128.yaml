# The linear expert's learned correction (core/expert_correction.py, docs/model.md §14), fitted on
# the train split of the prepared data at export:
#   train --data data/bandai_all.npz --export-from MODEL --export-to OUT --ridge-alphas \
#       config/ridge_alphas.yaml --expert-correction config/expert_correction.yaml
hidden: 128                 # width of each hidden layer
layers: 2                   # hidden layers
steps: 8000                 # optimiser steps (8 missing sets x 64 frames each)
masks_per_batch: 8
frames_per_mask: 64
learning_rate: 2.0e-3       # peak of a one-cycle schedule
weight_decay: 1.0e-4
input_noise: 0.03           # Gaussian noise on the inputs, in units of each coordinate's std
mirror: true                # the mirrored frames too
body_fraction: 0.5          # share of the frames with another body ...
body_scale_range: [0.95, 1.05]  # ... of this scale (what the online body estimate leaves)
bone_length_jitter: 0.05    # ... and per-segment factors 1 +- this
limb_fraction: 0.5          # missing sets: a limb set of limb_sets, else 1..max_random_joints joints
limb_sets: [RA, LA, LL, RL, RA+LL, LA+RL, arms, legs]
max_random_joints: 6
seed: 0
