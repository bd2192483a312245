# The control that futures without cmd_vel hold, learned from the pose (core/future_control.py,
# docs/model.md), fitted on the train split of the prepared data at export:
#   train --data data/bandai_all.npz --export-from MODEL --export-to OUT --ridge-alphas \
#       config/ridge_alphas.yaml --future-control config/future_control.yaml
# Chosen on val: docs/results/val_choices/learned_control/ (the strength inside its grid).
horizon_frames: 20   # target: the mean control of the next second (one futures horizon)
past_frames: 20      # feature: the mean control of the latest second
strength: 1.0e-3     # ridge strength on standardised features, times the frame count
mirrored: true       # mirrored copies of the training clips added
