#!/usr/bin/env bash
# Foot contact of the sampled futures (core/foot_lock.py): the settings chosen on 30 val clips,
# then the test split at three body scales with and without the lock. Run from the repository root
# with the project's virtual environment active (about 12 minutes on one core).
set -euo pipefail
export PYTHONPATH=.
OUT=docs/results
VAL="python -m graph_motion_glow_ros.evaluate stream --data data/bandai_all.npz \
  --checkpoint graph_motion_glow_ros/models/stmg_realtime.pt --split val --clips 30 --threads 1 \
  --scenarios RA --no-baselines --futures-every 10 --quiet"
# futures temperature, without the lock (the grid brackets the optimum)
sed 's/foot_lock: true /foot_lock: false/' config/completer.yaml > /tmp/completer_no_lock.yaml
for T in 1.0 1.2 1.4 1.7; do
  $VAL --completer-config /tmp/completer_no_lock.yaml --temperature "$T" \
    --json "$OUT/val_choices/futures_val30_T$T.json"
done
# lock settings: height margin (m), speed limit (m/s), release per frame
for setting in "0.03 1.5 0.5" "0.02 1.5 0.5" "0.05 1.5 0.5" "0.03 1.0 0.5" "0.03 2.5 0.5" \
               "0.03 1.5 0.25" "0.03 1.5 0.75"; do
  set -- $setting
  name="m$1_s$2_r$3"
  sed -e "s/foot_height_margin_m: 0.03/foot_height_margin_m: $1/" \
      -e "s/foot_max_speed_m_s: 1.5/foot_max_speed_m_s: $2/" \
      -e "s/foot_release: 0.5/foot_release: $3/" config/completer.yaml > "/tmp/completer_$name.yaml"
  $VAL --completer-config "/tmp/completer_$name.yaml" --json "$OUT/val_choices/foot_lock/$name.json"
done
# test split, three body sizes, the default settings with and without the lock
TEST="python -m graph_motion_glow_ros.evaluate stream --data data/bandai_all.npz \
  --checkpoint graph_motion_glow_ros/models/stmg_realtime.pt --split test --clips 10 --threads 1 \
  --scenarios RA --no-baselines --futures-every 10 --quiet --performer-scale 0.85 1.0 1.15"
$TEST --json "$OUT/futures_foot_lock/test_lock.json"
$TEST --completer-config /tmp/completer_no_lock.yaml --json "$OUT/futures_foot_lock/test_no_lock.json"
