# Training defaults for `train` (every key can be overridden on the command line).
batch_size: 64            # windows per optimisation step (global, split across distributed ranks)
window_frames: 40         # 10 history frames + 30 predicted frames per window (2 s at 20 fps)
window_stride: 10         # frames between consecutive windows of a clip
learning_rate: 1.0e-3
warmup_steps: 200         # linear warm-up, then constant (or cosine decay when --steps is given)
min_learning_rate: 1.0e-4
grad_clip_value: 5.0      # as MoGlow: clip by value, then by norm
grad_clip_norm: 100.0
validate_every: 200       # optimisation steps between validation passes
checkpoint_every: 200
snapshot_every: 0         # also keep OUT/step<N>.pt every this many steps, e.g. to average them at export (0: never)
validation_windows: 512   # at most this many validation windows per pass (fixed, seeded)
target_noise_m: 0.001     # Gaussian dequantisation noise on the poses, metres (the root-local hips x, y are constant)
prediction_fraction: 0.25  # with --condition-on-current: samples whose current frame is wholly unseen (futures)
held_control_fraction: 0.0  # of those (else of all windows): controls held from a random frame on, as a future holds its command
observed_joint_weight: 1.0  # with --condition-on-current: weight of the seen joints' likelihood terms (1 = exact NLL)
body_fraction: 0.5        # training windows given a random body (the performer is never the training actor)
body_scale_range: [0.8, 1.25]  # uniform body scale of those windows, log-uniform
bone_length_jitter: 0.1   # and per-segment lengths 1 ± this (a left segment and its mirror alike)
mirror: true              # augmentation of the training split (docs/data.md)
reverse_time: true
