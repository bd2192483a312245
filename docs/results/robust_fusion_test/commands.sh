#!/usr/bin/env bash
# The linear expert's fusion with the outlier hypotheses (`expert_outlier_probability`, chosen on
# val: docs/results/val_choices/robust_fusion/) on the test split: the six 100-clip completion runs
# of docs/results/sigma_parts_test/ (the same draw, masks, ridge and protocol; about 12 minutes),
# then the futures and the turn test of docs/results/antithetic_futures_test/ (about 10 minutes).
# Run from the repository root with `evaluate` on the PATH.
set -euo pipefail
export O=docs/results/robust_fusion_test
bash docs/results/sigma_parts_test/commands.sh
bash docs/results/antithetic_futures_test/commands.sh
