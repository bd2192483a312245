#!/usr/bin/env bash
# The futures with a cmd_vel that is the command the clip's motion follows: each tick's cmd_vel the
# mean of the clip's controls over the next second (`--cmd-vel-window 1.0 --cmd-vel-ahead`, one
# futures horizon; fixed beforehand, not tuned). The 10 test clips and every other setting of
# docs/results/robust_fusion_test/ (the futures of record). Run from the repository root with
# `evaluate` on the PATH; about 12 minutes, two runs side by side at a time.
set -euo pipefail
O=${O:-docs/results/command_ahead_test}  # the output folder
F="evaluate stream --data data/bandai_all.npz --checkpoint graph_motion_glow_ros/models/stmg_realtime.pt \
   --split test --clips 10 --threads 1 --ridge-alphas config/ridge_alphas.yaml --futures-every 10 \
   --futures-without-cmd-vel --scenarios RA LL RA+LL R4M --cmd-vel-window 1.0 --cmd-vel-ahead --quiet"
$F --performer-scale 1.0 --json $O/futures_test10_x1.json &
$F --performer-scale 0.85 1.15 --json $O/futures_test10_x0.85_x1.15.json &
wait
# the probe on val (30 clips, RA, x1.0) that came first, and the same runs with the per-frame cmd_vel
V="evaluate stream --data data/bandai_all.npz --checkpoint graph_motion_glow_ros/models/stmg_realtime.pt \
   --split val --clips 30 --threads 1 --no-baselines --futures-every 10 --scenarios RA \
   --performer-scale 1.0 --quiet"
$V --json $O/val30_RA_x1_per_frame.json &
$V --cmd-vel-window 1.0 --cmd-vel-ahead --json $O/val30_RA_x1_ahead.json &
wait
