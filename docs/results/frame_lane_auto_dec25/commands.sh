#!/usr/bin/env bash
# frame_lane: auto (frames completed in the markers callback while they do not wait, else on the
# lane's thread; tried, not kept) against the default, the lane's thread: the latency targets'
# three settings, 60 s runs alternating on the same machine (docs/results.md §3). From the
# repository root in the virtual environment, nothing else running; about 21 minutes. `auto` is
# auto.patch (the code measured, on 83e87e1; the patch applies to the commit that stores it):
# `git apply docs/results/frame_lane_auto_dec25/auto.patch`, then `colcon build` (and
# `git checkout graph_motion_glow_ros/core/live_lanes.py` afterwards).
set -euo pipefail
D=${D:-docs/results/frame_lane_auto_dec25}
bash docs/results/ab_node_params.sh $D auto "frame_lane:=auto" pa200:3 load1:3 ma120:2
python docs/results/ab_summary.py $D thread auto
