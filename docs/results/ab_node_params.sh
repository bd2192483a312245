#!/usr/bin/env bash
# Alternate the installed node with its defaults and with other node parameters: 60 s `bench`
# runs at the latency targets' settings, minutes apart on the same machine (docs/results.md §3).
# Run from the repository root in the virtual environment after `colcon build`, nothing else
# running.
#   bash docs/results/ab_node_params.sh OUT_DIR LABEL "NAME:=VALUE ..." SETTING:PAIRS ...
# SETTING is pa200 (200 Hz PoseArray), ma120 (120 Hz MarkerArray of 39 markers) or load1 (200 Hz
# with one busy core); each pair writes OUT_DIR/SETTING_BASE_i.json (BASE=thread unless set, the
# defaults; BASE=none leaves that side out) and OUT_DIR/SETTING_LABEL_i.json (the parameters).
set -euo pipefail
D=$1 LABEL=$2 PARAMS=$3
shift 3
BASE=${BASE:-thread}
declare -A SETTING=(
  [pa200]="--marker-rate 200"
  [ma120]="--marker-rate 120 --marker-type markerarray --marker-mapping markers39_mm_yup"
  [load1]="--marker-rate 200 --load 1"
)
node_params=()
for p in $PARAMS; do node_params+=(--node-param "$p"); done
for spec in "$@"; do
  key=${spec%%:*} pairs=${spec##*:}
  for i in $(seq 1 "$pairs"); do
    [ "$BASE" = none ] || bench --only tick --duration 60 --threads 1 ${SETTING[$key]} \
      --json "$D/${key}_${BASE}_$i.json"
    bench --only tick --duration 60 --threads 1 ${SETTING[$key]} "${node_params[@]}" \
      --json "$D/${key}_${LABEL}_$i.json"
  done
done
