#!/usr/bin/env bash
# The bundled flow re-exported with corrections fitted three other ways (about 2 minutes each).
set -euo pipefail
D=docs/results/val_choices/correction_hedge
M=graph_motion_glow_ros/models/stmg_realtime.pt
X="--data data/bandai_all.npz --export-from $M --ridge-alphas config/ridge_alphas.yaml"
PYTHONPATH=. python $D/export.py squared $X --export-to runs/corr_squared.pt --expert-correction config/expert_correction.yaml
PYTHONPATH=. python $D/export.py euclidean $X --export-to runs/corr_noise0.1.pt --expert-correction $D/noise0.1.yaml
PYTHONPATH=. python $D/export.py euclidean $X --export-to runs/corr_hidden128.pt --expert-correction $D/hidden128.yaml
