#!/usr/bin/env bash
# The bundled model with the linear expert's learned correction on the 100 test clips of
# docs/results.md §2 (same draw, masks, ridge and protocol as docs/results/held_controls_test/),
# then the 10-clip futures runs. Run from the repository root with the project's environment
# (`evaluate` on the PATH, or `python -m graph_motion_glow_ros.evaluate`); two runs side by side
# on two cores, one thread each, take about 30 minutes.
set -euo pipefail
O=docs/results/expert_correction_test
E="evaluate stream --data data/bandai_all.npz --checkpoint graph_motion_glow_ros/models/stmg_realtime.pt \
   --split test --clips 100 --threads 1 --ridge-alphas config/ridge_alphas.yaml --futures-every 0 --quiet"
F="evaluate stream --data data/bandai_all.npz --checkpoint graph_motion_glow_ros/models/stmg_realtime.pt \
   --split test --clips 10 --threads 1 --ridge-alphas config/ridge_alphas.yaml --futures-every 10 \
   --futures-without-cmd-vel --scenarios RA LL RA+LL R4M --quiet"
(
  $E --performer-scale 1.0 --scenarios RA R4M --json $O/test100_RA_R4M.json
  $E --performer-scale 1.0 --scenarios RA/bursts LL/bursts RA+LL/bursts R4M/bursts --json $O/test100_bursts.json
  $E --performer-scale 0.85 1.15 --scenarios RA R4M --json $O/test100_RA_R4M_x0.85_x1.15.json
  $F --performer-scale 1.0 --json $O/futures_test10_x1.json
) &
(
  $E --performer-scale 1.0 --scenarios LL RA+LL --json $O/test100_LL_RALL.json
  $E --performer-scale 1.0 --scenarios RA/long LL/long RA+LL/long R4M/long --json $O/test100_long.json
  $E --performer-scale 0.85 1.15 --scenarios LL RA+LL --json $O/test100_LL_RALL_x0.85_x1.15.json
  $F --performer-scale 0.85 1.15 --json $O/futures_test10_x0.85_x1.15.json
) &
wait
python docs/results/val_choices/arm_focus/test_table.py $O docs/results/held_controls_test
