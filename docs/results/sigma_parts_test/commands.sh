#!/usr/bin/env bash
# The published σ with its parts weighted per filled joint (`uncertainty_factors`, chosen on val:
# docs/results/val_choices/sigma_parts/) on the 100 test clips of docs/results.md §2: the same
# draw, masks, ridge and protocol as docs/results/expert_correction_test/ (the estimates are the
# same; only the σ differs). Run from the repository root with `evaluate` on the PATH; two runs
# side by side on two cores, one thread each, take about 12 minutes.
set -euo pipefail
O=${O:-docs/results/sigma_parts_test}  # the output folder
E="evaluate stream --data data/bandai_all.npz --checkpoint graph_motion_glow_ros/models/stmg_realtime.pt \
   --split test --clips 100 --threads 1 --ridge-alphas config/ridge_alphas.yaml --futures-every 0 --quiet"
(
  $E --performer-scale 1.0 --scenarios RA R4M --json $O/test100_RA_R4M.json
  $E --performer-scale 1.0 --scenarios RA/bursts LL/bursts RA+LL/bursts R4M/bursts --json $O/test100_bursts.json
  $E --performer-scale 0.85 1.15 --scenarios RA R4M --json $O/test100_RA_R4M_x0.85_x1.15.json
) &
(
  $E --performer-scale 1.0 --scenarios LL RA+LL --json $O/test100_LL_RALL.json
  $E --performer-scale 1.0 --scenarios RA/long LL/long RA+LL/long R4M/long --json $O/test100_long.json
  $E --performer-scale 0.85 1.15 --scenarios LL RA+LL --json $O/test100_LL_RALL_x0.85_x1.15.json
) &
wait
