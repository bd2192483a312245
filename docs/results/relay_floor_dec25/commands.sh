#!/usr/bin/env bash
# The middleware's and rclpy's own latency on this machine, against the node's (docs/results.md §3).
# Three rounds, alternated: a bare relay; the relay with the completer ticking on a thread of its
# process; the completer node at 200 Hz PoseArray without futures (bench). 20 s each, 200 Hz.
# From the repository root, in the ./run.sh shell environment, nothing else running (~5 min).
set -euo pipefail
D=docs/results/relay_floor_dec25
export ROS_DOMAIN_ID=${ROS_DOMAIN_ID:-77}
for round in 1 2 3; do
  for mode in alone tick; do
    arg=""; [ "$mode" = tick ] && arg=tick
    PYTHONPATH=. python $D/relay.py $arg > /tmp/relay_process.log & relay=$!
    sleep 8
    echo "round $round, relay $mode: $(python $D/probe.py 200 20)" | tee -a $D/relay.txt
    kill -INT $relay; wait $relay || true
    [ "$mode" = tick ] && echo "  its completer's $(tail -1 /tmp/relay_process.log)" | tee -a $D/relay.txt
  done
  bench --only tick --duration 20 --threads 1 --marker-rate 200 --node-param num_futures:=0 \
      --json $D/node_round$round.json > /dev/null
  python - "$D/node_round$round.json" "$round" <<'PY' | tee -a $D/relay.txt
import json, sys
t = json.load(open(sys.argv[1]))["tick"]
print(f"round {sys.argv[2]}, completer node (no futures): completed {t['completed_fraction']:.4f} "
      f"median {t['p50_ms']:.2f} p99 {t['p99_ms']:.2f} max {t['max_ms']:.2f} ms, "
      f"tick inference {t['inference_mean_ms']:.2f} ms")
PY
done
