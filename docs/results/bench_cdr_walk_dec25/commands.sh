#!/usr/bin/env bash
# The MarkerArray reader with its alignment arithmetic inline against the code before it
# (5be4c88), 240 Hz MarkerArray of 39 markers, 60 s runs alternating the two installed nodes on
# the same machine (docs/results.md §3). Run from the repository root in the virtual environment
# after `colcon build`, with nothing else running; about 15 minutes. D=FOLDER writes the runs there.
set -euo pipefail
D=${D:-docs/results/bench_cdr_walk_dec25}
OLD=${OLD:-/tmp/oldwt_cdr} LABEL=before bash docs/results/ab_nodes.sh 5be4c88 "$D" ma240 \
  --only tick --duration 60 --threads 1 --marker-rate 240 --marker-type markerarray \
  --marker-mapping markers39_mm_yup
PYTHONPATH=.:test python docs/results/bench_cdr_walk_dec25/decode_ab.py
# the same at the target's rate, 120 Hz MarkerArray (about 7 minutes more)
OLD=${OLD:-/tmp/oldwt_cdr} LABEL=before bash docs/results/ab_nodes.sh 5be4c88 "$D" ma120 \
  --only tick --duration 60 --threads 1 --marker-rate 120 --marker-type markerarray \
  --marker-mapping markers39_mm_yup
