#!/usr/bin/env bash
# The latency targets' nine runs (docs/results.md §3) with the node of 2026-12-25's afternoon (the
# MarkerArray reader with its arithmetic inline, missed_frames), after the model's sampling cost as
# a probe of the machine. Nothing else running; about 13 minutes.
set -euo pipefail
D=docs/results/bench_dec25_afternoon
bench --only sampling --presets realtime --variants stmg --threads 1 --json $D/sampling_stmg_1thread.json
D=$D TARGETS_ONLY=1 bash docs/results/bench_adapted_dec25/commands.sh
