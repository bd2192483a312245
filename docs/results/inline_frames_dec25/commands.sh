#!/usr/bin/env bash
# Frames filled by attachment completed in the markers callback (frame_lane: callback) against the
# frame lane's thread (the default): the latency targets' three settings, 60 s runs alternating
# on the same machine (docs/results.md §3), then the callback with a deeper input queue. From the
# repository root in the virtual environment after `colcon build`, nothing else running; ~27 min.
# (The runs of record alternated the installed nodes of ba57837, the thread, and 7e01b65, where
# the callback was the only path: the same code as the two settings here.)
set -euo pipefail
D=${D:-docs/results/inline_frames_dec25}
AB=docs/results/ab_node_params.sh
bash $AB $D callback "frame_lane:=callback" pa200:3 ma120:3 load1:3
BASE=none bash $AB $D callback_depth30 "frame_lane:=callback input_depth:=30" pa200:2 load1:2
python docs/results/ab_summary.py $D
