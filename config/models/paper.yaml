# Paper-size models (Yin et al. 2021; MoGlow for MG): 16 flow steps, 2-layer LSTMs of 512 units,
# temporal kernel 9, graph kernel scale D = 1 for steps 1-10, 2 for 11-14, 3 for 15-16.
# Widths the paper does not state (S-GCN, ST-GCN encoder) are chosen so that STMG has about the
# parameter count of MoGlow (MG). Keys: graph_motion_glow_ros.core.model.ModelConfig.
common:
  num_joints: 21
  num_steps: 16
  lstm_hidden: 512
  lstm_layers: 2
  graph_scales: [1x10, 2x4, 3x2]
  gcn_hidden: 16
  history_len: 10
  history_hidden: 32
  history_layers: 2
  history_features: 256
  history_graph_scale: 1
  temporal_kernel: 9
  mask_aware: false
  condition_on_current: false
  graph_normalisation: subset
variants:
  stmg: {}
  smg: {}    # temporal kernel forced to 1
  mg: {}     # no graphs: 63-feature frames, history and controls concatenated (663 inputs)
