"""The runs of docs/results/ab_node_params.sh as one markdown table.

Per setting and label, each run's completed fraction, completion median / p99 / max, tick
inference and node CPU. From the repository root:
python docs/results/ab_summary.py FOLDER [LABEL ...]   (default: every label of LABELS)
"""

import json
import sys
from pathlib import Path

SETTINGS = {
    "pa200": "200 Hz PoseArray",
    "ma120": "120 Hz MarkerArray",
    "load1": "200 Hz, busy core",
}
LABELS = {
    "thread": "the lane's thread",
    "callback": "in the callback",
    "callback_depth30": "in the callback, input_depth 30",
    "auto": "auto",
}


def main(folder: str, labels: list[str]) -> None:
    """Print the markdown table of ``folder``'s runs of ``labels``."""
    header = ("setting", "frames completed", "p50 / p99 / max (ms) per run", "tick inference (ms)")
    print("| " + " | ".join(header) + " | node CPU % |")
    print("|---|---|---|---|---|")
    for key, setting in SETTINGS.items():
        for label in labels:
            runs = [
                json.loads(p.read_text())["tick"]
                for p in sorted(Path(folder).glob(f"{key}_{label}_[0-9].json"))
            ]
            if not runs:
                continue
            done = " / ".join(f"{100 * r['completed_fraction']:.2f}" for r in runs)
            lat = ", ".join(
                f"{r['p50_ms']:.1f} / {r['p99_ms']:.1f} / {r['max_ms']:.0f}" for r in runs
            )
            inference = " / ".join(f"{r['inference_mean_ms']:.1f}" for r in runs)
            cpu = " / ".join(f"{r['cpu_percent']:.0f}" for r in runs)
            name = LABELS.get(label, label)
            print(f"| {setting}, {name} | {done} % | {lat} | {inference} | {cpu} |")


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2:] or list(LABELS))
