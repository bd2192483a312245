"""The per-joint choice of linear_expert_factors from the two runs of per_joint_errors.py: for each
joint, with its mirror joint pooled, the factor of the grid with the lowest mean filled error."""
import json
import sys

import numpy as np

runs = [json.load(open(path)) for path in sys.argv[1:]]
grid = runs[0]["grid"]
count = sum(np.array(r["count"]).sum(0) for r in runs)
total = {a: sum(np.array(r["total"][str(a)]).sum(0) for r in runs) for a in grid}
groups = [[0], [1, 5], [2, 6], [3, 7], [4, 8], [9], [10], [11], [12], [13, 17], [14, 18], [15, 19],
          [16, 20]]
chosen = [0.0] * 21
for joints in groups:
    errors = [sum(total[a][j] for j in joints) / sum(count[j] for j in joints) for a in grid]
    for j in joints:
        chosen[j] = grid[int(np.argmin(errors))]
    print(joints, " ".join(f"{e:.3f}" for e in errors), "->", grid[int(np.argmin(errors))])
print("linear_expert_factors:", chosen)
