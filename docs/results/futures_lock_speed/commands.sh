#!/usr/bin/env bash
# The foot lock's speed limit (foot_max_speed_m_s) 1.5 -> 2.0 m/s: val at three body sizes, then the
# 10 test clips of the futures protocol. Run from the repository root, the environment active.
set -euo pipefail
O=docs/results/futures_lock_speed
for s in 1.5 2.0 2.5; do
  sed -e "s/foot_max_speed_m_s: 2.0/foot_max_speed_m_s: $s/" config/completer.yaml > /tmp/completer_s$s.yaml
done
V="evaluate stream --data data/bandai_all.npz --checkpoint graph_motion_glow_ros/models/stmg_realtime.pt \
   --split val --clips 30 --threads 1 --scenarios RA --no-baselines --futures-every 10 --quiet"
for s in 1.5 2.0 2.5; do $V --completer-config /tmp/completer_s$s.yaml --json $O/val30_x1_s$s.json; done
for s in 1.5 2.0; do
  $V --completer-config /tmp/completer_s$s.yaml --performer-scale 0.85 1.15 --json $O/val30_x0.85_x1.15_s$s.json
done
F="evaluate stream --data data/bandai_all.npz --checkpoint graph_motion_glow_ros/models/stmg_realtime.pt \
   --split test --clips 10 --threads 1 --ridge-alphas config/ridge_alphas.yaml --futures-every 10 \
   --futures-without-cmd-vel --scenarios RA LL RA+LL R4M --quiet"
$F --performer-scale 1.0 --json $O/futures_test10_x1.json        # 2.0 m/s, config/completer.yaml
$F --performer-scale 0.85 1.15 --json $O/futures_test10_x0.85_x1.15.json
# 1.5 m/s on the same test clips: docs/results/expert_correction_test/futures_test10_*.json
