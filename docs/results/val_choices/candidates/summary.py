"""Table of sweep.py outputs: mean filled error (cm) per scenario and setting, pooled coverage.

Usage: python summary.py RUN.json [RUN.json ...]
"""

import json
import sys

import numpy as np


def main(paths: list[str]) -> None:
    """Print the markdown table of the runs in ``paths``."""
    runs = [json.load(open(p)) for p in paths]
    scenarios = runs[0]["scenarios"]
    print("| setting | " + " | ".join(scenarios) + " | mean | 1σ / 2σ % |")
    print("|---" * (len(scenarios) + 3) + "|")
    for setting in runs[0]["runs"]:
        rows = [r["runs"][setting] for r in runs]
        error = sum(np.array(r["error"]) for r in rows)
        count = sum(np.array(r["count"]) for r in rows)
        mean = error / count
        cover = [100 * sum(sum(r[f"within_{k}sigma"]) for r in rows) / count.sum() for k in (1, 2)]
        cells = " | ".join(f"{e:.3f}" for e in mean)
        print(f"| {setting or 'bundled'} | {cells} | {mean.mean():.3f} | "
              f"{cover[0]:.1f} / {cover[1]:.1f} |")


if __name__ == "__main__":
    main(sys.argv[1:])
