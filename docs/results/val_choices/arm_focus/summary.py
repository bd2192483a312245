"""Print the arm-focus val comparison from `evaluate stream` JSON files: filled-joint error
(cm) per scenario, the right arm's per content of the clips, and the filled joints' 1σ / 2σ
coverage.

Usage: python summary.py FILE.json ...
"""

import json
import sys

CONTENTS = ("wave-both-hands", "raise-up-both-hands", "wave-left-hand", "run", "walk")

for path in sys.argv[1:]:
    with open(path) as file:
        result = json.load(file)
    for name, performer in result["performers"].items():
        scenarios = performer["scenarios"]
        scores = " ".join(
            f"{s} {t['model']['filled_error_cm_mean']:.2f}" for s, t in scenarios.items()
        )
        by_content = scenarios["RA"]["model"]["filled_error_cm_by_content"]
        arm = " ".join(
            f"{k} {by_content[k]['filled_error_cm_mean']:.1f}" for k in CONTENTS if k in by_content
        )
        cover = performer["calibration"]["model"]["all"]
        print(
            f"{path.rsplit('/', 1)[-1]} {name}: {scores} | RA: {arm} | "
            f"1σ {100 * cover['within_1sigma']:.1f} % 2σ {100 * cover['within_2sigma']:.1f} %"
        )
