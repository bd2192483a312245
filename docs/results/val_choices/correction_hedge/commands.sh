#!/usr/bin/env bash
# 30 val clips at ×1.0, RA / LL / RA+LL / R4M, the node's settings, each re-exported correction.
set -euo pipefail
D=docs/results/val_choices/correction_hedge
A="stream --data data/bandai_all.npz --threads 1 --no-baselines --futures-every 0 \
   --scenarios RA LL RA+LL R4M --split val --clips 30 --performer-scale 1.0 --quiet"
run() { evaluate $A --checkpoint runs/corr_$1.pt --json $D/val30_x1_$1.json > /dev/null; }
run squared & run noise0.1 & wait
run hidden128
# each part of the bundled completion alone, RA (the corrected expert with every factor 1000, the plain
# ridge the same without its correction, the flow without the expert)
mkdir -p runs
F='[1000.0'$(printf ', 1000.0%.0s' $(seq 20))']'
sed "s/^    linear_expert_factors: .*/    linear_expert_factors: $F/" config/completer.yaml > runs/expert_alone.yaml
sed 's/^    expert_correction: true/    expert_correction: false/' runs/expert_alone.yaml > runs/ridge_alone.yaml
sed 's/^    linear_expert: true/    linear_expert: false/' config/completer.yaml > runs/flow_alone.yaml
R="stream --data data/bandai_all.npz --checkpoint graph_motion_glow_ros/models/stmg_realtime.pt --threads 1 \
   --no-baselines --futures-every 0 --scenarios RA --split val --clips 30 --performer-scale 1.0 --quiet"
for c in expert_alone ridge_alone flow_alone; do
  evaluate $R --completer-config runs/$c.yaml --json $D/val30_x1_RA_$c.json > /dev/null &
done; wait
