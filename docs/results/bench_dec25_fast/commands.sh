#!/usr/bin/env bash
# The latency targets (docs/results.md §3), the targets' runs of ../bench_adapted_dec25/ once more
# (its runs with the right arm in bursts left out). Nothing else running; about 12 minutes.
set -euo pipefail
D=docs/results/bench_dec25_fast
B="bench --only tick --duration 60 --threads 1"
for i in 1 2 3; do $B --marker-rate 200 --json $D/pa200_$i.json; done
for i in 1 2 3; do $B --marker-rate 120 --marker-type markerarray --marker-mapping markers39_mm_yup \
  --json $D/ma120_$i.json; done
for i in 1 2 3; do $B --marker-rate 200 --load 1 --json $D/load1_$i.json; done
