#!/usr/bin/env bash
# The node's cost against the code the latency targets were met with (docs/results.md §3,
# bench_76e35694_dec24 was run with code d0d89ee and the same model file): 200 Hz PoseArray, 60 s runs alternating
# that code's installed node and this one's, on the same machine minutes apart. Run from the
# repository root in the virtual environment after `colcon build`, with nothing else running; about 9 minutes.
# D=FOLDER writes the runs there instead.
set -euo pipefail
D=${D:-docs/results/bench_ab_d0d89ee_dec25}
OLD=${OLD:-/tmp/oldwt}
if [ ! -d "$OLD/install" ]; then
  git worktree add "$OLD" d0d89ee
  (cd "$OLD" && colcon --log-base log build --base-paths . --build-base build --install-base install)
fi
B="--only tick --duration 60 --threads 1 --marker-rate 200"
# each run with its own installation on the paths (the bench finds the node through them)
run_with() {
  local prefix=$1/install/graph_motion_glow_ros; shift
  AMENT_PREFIX_PATH=$prefix:$VIRTUAL_ENV PYTHONPATH=$prefix/lib/python3.11/site-packages \
    "$prefix/lib/graph_motion_glow_ros/bench" "$@"
}
probe() { python -c "import time; t = time.perf_counter(); sum(range(30_000_000)); print('speed probe', round(time.perf_counter() - t, 3), 's')"; }
for i in 1 2 3; do
  probe
  run_with "$OLD" $B --json $D/pa200_d0d89ee_$i.json
  probe
  run_with "$PWD" $B --json $D/pa200_now_$i.json
done
