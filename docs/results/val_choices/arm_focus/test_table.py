"""Print the test comparison of two sets of `evaluate stream` JSON files (the six 100-clip test
runs of docs/results.md §2): model / linear (cm, ratio) per scenario and scale, the bone-length
RMSE and the filled joints' 1σ / 2σ coverage.

Usage: python test_table.py NEW_DIR OLD_DIR
"""

import json
import sys
from pathlib import Path

RUNS = ("test100_RA_R4M", "test100_LL_RALL", "test100_bursts", "test100_long",
        "test100_RA_R4M_x0.85_x1.15", "test100_LL_RALL_x0.85_x1.15")


def rows(folder: Path) -> dict[tuple[str, str], tuple[float, float, float, float, float]]:
    """(scenario, performer) -> (model cm, linear cm, bone RMSE cm, 1σ, 2σ)."""
    table = {}
    for run in RUNS:
        result = json.loads((folder / f"{run}.json").read_text())
        for name, performer in result["performers"].items():
            for scenario, scores in performer["scenarios"].items():
                cover = performer["calibration"]["model"][scenario]
                table[scenario, name] = (
                    scores["model"]["filled_error_cm_mean"],
                    scores["linear"]["filled_error_cm_mean"],
                    scores["model"]["bone_rmse_cm"],
                    cover["within_1sigma"],
                    cover["within_2sigma"],
                )
    return table


new, old = rows(Path(sys.argv[1])), rows(Path(sys.argv[2]))
print(
    "| scenario | scale | new model / linear (ratio) | old model / linear (ratio) "
    "| new 1σ / 2σ | old 1σ / 2σ | new bone RMSE |"
)
print("|---|---|---|---|---|---|---|")
for key in sorted(new, key=lambda k: (k[1] != "x1", k[1], k[0])):
    n, o = new[key], old[key]
    print(
        f"| {key[0]} | {key[1]} | {n[0]:.2f} / {n[1]:.2f} ({n[0] / n[1]:.2f}) | "
        f"{o[0]:.2f} / {o[1]:.2f} ({o[0] / o[1]:.2f}) | {100 * n[3]:.1f} / {100 * n[4]:.1f} % | "
        f"{100 * o[3]:.1f} / {100 * o[4]:.1f} % | {n[2]:.3f} |"
    )
