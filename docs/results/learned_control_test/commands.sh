#!/usr/bin/env bash
# Futures without cmd_vel holding the model file's learned control (learned_future_control, the
# default) against the root's recent motion (learned_future_control: false, what they held
# before): the 10 test clips, scenarios and command of ../estimated_control_test/. About 20 min
# (two runs side by side on the two cores).
set -euo pipefail
T=docs/results/learned_control_test
sed -e "s/learned_future_control: true /learned_future_control: false /" config/completer.yaml > $T/recent_motion.yaml
F="evaluate stream --data data/bandai_all.npz --checkpoint graph_motion_glow_ros/models/stmg_realtime.pt \
   --split test --clips 10 --threads 1 --ridge-alphas config/ridge_alphas.yaml --futures-every 10 \
   --futures-without-cmd-vel --scenarios RA LL RA+LL R4M --performer-scale 0.85 1.0 1.15"
$F --json $T/learned_test10.json > $T/learned_test10.md &
$F --completer-config $T/recent_motion.yaml --json $T/recent_motion_test10.json > $T/recent_motion_test10.md
wait
python docs/results/val_choices/learned_control/table.py "recent motion (before)=$T/recent_motion_test10.json" \
  "learned=$T/learned_test10.json" > $T/table.md
