#!/usr/bin/env bash
# Frames filled by attachment completed in the markers callback (frame_lane: callback) against the
# frame lane's thread (the default): the latency targets' three settings, 60 s runs alternating
# on the same machine (docs/results.md §3), then the callback with a deeper input queue. From the
# repository root in the virtual environment after `colcon build`, nothing else running; ~27 min.
# (The runs of record alternated the installed nodes of ba57837, the thread, and 7e01b65, where
# the callback was the only path: the same code as the two settings here.)
set -euo pipefail
D=${D:-docs/results/inline_frames_dec25}
B="bench --only tick --duration 60 --threads 1"
declare -A SETTING=(
  [pa200]="--marker-rate 200"
  [ma120]="--marker-rate 120 --marker-type markerarray --marker-mapping markers39_mm_yup"
  [load1]="--marker-rate 200 --load 1"
)
for key in pa200 ma120 load1; do
  for i in 1 2 3; do
    $B ${SETTING[$key]} --json $D/${key}_thread_$i.json
    $B ${SETTING[$key]} --node-param frame_lane:=callback --json $D/${key}_callback_$i.json
  done
done
for key in pa200 load1; do
  for i in 1 2; do
    $B ${SETTING[$key]} --node-param frame_lane:=callback --node-param input_depth:=30 \
      --json $D/${key}_callback_depth30_$i.json
  done
done
python $D/summary.py $D
