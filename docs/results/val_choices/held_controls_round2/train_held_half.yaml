# A held-controls round from the fifth run (val, 2026-12-24): as config/train_held_controls.yaml with
# half of the windows predicting a wholly unseen frame (the futures' case) instead of 35 %, every one
# of them holding its control from a random frame on.
batch_size: 64
window_frames: 40
window_stride: 10
learning_rate: 1.0e-3
warmup_steps: 200
min_learning_rate: 1.0e-4
grad_clip_value: 5.0
grad_clip_norm: 100.0
validate_every: 200
checkpoint_every: 200
snapshot_every: 0
validation_windows: 512
target_noise_m: 0.001
prediction_fraction: 0.5
held_control_fraction: 1.0
observed_joint_weight: 1.0
body_fraction: 0.5
body_scale_range: [0.8, 1.25]
bone_length_jitter: 0.1
mirror: true
reverse_time: true
mask:                     # masking.MaskConfig; what is not named keeps its default
  p_complete: 0.1
  p_limb: 0.75
  p_random_joints: 0.1
  p_all_joints: 0.05
  limb_sets: [RA, LA, RA+LL, LA+RL, arms, LL, RL, legs]   # an arm in 5 of 8
  p_always: 0.6
  p_bursts: 0.15
  p_random_bursts: 0.1
  p_long: 0.15
