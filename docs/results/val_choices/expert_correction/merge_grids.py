"""Merge two per_joint_errors.py runs of the same clips, body and scenarios with different factor
grids into one (the union of the grids), for choose.py.

Usage: python merge_grids.py FIRST.json SECOND.json OUT.json
"""

import json
import sys

first, second = (json.load(open(path)) for path in sys.argv[1:3])
if first["clips"] != second["clips"] or first["count"] != second["count"]:
    raise SystemExit("the runs differ in clips or masks")
merged = dict(first)
for key in ("total", "bracketed_total"):
    merged[key] = {**first[key], **second[key]}
merged["grid"] = sorted(set(first["grid"]) | set(second["grid"]))
with open(sys.argv[3], "w") as file:
    json.dump(merged, file)
