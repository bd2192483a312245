#!/usr/bin/env bash
# The latency targets (docs/results.md §3), the targets' runs of ../bench_adapted_dec25/ once more
# (its runs with the right arm in bursts left out). Nothing else running; about 12 minutes.
set -euo pipefail
D=docs/results/bench_dec25_fast TARGETS_ONLY=1 bash docs/results/bench_adapted_dec25/commands.sh
