#!/usr/bin/env bash
# More ticks for the same comparison: 50 test clips, the right arm missing, x1.0 and x1.15, futures
# every 10th tick without cmd_vel (the completion is not scored against baselines). About 12 min
# (two runs side by side on the two cores).
set -euo pipefail
T=docs/results/learned_control_test
sed -e "s/learned_future_control: true /learned_future_control: false /" config/completer.yaml > $T/recent_motion.yaml
F="evaluate stream --data data/bandai_all.npz --checkpoint graph_motion_glow_ros/models/stmg_realtime.pt \
   --split test --clips 50 --threads 1 --no-baselines --futures-every 10 --futures-without-cmd-vel \
   --scenarios RA --performer-scale 1.0 1.15"
$F --json $T/learned_test50.json > $T/learned_test50.md &
$F --completer-config $T/recent_motion.yaml --json $T/recent_motion_test50.json > $T/recent_motion_test50.md
wait
python docs/results/val_choices/learned_control/table.py "recent motion (before)=$T/recent_motion_test50.json" \
  "learned=$T/learned_test50.json" > $T/table_50.md
