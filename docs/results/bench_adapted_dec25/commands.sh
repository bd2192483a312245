#!/usr/bin/env bash
# The latency targets (docs/results.md §3) with the adapted expert refitted at every whole tick, and
# its cost: RA in bursts (whole ticks between the bursts: the adaptation at work), alternating
# expert_adaptation_update_frames 0 (off) and the default. Nothing else running; about 16 minutes.
# D=FOLDER writes the runs there instead; TARGETS_ONLY=1 leaves out the runs with RA in bursts.
set -euo pipefail
D=${D:-docs/results/bench_adapted_dec25}
B="bench --only tick --duration 60 --threads 1"
for i in 1 2 3; do $B --marker-rate 200 --json $D/pa200_$i.json; done
for i in 1 2 3; do $B --marker-rate 120 --marker-type markerarray --marker-mapping markers39_mm_yup \
  --json $D/ma120_$i.json; done
for i in 1 2 3; do $B --marker-rate 200 --load 1 --json $D/load1_$i.json; done
[ "${TARGETS_ONLY:-0}" = 1 ] && exit 0
for i in 1 2; do
  $B --marker-rate 200 --occlusion RA/bursts --node-param expert_adaptation_update_frames:=0 \
    --json $D/pa200_bursts_off_$i.json
  $B --marker-rate 200 --occlusion RA/bursts --json $D/pa200_bursts_on_$i.json
done
