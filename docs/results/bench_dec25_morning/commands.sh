#!/usr/bin/env bash
# The latency targets' nine runs (docs/results.md §3), the model's sampling cost as a probe of the
# machine, and the node of the figures of record (code d0d89ee) alternating with this one.
# Nothing else running; about 22 minutes.
set -euo pipefail
D=docs/results/bench_dec25_morning
D=$D TARGETS_ONLY=1 bash docs/results/bench_adapted_dec25/commands.sh
bench --only sampling --presets realtime --variants stmg --threads 1 --json $D/sampling_stmg_1thread.json
D=docs/results/bench_ab_dec25_morning bash docs/results/bench_ab_d0d89ee_dec25/commands.sh
