#!/usr/bin/env bash
# The option future_control_spread (not the default) on the 10 test clips, scenarios and command
# of ../learned_control_test/ (whose learned_test10.json is the node with the default, spread 0,
# the same model file and futures otherwise): spread 0.5 of ../val_choices/control_spread/. About
# 15 minutes (two runs side by side on the two cores).
set -euo pipefail
T=docs/results/control_spread_test
cp docs/results/val_choices/control_spread/spread_0.5.yaml $T/spread_0.5.yaml
F="evaluate stream --data data/bandai_all.npz --checkpoint graph_motion_glow_ros/models/stmg_realtime.pt \
   --split test --clips 10 --threads 1 --ridge-alphas config/ridge_alphas.yaml --futures-every 10 \
   --futures-without-cmd-vel --scenarios RA LL RA+LL R4M --completer-config $T/spread_0.5.yaml"
$F --performer-scale 0.85 1.0 --json $T/spread_0.5_test10_a.json > $T/spread_0.5_test10_a.md &
$F --performer-scale 1.15 --json $T/spread_0.5_test10_b.json > $T/spread_0.5_test10_b.md
wait
# x1.15 ran in a process of its own above (other random draws than the x1.15 of a three-scale
# run): the default once more in the same way, for a like-for-like comparison
${F/--completer-config $T\/spread_0.5.yaml/} --performer-scale 1.15 --json $T/default_test10_b.json > $T/default_test10_b.md
python $T/table.py docs/results/learned_control_test/learned_test10.json $T/default_test10_b.json -- \
  $T/spread_0.5_test10_a.json $T/spread_0.5_test10_b.json > $T/table.md
