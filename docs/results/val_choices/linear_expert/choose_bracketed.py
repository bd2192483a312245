"""From runs of per_joint_errors.py: the factor for joints between observed ones (every joint's
bracketed frames pooled), and per joint (mirror joints pooled) the factor for its other filled
frames; each the grid's factor with the lowest mean filled error.

Usage: python choose_bracketed.py RUN.json [RUN.json ...]
"""

import json
import sys

import numpy as np

GROUPS = [[0], [1, 5], [2, 6], [3, 7], [4, 8], [9], [10], [11], [12], [13, 17], [14, 18], [15, 19],
          [16, 20]]


def main(paths: list[str]) -> None:
    runs = [json.load(open(path)) for path in paths]
    grid = runs[0]["grid"]

    def summed(key: str) -> np.ndarray:  # (V,) over runs and scenarios
        return sum(np.array(r[key]).sum(0) for r in runs)

    pinned_count = summed("bracketed_count")
    pinned = {a: sum(np.array(r["bracketed_total"][str(a)]).sum(0) for r in runs) for a in grid}
    free_count = summed("count") - pinned_count
    free = {a: sum(np.array(r["total"][str(a)]).sum(0) for r in runs) - pinned[a] for a in grid}
    errors = [pinned[a].sum() / pinned_count.sum() for a in grid]
    print(f"bracketed ({int(pinned_count.sum())} joint-frames):",
          " ".join(f"{e:.3f}" for e in errors), "->", grid[int(np.argmin(errors))])
    for joints in GROUPS:
        n = sum(free_count[j] for j in joints)
        if n == 0:
            continue
        errors = [sum(free[a][j] for j in joints) / n for a in grid]
        print(joints, f"({int(n)})", " ".join(f"{e:.3f}" for e in errors), "->",
              grid[int(np.argmin(errors))])


if __name__ == "__main__":
    main(sys.argv[1:])
