"""The futures of evaluate stream JSON files with each future's own control deviation (markdown).

Usage: python table.py FILE [FILE ...]   (files named <what>_<f>_val30.json)
Min-of-8 at 1 s (cm; x zero velocity) with the clip's control as cmd_vel and without, the mean
trajectory's FDE, APD and the sampled heels' skating, every performer scale, scenarios pooled.
"""

import json
import re
import sys

METHODS = (("model", "cmd_vel"), ("model/no_cmd_vel", "none"))
FRAMES = (("root_relative", "root-rel."), ("world", "world"))
MEASURES = ("FDE", "ADE", "mean traj. FDE", "APD")


def cell(futures: dict, frame: str, measure: str) -> str:
    """One measure of one coordinate frame, formatted."""
    scores = futures[frame]
    if measure == "APD":
        return f"{scores['apd_cm']:.2f}"
    if measure == "mean traj. FDE":
        return f"{scores['samples']['fde_traj_1s']:.2f}"
    kind = measure.lower()
    value = scores["samples"][f"{kind}_min_1s"]
    return f"{value:.2f} ({value / scores['zero_velocity'][f'{kind}_1s']:.3f})"


def rows(path: str) -> list[str]:
    """One markdown row per performer scale and control of the file at ``path``."""
    name = " ".join(re.search(r"([a-z]+)_([0-9.]+)_val30", path).groups())
    out = []
    for scale, performer in json.load(open(path))["performers"].items():
        for method, label in METHODS:
            futures = performer["futures"]["all"][method]
            cells = [cell(futures, frame, m) for frame, _ in FRAMES for m in MEASURES]
            cells.append(f"{futures['feet']['samples']['skating_cm_s']:.1f}")
            out.append(f"| {name} | {scale} | {label} | " + " | ".join(cells) + " |")
    return out


def main() -> None:
    """Print the table of the files given."""
    titles = [f"{short} {m}" for _, short in FRAMES for m in MEASURES]
    print("| spread | scale | cmd_vel | " + " | ".join(titles) + " | skating cm/s |")
    print("|---" * (len(titles) + 4) + "|")
    for path in sys.argv[1:]:
        print("\n".join(rows(path)))


if __name__ == "__main__":
    main()
