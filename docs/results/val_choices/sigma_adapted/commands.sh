#!/usr/bin/env bash
# Val: the published σ's factors of the adapted expert's fusion (expert_adaptation_uncertainty_factors).
# Records the 30 val clips of ../sigma_parts/ with the node as it is (record.py), which filled joints
# the adapted expert fused (record_flags.py), chooses the adapted table per neighbour class
# (choose_adapted.py), and checks it with evaluate stream. Run from the repository root with
# `evaluate` on the PATH; two runs side by side on two cores, about 25 minutes.
set -euo pipefail
D=docs/results/val_choices/sigma_adapted
P=docs/results/val_choices/sigma_parts
for s in 1.0 1.15; do
  ( PYTHONPATH=. python $P/record.py 30 $s /tmp/sigma_adapted_val30_x$s.npz disagreement flow
    PYTHONPATH=.:$P python $D/record_flags.py 30 $s /tmp/sigma_adapted_flags_x$s.npz ) &
done
wait
PYTHONPATH=.:$P python $D/choose_adapted.py 30 /tmp/sigma_adapted_val30_x1.0.npz \
  /tmp/sigma_adapted_flags_x1.0.npz /tmp/sigma_adapted_val30_x1.15.npz \
  /tmp/sigma_adapted_flags_x1.15.npz > $D/choice.txt
PYTHONPATH=.:$P python $P/choose_classes.py 30 /tmp/sigma_adapted_val30_x1.0.npz \
  /tmp/sigma_adapted_val30_x1.15.npz > $D/classes_choice_pooled.txt  # one table for both, not taken
S="RA LL RA+LL R4M RA/bursts LL/bursts RA+LL/bursts R4M/bursts RA/long LL/long RA+LL/long R4M/long"
for s in 1.0 1.15; do
  evaluate stream --data data/bandai_all.npz --checkpoint graph_motion_glow_ros/models/stmg_realtime.pt \
    --threads 1 --no-baselines --futures-every 0 --scenarios $S --split val --clips 30 --quiet \
    --performer-scale $s --json $D/calibration_val30_x$s.json &
done
wait
