#!/usr/bin/env bash
# Python's thread switch interval (switch_interval_ms) 0.25 ms against the default 1 ms: 200 Hz
# PoseArray and the same with one busy core, 60 s runs alternating on the same machine
# (docs/results.md §3). From the repository root in the virtual environment after
# `colcon build`, nothing else running; about 15 minutes.
set -euo pipefail
D=${D:-docs/results/switch_interval_dec25}
BASE=1ms bash docs/results/ab_node_params.sh $D 0.25ms "switch_interval_ms:=0.25" pa200:3 load1:3
python docs/results/ab_summary.py $D 1ms 0.25ms
