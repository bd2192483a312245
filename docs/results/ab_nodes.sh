#!/usr/bin/env bash
# Alternate the installed node of an earlier commit with this checkout's: three pairs of
# `bench` runs on the same machine, minutes apart (docs/results.md §3). Run from the repository
# root in the virtual environment after `colcon build`, with nothing else running.
#   bash docs/results/ab_nodes.sh COMMIT OUT_DIR NAME BENCH_ARGS...
# writes OUT_DIR/NAME_COMMIT_i.json (or NAME_before_i.json with LABEL=before) and
# OUT_DIR/NAME_now_i.json; the earlier commit is checked out and built in $OLD (default
# /tmp/oldwt_COMMIT) once. PROBE=1 prints a Python speed probe before each run.
set -euo pipefail
COMMIT=$1 D=$2 NAME=$3
shift 3
OLD=${OLD:-/tmp/oldwt_$COMMIT}
LABEL=${LABEL:-$COMMIT}
if [ ! -d "$OLD/install" ]; then
  git worktree add "$OLD" "$COMMIT"
  (cd "$OLD" && colcon --log-base log build --base-paths . --build-base build --install-base install)
fi
# each run with its own installation on the paths (the bench finds the node through them)
run_with() {
  local prefix=$1/install/graph_motion_glow_ros; shift
  AMENT_PREFIX_PATH=$prefix:$VIRTUAL_ENV PYTHONPATH=$prefix/lib/python3.11/site-packages \
    "$prefix/lib/graph_motion_glow_ros/bench" "$@"
}
probe() {
  [ "${PROBE:-0}" = 1 ] || return 0
  python -c "import time; t = time.perf_counter(); sum(range(30_000_000)); print('speed probe', round(time.perf_counter() - t, 3), 's')"
}
for i in 1 2 3; do
  probe
  run_with "$OLD" "$@" --json "$D/${NAME}_${LABEL}_$i.json"
  probe
  run_with "$PWD" "$@" --json "$D/${NAME}_now_$i.json"
done
