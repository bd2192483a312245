#!/bin/bash
# 60 s of 200 Hz markers (RA occluded) recorded live; completed offline (complete_bag) and live (completer with
# use_sim_time + replay --bag --clock + record); both scored with evaluate bag against the same ground truth.
set -x
source .venv/bin/activate  # from the repository root, after ./run.sh setup
source install/setup.bash 2>/dev/null || true
OUT=out/bag60; rm -rf $OUT; mkdir -p $OUT
M="python -m graph_motion_glow_ros"
CLIP=dataset-2_walk-turn-left_active_022
$M.record --output $OUT/markers60 --topics /markers /cmd_vel --duration 66 > $OUT/rec1.log 2>&1 &
REC=$!
sleep 3
$M.replay --clip graph_motion_glow_ros/samples/bandai_samples.npz --clip-name $CLIP --occlusion RA --loop --duration 60 --ground-truth $OUT/truth60.npz --wait-for-subscribers 1 > $OUT/replay1.log 2>&1
sleep 2; kill -INT $REC; wait $REC
$M.complete_bag --bag $OUT/markers60 --out $OUT/offline60 --json $OUT/offline60_run.json > $OUT/cb.log 2>&1
# the same with the per-frame flow (frame_fill: flow)
sed "s/frame_fill: attached /frame_fill: flow     /" config/completer.yaml > $OUT/flow.yaml
$M.complete_bag --bag $OUT/markers60 --out $OUT/offline60_flow --params-file $OUT/flow.yaml --json $OUT/offline60_flow_run.json > $OUT/cb_flow.log 2>&1
$M.evaluate bag --bag $OUT/offline60_flow --ground-truth $OUT/truth60.npz --json $OUT/offline60_flow_eval.json > $OUT/eval_flow.log 2>&1
$M.completer --ros-args -p use_sim_time:=true > $OUT/node.log 2>&1 &
NODE=$!
$M.record --output $OUT/live60 --topics /completer/completed_pose /completer/completed_cloud > $OUT/rec2.log 2>&1 &
REC=$!
sleep 4
$M.replay --bag $OUT/markers60 --clock --wait-for-subscribers 1 > $OUT/replay2.log 2>&1
sleep 2; kill -INT $REC; wait $REC; kill -INT $NODE; wait $NODE
$M.evaluate bag --bag $OUT/offline60 --ground-truth $OUT/truth60.npz --json $OUT/offline60_eval.json > $OUT/eval_off.log 2>&1
$M.evaluate bag --bag $OUT/live60 --ground-truth $OUT/truth60.npz --json $OUT/live60_eval.json > $OUT/eval_live.log 2>&1
# speed: five runs of the offline completion (completion and writing of the output bag)
for i in 1 2 3 4 5; do rm -rf $OUT/speed$i; $M.complete_bag --bag $OUT/markers60 --out $OUT/speed$i --quiet --json docs/results/bag60/speed_run$i.json; done
echo DONE > $OUT/DONE
