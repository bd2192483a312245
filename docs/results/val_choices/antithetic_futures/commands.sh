#!/usr/bin/env bash
# 30 val clips, RA, ×1.0, futures every 10th tick, K = 8, the node's settings; independent draws
# (antithetic_futures: false, the node before) beside antithetic pairs, for two draws of clips and
# masks (--seed 0 and 1). About 8 minutes, two runs side by side.
set -euo pipefail
D=docs/results/val_choices/antithetic_futures
sed 's/^    antithetic_futures: true /    antithetic_futures: false/' config/completer.yaml > /tmp/completer_independent.yaml
A="evaluate stream --data data/bandai_all.npz --checkpoint graph_motion_glow_ros/models/stmg_realtime.pt \
   --split val --clips 30 --threads 1 --no-baselines --futures-every 10 --futures-without-cmd-vel \
   --scenarios RA --performer-scale 1.0 --quiet"
for seed in 0 1; do
  suffix=$([ $seed = 0 ] && echo "" || echo "_seed$seed")
  $A --seed $seed --completer-config /tmp/completer_independent.yaml --json $D/val30_x1_independent$suffix.json &
  $A --seed $seed --json $D/val30_x1_antithetic$suffix.json &
  wait
done
