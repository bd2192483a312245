#!/usr/bin/env bash
# The node's cost against the code the latency targets were met with (docs/results.md §3,
# bench_76e35694_dec24 was run with code d0d89ee and the same model file): 200 Hz PoseArray, 60 s runs alternating
# that code's installed node and this one's, on the same machine minutes apart. Run from the
# repository root in the virtual environment after `colcon build`, with nothing else running; about 9 minutes.
# D=FOLDER writes the runs there instead; OLD=DIR the earlier checkout (default /tmp/oldwt).
set -euo pipefail
D=${D:-docs/results/bench_ab_d0d89ee_dec25}
OLD=${OLD:-/tmp/oldwt} PROBE=1 bash docs/results/ab_nodes.sh d0d89ee "$D" pa200 \
  --only tick --duration 60 --threads 1 --marker-rate 200
