"""Print the val comparison of compare.py's outputs: filled-joint error (cm) per scenario, and the
right arm's per content of the clips.  Usage: python summary.py FILE.json ..."""

import json
import sys

CONTENTS = ("wave-both-hands", "raise-up-both-hands", "wave-left-hand", "run", "walk-turn-left")

for path in sys.argv[1:]:
    with open(path) as file:
        result = json.load(file)
    sums = result["sums"]
    scores = " ".join(f"{s} {e / n:.2f}" for s, (e, n) in ((s, t["all"]) for s, t in sums.items()))
    arm = " ".join(
        f"{k} {sums['RA'][k][0] / sums['RA'][k][1]:.1f}" for k in CONTENTS if k in sums["RA"]
    )
    calibration = result.get("calibration")
    cover = (
        f" | 1σ {100 * calibration['within_1sigma']:.1f} % 2σ {100 * calibration['within_2sigma']:.1f} %"
        if calibration
        else ""
    )
    print(f"x{result['scale']} {result['variant']}: {scores} | RA: {arm}{cover}")
