"""The test runs of future_control_spread beside the default's (markdown).

Usage: python table.py DEFAULT.json [DEFAULT.json ...] -- SPREAD.json [SPREAD.json ...]
(the runs of one group of scales each; the later file's scale replaces an earlier one's)
Per performer scale, with the clip's control as cmd_vel and without: min-of-8 at 1 s (cm; x zero
velocity) root-relative and in the world, the mean trajectory's world FDE, world APD and the
sampled heels' skating, every scenario pooled; then whether the completion is the same.
"""

import json
import sys

METHODS = (("model", "cmd_vel"), ("model/no_cmd_vel", "none"))


def performers(paths: list[str]) -> dict:
    """The performers of the JSON files at ``paths``, merged (one file per group of scales)."""
    merged = {}
    for path in paths:
        merged.update(json.load(open(path))["performers"])
    return merged


def ratio(scores: dict, kind: str) -> str:
    """Min-of-8 ``kind`` (fde, ade) at 1 s and its ratio to zero velocity."""
    value = scores["samples"][f"{kind}_min_1s"]
    return f"{value:.2f} ({value / scores['zero_velocity'][f'{kind}_1s']:.3f})"


def row(label: str, scale: str, futures: dict, cmd: str) -> str:
    """One markdown row of one run's futures."""
    cells = [
        ratio(futures["root_relative"], "fde"),
        ratio(futures["root_relative"], "ade"),
        ratio(futures["world"], "fde"),
        ratio(futures["world"], "ade"),
        f"{futures['world']['samples']['fde_traj_1s']:.2f}",
        f"{futures['world']['apd_cm']:.2f}",
        f"{futures['feet']['samples']['skating_cm_s']:.1f}",
    ]
    return f"| {scale} | {label} | {cmd} | " + " | ".join(cells) + " |"


def filled_errors(run: dict) -> dict:
    """Every method's filled-joint error (mean, p95) per scenario of one performer scale."""
    return {
        (name, method): (scores["filled_error_cm_mean"], scores["filled_error_cm_p95"])
        for name, methods in run["scenarios"].items()
        for method, scores in methods.items()
    }


def main() -> None:
    """Print the table of the default's file and the spread's files."""
    split = sys.argv.index("--")
    default, spread = performers(sys.argv[1:split]), performers(sys.argv[split + 1 :])
    print(
        "| scale | spread | cmd_vel | root-rel. FDE | root-rel. ADE | world FDE | world ADE "
        "| world mean traj. FDE | world APD | skating cm/s |"
    )
    print("|---" * 10 + "|")
    for scale in spread:
        for method, cmd in METHODS:
            for label, runs in (("0 (default)", default), ("0.5", spread)):
                print(row(label, scale, runs[scale]["futures"]["all"][method], cmd))
    same = all(filled_errors(default[s]) == filled_errors(spread[s]) for s in spread)
    print(f"\nfilled-joint errors of every scenario and method the same in both: {same}")


if __name__ == "__main__":
    main()
