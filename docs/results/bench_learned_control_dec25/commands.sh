#!/usr/bin/env bash
# The latency targets (docs/results.md §3) with the model re-exported with the futures' learned
# control (73f86d79…): the targets' runs of ../bench_adapted_dec25/, each after the speed probe.
# Nothing else running; about 12 minutes.
set -euo pipefail
D=docs/results/bench_learned_control_dec25
probe() { python -c "import time; t = time.perf_counter(); sum(range(30_000_000)); print('speed probe', round(time.perf_counter() - t, 3), 's')"; }
probe
D=$D TARGETS_ONLY=1 bash docs/results/bench_adapted_dec25/commands.sh
probe
