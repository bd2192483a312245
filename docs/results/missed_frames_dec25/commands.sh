#!/usr/bin/env bash
# The node's missed_frames count against the frames the bench saw completed (docs/results.md §3):
# 240 Hz MarkerArray of 39 markers, 60 s, the default input queue (10) and a queue of 1, where the
# middleware drops the frames that arrive while the node is busy. The bench stamps each frame when
# it sends it. Nothing else running; about 3 minutes.
set -euo pipefail
D=${D:-docs/results/missed_frames_dec25}
B="bench --only tick --duration 60 --threads 1 --marker-rate 240 --marker-type markerarray --marker-mapping markers39_mm_yup"
$B --json $D/ma240_depth10.json
$B --node-param input_depth:=1 --json $D/ma240_depth1.json
