#!/usr/bin/env bash
# The linear expert adapted to the performer (`expert_adaptation_*`, chosen on val:
# docs/results/val_choices/performer_ridge/) on the 100 test clips of docs/results.md §2: the same
# draw, masks, ridge and protocol as docs/results/robust_fusion_test/. Bursts and 3 s gaps at every
# body scale (a tick that observes every joint exists only there); the scenarios without gaps at
# x1.0 (nothing to learn from: the same figures). Run from the repository root with `evaluate` on
# the PATH; two runs side by side on two cores, one thread each, about 20 minutes.
set -euo pipefail
O=${O:-docs/results/performer_expert_test}  # the output folder
E="evaluate stream --data data/bandai_all.npz --checkpoint graph_motion_glow_ros/models/stmg_realtime.pt \
   --split test --clips 100 --threads 1 --ridge-alphas config/ridge_alphas.yaml --futures-every 0 --quiet"
BURSTS="--scenarios RA/bursts LL/bursts RA+LL/bursts R4M/bursts"
LONG="--scenarios RA/long LL/long RA+LL/long R4M/long"
(
  $E --performer-scale 1.0 $BURSTS --json $O/test100_bursts.json
  $E --performer-scale 0.85 1.15 $BURSTS --json $O/test100_bursts_x0.85_x1.15.json
  $E --performer-scale 1.0 --scenarios RA R4M --json $O/test100_RA_R4M.json
) &
(
  $E --performer-scale 1.0 $LONG --json $O/test100_long.json
  $E --performer-scale 0.85 1.15 $LONG --json $O/test100_long_x0.85_x1.15.json
  $E --performer-scale 1.0 --scenarios LL RA+LL --json $O/test100_LL_RALL.json
) &
wait
