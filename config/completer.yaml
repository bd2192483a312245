# Defaults of the `completer` node (docs/ros.md):
#   ros2 run graph_motion_glow_ros completer --ros-args --params-file config/completer.yaml
# (read-only) parameters need a restart; the others can be set while running.
completer:
  ros__parameters:
    # model (read-only)
    model_path: ""              # checkpoint file; empty = the bundled realtime model
    device: auto                # auto, cpu or cuda[:N]
    torch_threads: 1            # torch CPU threads for inference (1 is fastest for per-tick batches)
    switch_interval_ms: 1.0     # Python thread switch interval (0 = Python's default, 5 ms)
    futures_nice: 0             # niceness added to the futures lane's thread (Linux)
    # inputs (read-only)
    marker_type: posearray      # 'markers' topic type: posearray or markerarray
    marker_mapping: joints21    # config/markers/<name>.yaml or a YAML path
    cmd_vel_type: twist         # 'cmd_vel' topic type: twist or twist_stamped
    input_qos: sensor_data      # sensor_data (best effort) or reliable
    input_depth: 10
    output_depth: 10            # outputs are reliable
    default_frame_id: world     # used when the input header has no frame_id
    # input validation and timing (tunable)
    zero_is_missing: false      # a marker at exactly (0, 0, 0) is missing
    max_abs_position_m: 100.0   # farther coordinates are corrupt
    staleness_s: 0.05           # older joint observations are missing
    stamp_jump_s: 1.0           # input stamps drifting from the node clock by more resynchronise
    cmd_vel_timeout_s: 0.5      # older cmd_vel is ignored: the estimated control is used
    tick_budget: 0.8            # fraction of the period after which futures are reduced
    min_futures: 0              # fewest futures of a degraded tick
    tick_queue: 1               # (read-only) ticks that may wait for a running one before ticks are skipped
    completion_rate: input      # (read-only) input: every frame completed on arrival; tick: 20 Hz only
    max_completion_rate_hz: 0.0 # above this input rate every n-th frame is completed (0: no limit)
    completion_budget_ms: 10.0  # a later completion halves the futures (once per tick)
    frame_lane: thread          # (read-only) frames filled by attachment completed on the lane's thread or in the markers
                                # callback (lower latency with a core free, frames lost under CPU load: docs/ros.md)
    frame_batch: 16             # (read-only) frames waiting for the frame lane, completed in one call
    # completion (read-only; core.completion.CompletionConfig)
    num_candidates: 16
    frame_candidates: 4         # per input frame between ticks (the frame lane): its latency
    frame_fill: attached        # frames between ticks: attached (no flow call) or flow (docs/ros.md)
    num_futures: 8              # K
    horizon: 20                 # H frames
    temperature: 1.0
    antithetic_futures: true    # sample k + K/2 takes the negated noise of sample k (chosen on val: docs/results/val_choices/antithetic_futures/)
    foot_lock: true             # futures: standing heels held where they stood (core/foot_lock.py)
    foot_height_margin_m: 0.03
    foot_max_speed_m_s: 2.0
    foot_release: 0.5
    estimated_control_window_s: 1.0   # futures without cmd_vel or a learned control: the root's mean motion over this long,
    estimated_yaw_rate_factor: 0.25   # its yaw rate times this (chosen on val: docs/results/val_choices/estimated_control/)
    learned_future_control: true   # ... unless the model file has a control learned from the pose (chosen on val: docs/results/val_choices/learned_control/)
    future_control_spread: [0.0, 0.0, 0.0]   # σ of each future's own control about the held one (forward, sideways m/s, yaw rad/s; 0: chosen on val: docs/results/val_choices/control_spread/)
    candidate_temperature: 1.0   # the particles follow the flow's own distribution (chosen on val: docs/results/val_choices/particles/)
    agreement_sigma_m: 0.05
    lost_after_s: 0.5
    seed: 0
    traced: true                # the flow step as one TorchScript call (false: eager, same numbers)
    uncertainty_scale: 2.25     # published uncertainty = candidate spread x this (the median over val groups: docs/results.md)
    # the performer's body (read-only; docs/model.md): bone lengths estimated online, mapped to the model's
    body_estimation: true
    body_window: 200            # samples per bone in the running median (10 s at 20 Hz)
    body_min_samples: 5
    body_outlier_ratio: 0.25
    bone_fit: true              # filled joints moved so that their bones have the estimated lengths
    linear_expert: true         # filled joints: the flow's estimate fused with the model file's linear regression
    expert_correction: true     # ... refined by the model file's learned correction, where it has one
    # per joint (model order): factor of the flow's variance in that fusion, 0 = the flow alone, 1000 = the expert
    # alone (chosen on val with the correction: docs/results/val_choices/expert_correction/)
    linear_expert_factors: [0.5, 8.0, 0.5, 0.5, 0.5, 8.0, 0.5, 0.5, 0.5, 1000.0, 1000.0, 1000.0, 8.0, 1000.0, 1000.0, 1.0, 0.5, 1000.0, 1000.0, 1.0, 0.5]
    # in that fusion either estimate is wrong by a mode with this probability, by an error of this σ (m) per axis
    # (chosen on val: docs/results/val_choices/robust_fusion/)
    expert_outlier_probability: 0.02
    expert_outlier_sigma_m: 0.2
    # the linear expert refitted to the performer after every this many ticks that observe every joint, from the
    # stored statistics worth the prior frames and the performer's (0 = off; chosen on val:
    # docs/results/val_choices/performer_ridge/)
    expert_adaptation_prior_frames: 1.0
    expert_adaptation_update_frames: 1
    # once adapted: its variance per joint (model order) x these in the fusion (weights and σ; the arms' ~0: the
    # adapted expert alone there, the legs' 4: mostly the flow's), and the fusion's outlier probability (chosen on val,
    # as above)
    expert_adaptation_variance_factors: [1.0, 4.0, 4.0, 4.0, 4.0, 4.0, 4.0, 4.0, 4.0, 1.0, 1.0, 1.0, 1.0, 0.001, 0.001, 0.001, 0.001, 0.001, 0.001, 0.001, 0.001]
    expert_adaptation_outlier_probability: 0.0
    # once adapted, the published σ's factors of that fusion, as uncertainty_factors below (chosen on val:
    # docs/results/val_choices/sigma_adapted/)
    expert_adaptation_uncertainty_factors: [0.4, 0.4, 0.75, 0.6, 0.2, 0.5, 0.1, 0.1, 0.5]
    # published σ of a fused joint: factors of the flow's share, the expert's share and the two estimates' distance,
    # for a filled joint with 0, 1, 2+ observed skeleton neighbours (chosen on val: docs/results/val_choices/sigma_parts/)
    uncertainty_factors: [0.4, 2.0, 0.5, 0.6, 0.4, 1.0, 1.2, 0.1, 0.25]
