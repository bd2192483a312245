#!/usr/bin/env bash
# 30 val clips at ×1.0, the scenarios whose joints the ring buffer saw (bursts, 3 s gaps) and R4M,
# for each multiplier M of the fusion factor of joints observed in the ring buffer's frames.
set -euo pipefail
D=docs/results/val_choices/recent_fusion
S="RA/bursts LL/bursts RA+LL/bursts R4M/bursts RA/long LL/long RA+LL/long R4M/long R4M"
A="stream --data data/bandai_all.npz --checkpoint graph_motion_glow_ros/models/stmg_realtime.pt \
   --threads 1 --no-baselines --futures-every 0 --scenarios $S --split val --clips 30 --performer-scale 1.0 --quiet"
run() { PYTHONPATH=. python $D/run.py "$1" $A --json $D/val30_x1_M$1.json > /dev/null; }
run 1 & run 0.25 & wait
run 0 & run 0.5 & wait
