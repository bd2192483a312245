#!/usr/bin/env bash
# The node at the top of an optical system's range: 240 Hz PoseArray and 240 Hz MarkerArray of 39
# markers (docs/results.md §3), three 60 s runs each, after the model's sampling cost as a probe of
# the machine, and one MarkerArray run with a deeper input queue. Nothing else running; about 10
# minutes.
set -euo pipefail
D=${D:-docs/results/bench_240hz_dec25}
bench --only sampling --presets realtime --variants stmg --threads 1 --json $D/sampling_stmg_1thread.json
B="bench --only tick --duration 60 --threads 1"
for i in 1 2 3; do $B --marker-rate 240 --json $D/pa240_$i.json; done
for i in 1 2 3; do $B --marker-rate 240 --marker-type markerarray --marker-mapping markers39_mm_yup \
  --json $D/ma240_$i.json; done
# the same MarkerArray stream with a deeper input queue (frames waiting while the node is busy are
# kept instead of dropped by the middleware)
$B --marker-rate 240 --marker-type markerarray --marker-mapping markers39_mm_yup \
  --node-param input_depth:=100 --json $D/ma240_depth100.json
