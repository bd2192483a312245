# Realtime models (the completer's default), sized by measurement so that STMG sampling stays
# well under 2.5 ms per frame at batch 8 on 2 CPU cores, leaving room for the node's tick (one
# completion frame plus K=8 x H=20 future frames in 50 ms). docs/model.md has the figures.
# Keys: graph_motion_glow_ros.core.model.ModelConfig.
common:
  num_joints: 21
  num_steps: 8
  lstm_hidden: 96
  lstm_layers: 2
  graph_scales: [1x5, 2x2, 3x1]
  gcn_hidden: 4
  history_len: 10
  history_hidden: 8
  history_layers: 2
  history_features: 64
  history_graph_scale: 1
  temporal_kernel: 9
  mask_aware: false
  condition_on_current: false
  graph_normalisation: subset
variants:
  stmg: {}
  smg: {}    # temporal kernel forced to 1
  mg: {}
