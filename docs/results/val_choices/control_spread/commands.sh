#!/usr/bin/env bash
# Each future's own deviation from the held control (future_control_spread), chosen on val: the
# 30 val clips, RA, every 10th tick, K = 8, x1.0 and x1.15, with the clip's control as cmd_vel and
# without. "spread f": f x (0.148, 0.102, 0.307), the std of the next second's mean control about
# a frame's own on the train split (spread_scale.py); "translation f": the same without the yaw
# rate's. Two runs side by side; about 25 minutes.
set -euo pipefail
O=docs/results/val_choices/control_spread
V="evaluate stream --data data/bandai_all.npz --checkpoint graph_motion_glow_ros/models/stmg_realtime.pt \
   --split val --clips 30 --threads 1 --no-baselines --scenarios RA --futures-every 10 --futures-without-cmd-vel \
   --performer-scale 1.0 1.15 --quiet"
run() {  # run KIND FACTOR: one val run, KIND spread or translation
  local kind=$1 f=$2
  python - "$kind" "$f" > $O/${kind}_$f.yaml <<'PY'
import sys
kind, f = sys.argv[1], float(sys.argv[2])
spread = [round(f * s, 4) for s in (0.148, 0.102, 0.307 if kind == "spread" else 0.0)]
for line in open("config/completer.yaml"):
    if line.strip().startswith("future_control_spread:"):
        line = f"    future_control_spread: {spread}\n"
    print(line, end="")
PY
  $V --completer-config $O/${kind}_$f.yaml --json $O/${kind}_${f}_val30.json > $O/${kind}_${f}_val30.md
}
PYTHONPATH=. python $O/spread_scale.py > $O/spread_scale.txt
for pair in "spread 0;spread 0.5" "spread 1.0;spread 1.5" "spread 0.25;spread 0.75" \
            "translation 0.5;translation 1.0" "translation 1.5;translation 2.0"; do
  run ${pair%;*} & run ${pair#*;}; wait
done
python $O/table.py $O/spread_{0,0.25,0.5,0.75,1.0,1.5}_val30.json $O/translation_{0.5,1.0,1.5,2.0}_val30.json \
  > $O/table.md
