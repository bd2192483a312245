#!/usr/bin/env bash
# One entry point for set-up and the two everyday jobs.
#
#   ./run.sh demo    set up if needed, then run the live completer demo
#   ./run.sh test    set up if needed, then run the whole test suite
#   ./run.sh setup   only create .venv/ (pinned requirements) and colcon-build the package
#   ./run.sh shell   set up, then open a shell with the environment active
#
# Set-up is idempotent: the venv is rebuilt only when requirements.txt changes.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
cd "$ROOT"
VENV="$ROOT/.venv"
PYTHON_BIN="${PYTHON:-python3}"

setup_venv() {
  local want have
  want="$(sha256sum requirements.txt | cut -d' ' -f1)"
  have="$(cat "$VENV/.requirements.sha256" 2>/dev/null || true)"
  if [[ "$want" != "$have" ]]; then
    echo "[setup] creating $VENV with pinned requirements"
    "$PYTHON_BIN" -m venv "$VENV"
    touch "$VENV/COLCON_IGNORE"
    "$VENV/bin/python" -m pip install --quiet -r requirements.txt
    echo "$want" > "$VENV/.requirements.sha256"
  fi
}

activate() {
  # shellcheck disable=SC1091
  source "$VENV/bin/activate"
  set +u
  # shellcheck disable=SC1091
  [[ -f "$ROOT/install/setup.bash" ]] && source "$ROOT/install/setup.bash"
  set -u
  export AMENT_PREFIX_PATH="$ROOT/install/graph_motion_glow_ros:$VENV${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}"
  export RMW_IMPLEMENTATION="${RMW_IMPLEMENTATION:-rmw_fastrtps_cpp}"
  export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
}

build() {
  echo "[setup] colcon build"
  "$VENV/bin/colcon" --log-base "$ROOT/log" build --base-paths "$ROOT" \
    --build-base "$ROOT/build" --install-base "$ROOT/install" >"$ROOT/log/colcon-build.txt" 2>&1 \
    || { cat "$ROOT/log/colcon-build.txt"; exit 1; }
}

setup() {
  mkdir -p "$ROOT/log"
  setup_venv
  build
  activate
}

case "${1:-}" in
  setup) setup ;;
  test)
    shift; setup
    exec python -m pytest test "$@" ;;
  demo)
    shift; setup
    exec python -m graph_motion_glow_ros.demo "$@" ;;
  shell)
    setup; exec bash -i ;;
  *)
    sed -n '2,10p' "$0"; exit 2 ;;
esac
