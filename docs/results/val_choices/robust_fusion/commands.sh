#!/usr/bin/env bash
# Val: the linear expert's fusion with the outlier hypotheses (`expert_outlier_probability` p,
# `expert_outlier_sigma_m` S; p = 0: the precision-weighted mean alone), every other setting the
# node's. Run from the repository root with `evaluate` on the PATH; two runs side by side on two
# cores, about 25 minutes in all.
set -euo pipefail
D=docs/results/val_choices/robust_fusion
mkdir -p runs
config() {  # config(p, S) -> runs/robust_p$1_S$2.yaml
  sed -e "s/^    expert_outlier_probability: .*/    expert_outlier_probability: $1/" \
      -e "s/^    expert_outlier_sigma_m: .*/    expert_outlier_sigma_m: $2/" config/completer.yaml > runs/robust_p$1_S$2.yaml
}
M="stream --data data/bandai_all.npz --checkpoint graph_motion_glow_ros/models/stmg_realtime.pt \
   --threads 1 --no-baselines --futures-every 0 --split val --performer-scale 1.0 --quiet"
FOUR="--scenarios RA LL RA+LL R4M"
GAPS="--scenarios RA/bursts LL/bursts RA+LL/bursts R4M/bursts RA/long LL/long RA+LL/long R4M/long"
run() {  # run(p, S, clips, name, scenarios...)
  config "$1" "$2"
  evaluate $M --clips "$3" "${@:5}" --completer-config runs/robust_p$1_S$2.yaml \
    --json $D/val$3_x1_$4pf$1_pe$1_S$2.json > /dev/null
}
run 0 0.2 30 "" $FOUR & run 0.05 0.2 30 "" $FOUR & wait
run 0.2 0.2 30 "" $FOUR & run 0.05 0.1 30 "" $FOUR & wait
run 0 0.2 30 gaps_ $GAPS & run 0.05 0.2 30 gaps_ $GAPS & wait
run 0 0.2 100 "" $FOUR & run 0.05 0.2 100 "" $FOUR & wait
run 0.05 0.4 100 "" $FOUR & run 0.02 0.2 100 "" $FOUR & wait
