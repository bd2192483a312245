"""Print the held-controls val comparison from `evaluate stream` JSON files: the futures' min-of-8
FDE / ADE at 1 s (root-relative and world, cm) against zero velocity, APD, heel skating, and the
filled-joint error (cm) per scenario.

Usage: python summary.py FILE.json ...
"""

import json
import sys


def futures_line(name: str, performer: str, method: str, scores: dict) -> str:
    """One method's futures at one body as a line."""
    local, world = scores["root_relative"], scores["world"]
    ratio = local["samples"]["fde_min_1s"] / local["zero_velocity"]["fde_1s"]
    feet = scores["feet"]
    return (
        f"{name} {performer} {method}: root-relative ADE {local['samples']['ade_min_1s']:.2f}"
        f" FDE {local['samples']['fde_min_1s']:.2f} (zero velocity"
        f" {local['zero_velocity']['fde_1s']:.2f}, {ratio:.2f}x) mean trajectory FDE"
        f" {local['samples']['fde_traj_1s']:.2f} APD {local['apd_cm']:.2f} | world ADE"
        f" {world['samples']['ade_min_1s']:.2f} FDE {world['samples']['fde_min_1s']:.2f} |"
        f" skating {feet['samples']['skating_cm_s']:.1f} (truth"
        f" {feet['ground_truth']['skating_cm_s']:.1f}) v_tol95 {feet['samples']['v_tol95']}"
    )


for path in sys.argv[1:]:
    with open(path) as file:
        result = json.load(file)
    name = path.rsplit("/", 1)[-1]
    for performer, scores in result["performers"].items():
        futures = scores.get("futures") or {}
        pooled = futures.get("all") or next(iter(futures.values()), {})
        for method in ("model", "model/no_cmd_vel"):
            if method in pooled:
                print(futures_line(name, performer, method, pooled[method]))
        errors = " ".join(
            f"{s} {t['model']['filled_error_cm_mean']:.2f}" for s, t in scores["scenarios"].items()
        )
        print(f"{name} {performer}: {errors}")
