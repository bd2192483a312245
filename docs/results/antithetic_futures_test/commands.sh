#!/usr/bin/env bash
# The futures drawn in antithetic pairs (`antithetic_futures`, chosen on val:
# docs/results/val_choices/antithetic_futures/) on the 10 test clips and with the command of
# docs/results/futures_lock_speed/ (the runs before it), then the turn test. Run from the
# repository root with `evaluate` on the PATH; about 10 minutes, two runs side by side.
set -euo pipefail
O=${O:-docs/results/antithetic_futures_test}  # the output folder
F="evaluate stream --data data/bandai_all.npz --checkpoint graph_motion_glow_ros/models/stmg_realtime.pt \
   --split test --clips 10 --threads 1 --ridge-alphas config/ridge_alphas.yaml --futures-every 10 \
   --futures-without-cmd-vel --scenarios RA LL RA+LL R4M --quiet"
$F --performer-scale 1.0 --json $O/futures_test10_x1.json &
$F --performer-scale 0.85 1.15 --json $O/futures_test10_x0.85_x1.15.json &
wait
evaluate stream --data data/bandai_all.npz --checkpoint graph_motion_glow_ros/models/stmg_realtime.pt \
    --split test --clips 10 --threads 2 --no-baselines --futures-every 0 --scenarios none \
    --performer-scale 0.85 1.0 1.15 --turn-rates 0.5 --json $O/turn_test.json --quiet
