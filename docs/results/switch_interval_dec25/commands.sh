#!/usr/bin/env bash
# Python's thread switch interval (switch_interval_ms) 0.25 ms against the default 1 ms: 200 Hz
# PoseArray and the same with one busy core, 60 s runs alternating on the same machine
# (docs/results.md §3). From the repository root in the virtual environment after
# `colcon build`, nothing else running; about 15 minutes.
set -euo pipefail
D=${D:-docs/results/switch_interval_dec25}
B="bench --only tick --duration 60 --threads 1"
for key in pa200 load1; do
  S="--marker-rate 200"; [ "$key" = load1 ] && S="$S --load 1"
  for i in 1 2 3; do
    $B $S --json $D/${key}_1ms_$i.json
    $B $S --node-param switch_interval_ms:=0.25 --json $D/${key}_0.25ms_$i.json
  done
done
python - "$D" <<'PY'
import json, sys
from pathlib import Path
for key in ("pa200", "load1"):
    for label in ("1ms", "0.25ms"):
        runs = [json.loads(p.read_text())["tick"] for p in sorted(Path(sys.argv[1]).glob(f"{key}_{label}_*.json"))]
        print(key, label, "completed", [round(100 * r["completed_fraction"], 2) for r in runs],
              "p50/p99", [(round(r["p50_ms"], 1), round(r["p99_ms"], 1)) for r in runs],
              "inference", [round(r["inference_mean_ms"], 1) for r in runs])
PY
