"""The futures without ``cmd_vel`` of evaluate stream JSON files, side by side (markdown).

Usage: python table.py LABEL=FILE [LABEL=FILE ...]
Min-of-8 at 1 s (cm; × zero velocity), the mean trajectory's FDE, APD and the sampled heels'
skating (ground truth in brackets), every performer scale of each file, every scenario pooled.
"""

import json
import sys


def rows(label: str, path: str) -> list[str]:
    """One markdown row per performer scale of the file at ``path``."""
    out = []
    for scale, performer in json.load(open(path))["performers"].items():
        futures = performer["futures"]["all"]["model/no_cmd_vel"]
        cells = []
        for frame in ("root_relative", "world"):
            samples, zero = futures[frame]["samples"], futures[frame]["zero_velocity"]
            for kind in ("fde", "ade"):
                value = samples[f"{kind}_min_1s"]
                cells.append(f"{value:.2f} ({value / zero[f'{kind}_1s']:.3f})")
            cells.append(f"{samples['fde_traj_1s']:.2f}")
        feet = futures["feet"]
        cells.append(f"{futures['root_relative']['apd_cm']:.2f}")
        cells.append(
            f"{feet['samples']['skating_cm_s']:.1f} ({feet['ground_truth']['skating_cm_s']:.1f})"
        )
        out.append(f"| {scale} | {label} | " + " | ".join(cells) + " |")
    return out


def main() -> None:
    """Print the table of the NAME=FILE arguments."""
    print(
        "| scale | control | root-rel. FDE | root-rel. ADE | root-rel. mean traj. FDE | world FDE "
        "| world ADE | world mean traj. FDE | APD root-rel. | skating cm/s (truth) |"
    )
    print("|---" * 10 + "|")
    for item in sys.argv[1:]:
        label, _, path = item.partition("=")
        print("\n".join(rows(label, path)))


if __name__ == "__main__":
    main()
