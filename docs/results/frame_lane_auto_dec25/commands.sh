#!/usr/bin/env bash
# frame_lane: auto (frames completed in the markers callback while they do not wait, else on the
# lane's thread; tried, not kept) against the default, the lane's thread: the latency targets'
# three settings, 60 s runs alternating on the same machine (docs/results.md §3). From the
# repository root in the virtual environment, nothing else running; about 21 minutes. `auto` is
# auto.patch on 83e87e1: `git apply docs/results/frame_lane_auto_dec25/auto.patch`, then
# `colcon build` (and `git checkout graph_motion_glow_ros/core/live_lanes.py` afterwards).
set -euo pipefail
D=${D:-docs/results/frame_lane_auto_dec25}
B="bench --only tick --duration 60 --threads 1"
declare -A SETTING=(
  [pa200]="--marker-rate 200"
  [load1]="--marker-rate 200 --load 1"
  [ma120]="--marker-rate 120 --marker-type markerarray --marker-mapping markers39_mm_yup"
)
for key in pa200 load1 ma120; do
  n=3; [ "$key" = ma120 ] && n=2
  for i in $(seq 1 $n); do
    $B ${SETTING[$key]} --json $D/${key}_thread_$i.json
    $B ${SETTING[$key]} --node-param frame_lane:=auto --json $D/${key}_auto_$i.json
  done
done
python docs/results/inline_frames_dec25/summary.py $D
