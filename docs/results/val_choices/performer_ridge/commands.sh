#!/usr/bin/env bash
# Val: the linear expert adapted online to the performer's complete ticks (run.py PRIOR UPDATE MODE),
# against the node as it was (no adaptation), 30 val clips at x1.0, the eight scenarios with gaps
# (without gaps no tick is complete and nothing changes). Run from the repository root with
# `evaluate` on the PATH; two runs side by side on two cores, about 30 minutes in all.
set -euo pipefail
D=docs/results/val_choices/performer_ridge
M="--data data/bandai_all.npz --checkpoint graph_motion_glow_ros/models/stmg_realtime.pt --threads 1 \
   --no-baselines --futures-every 0 --split val --performer-scale 1.0 --quiet --clips 30 \
   --scenarios RA/bursts LL/bursts RA+LL/bursts R4M/bursts RA/long LL/long RA+LL/long R4M/long"
# configs: config/completer.yaml with the parameters named changed (the settings of each round
# pinned, so that the rounds reproduce whatever the defaults are now)
with() {  # with(OUT, "key: value" ...)
  local out=$1 args=() kv
  shift
  for kv in "$@"; do args+=(-e "s/^    ${kv%%:*}: .*/    $kv/"); done
  sed "${args[@]}" config/completer.yaml > "$out"
}
STORED_SIGMA="expert_adaptation_uncertainty_factors: [0.4, 2.0, 0.5, 0.6, 0.4, 1.0, 1.2, 0.1, 0.25]"
ONES="expert_adaptation_variance_factors: [$(printf '1.0, %.0s' {1..20})1.0]"
ROUND2="expert_adaptation_variance_factors: [1.0, $(printf '4.0, %.0s' {1..8})$(printf '1.0, %.0s' {1..4})$(printf '0.001, %.0s' {1..7})0.001]"
mkdir -p runs
# the node of 2026-12-24 (round 1's adopted row): refit every 10 from 3 frames, the fusion as before
with runs/completer_dec24.yaml "expert_adaptation_prior_frames: 3.0" \
  "expert_adaptation_update_frames: 10" "$ONES" "expert_adaptation_outlier_probability: 0.02" \
  "$STORED_SIGMA"
# round 2's node: its fusion once adapted, the stored σ table
with runs/completer_round2.yaml "expert_adaptation_prior_frames: 3.0" \
  "expert_adaptation_update_frames: 10" "$ROUND2" "$STORED_SIGMA"
# the leads' node: no adaptation of its own (run.py's expert adapts), the stored σ table
with runs/completer_no_adaptation.yaml "expert_adaptation_update_frames: 0" "$STORED_SIGMA"
with runs/completer_no_adaptation_p0.yaml "expert_adaptation_update_frames: 0" "$STORED_SIGMA" \
  "expert_outlier_probability: 0.0"
with runs/completer_no_adaptation_p0.005.yaml "expert_adaptation_update_frames: 0" \
  "$STORED_SIGMA" "expert_outlier_probability: 0.005"
lead() {  # lead(PRIOR, UPDATE, MODE, name): run.py on the node without its own adaptation
  PYTHONPATH=. python $D/run.py "$1" "$2" "$3" $D/val30_x1_gaps_$4.json $M \
    --completer-config runs/completer_no_adaptation.yaml
}
evaluate stream $M --completer-config runs/completer_no_adaptation.yaml --json $D/val30_x1_gaps_node.json & 
lead 30 20 alone p30_alone & wait
lead 30 20 corrected p30_corrected & lead 10 10 alone p10_u10_alone & wait
lead 100 20 alone p100_alone & lead 10 10 stored_variance p10_u10_stored_variance & wait
lead 3 10 alone p3_u10_alone & lead 3 10 predictive p3_u10_predictive & wait
lead 1 10 alone p1_u10_alone & lead 3 10 checked p3_u10_checked & wait
lead 3 10 checked_only p3_u10_checked_only & wait
lead 3 10 scaled0.5 p3_u10_scaled0.5 & lead 3 10 scaled0.25 p3_u10_scaled0.25 & wait
lead 3 10 arms0.1 p3_u10_arms0.1 & lead 3 10 arms0.01 p3_u10_arms0.01 &
evaluate stream $M --completer-config runs/completer_dec24.yaml \
  --json $D/val30_x1_gaps_node_adapted.json & wait  # the node adopted then
# that node with the baselines, the ridge adapted alike (linear_adapted) among them
evaluate stream ${M/--no-baselines/} --ridge-alphas config/ridge_alphas.yaml \
  --completer-config runs/completer_dec24.yaml --json $D/val30_x1_gaps_node_adapted_baselines.json
# that node without the fusion's outlier hypotheses (expert_outlier_probability 0)
with runs/completer_adapted_no_outliers.yaml "expert_adaptation_prior_frames: 3.0" \
  "expert_adaptation_update_frames: 10" "$ONES" "expert_adaptation_outlier_probability: 0.0" \
  "$STORED_SIGMA" "expert_outlier_probability: 0.0"
P="${M/--scenarios*/} --completer-config runs/completer_adapted_no_outliers.yaml"
evaluate stream $P --scenarios RA/bursts LL/bursts RA+LL/bursts R4M/bursts \
  --json $D/val30_x1_bursts_node_adapted_p0.json &
evaluate stream $P --scenarios RA/long LL/long RA+LL/long R4M/long \
  --json $D/val30_x1_long_node_adapted_p0.json &
wait
# Round 2 (2026-12-25): the fusion once the expert is adapted, without the outlier hypotheses
# (expert_outlier_probability 0, or 0.005 / 0.02 kept) and the adapted variance scaled at the arms
# (armsC) or at the arms and the legs (limbsA,B)
lead2() {  # lead2(MODE, name, config suffix)
  PYTHONPATH=. python $D/run.py 3 10 "$1" $D/val30_x1_gaps_p3_u10_$2.json $M \
    --completer-config runs/completer_no_adaptation$3.yaml
}
lead2 arms0.01 p0_arms0.01 _p0 & lead2 scaled0.25 p0_scaled0.25 _p0 & wait
lead2 arms0.1 p0_arms0.1 _p0 & lead2 arms0.001 p0_arms0.001 _p0 & wait
lead2 scaled0.01 p0_scaled0.01 _p0 & lead2 scaled0.1 p0_scaled0.1 _p0 & wait
lead2 arms0.0001 p0_arms0.0001 _p0 & lead2 limbs0.001,0.5 p0_arms0.001_legs0.5 _p0 & wait
lead2 limbs0.001,2 p0_arms0.001_legs2 _p0 & lead2 limbs0.001,0.25 p0_arms0.001_legs0.25 _p0 & wait
lead2 limbs0.001,4 p0_arms0.001_legs4 _p0 & lead2 limbs0.001,10 p0_arms0.001_legs10 _p0 & wait
lead2 limbs0.001,100 p0_arms0.001_legs100 _p0 &
lead2 limbs0.001,4 p0.02_arms0.001_legs4 "" & wait
lead2 limbs0.001,4 p0.005_arms0.001_legs4 _p0.005 &
evaluate stream $M --completer-config runs/completer_round2.yaml \
  --json $D/val30_x1_gaps_node_adapted_fusion.json & wait  # round 2's node
# Round 3 (2026-12-25): with that fusion, how often to refit (UPDATE) and the prior's worth (PRIOR)
lead3() {  # lead3(PRIOR, UPDATE, legs factor)
  PYTHONPATH=. python $D/run.py "$1" "$2" limbs0.001,$3 \
    $D/val30_x1_gaps_p$1_u$2_p0_arms0.001_legs$3.json $M --completer-config runs/completer_no_adaptation_p0.yaml
}
lead2 limbs0.001,4,0.25 p0_arms0.001_legs4_trunk0.25 _p0 & lead2 limbs0.001,4,4 p0_arms0.001_legs4_trunk4 _p0 & wait
lead3 3 5 4 & lead3 1 10 4 & wait
lead3 10 10 4 & lead3 3 20 4 & wait
lead3 3 3 4 & lead3 1 5 4 & wait
lead3 3 7 4 & lead3 3 1 4 & wait
lead3 1 1 4 & lead3 10 1 4 & wait
lead3 30 1 4 & lead3 3 2 4 & wait
lead3 0.3 1 4 & lead3 0.1 1 4 & wait
lead3 1 1 2 & lead3 1 1 8 & wait
# round 3's node: the node as configured now, but for the σ's adapted table (sigma_adapted/)
with runs/completer_round3.yaml "$STORED_SIGMA"
evaluate stream $M --completer-config runs/completer_round3.yaml \
  --json $D/val30_x1_gaps_node_adapted_every_tick.json
