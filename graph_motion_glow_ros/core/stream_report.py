"""Markdown tables of ``evaluate stream`` results (core.stream_eval.evaluate_performers).

Every figure is in cm (errors, ADE/FDE, APD, bone RMSE) or a fraction (coverage); definitions in
docs/evaluation.md.
"""

from __future__ import annotations

import math
from typing import Any

HORIZON_TAGS = ("0.5s", "1s")


def cell(value: Any, digits: int = 1) -> str:
    """A number for a table, ``—`` for None or non-finite."""
    return "—" if value is None or not math.isfinite(value) else f"{value:.{digits}f}"


def _ratio(numerator: Any, denominator: Any) -> float | None:
    if numerator is None or not denominator or not math.isfinite(denominator):
        return None
    return numerator / denominator


def scenario_table(scores: dict[str, Any]) -> str:
    """Filled-joint error mean / p95 per scenario and method, and the model / linear ratio."""
    methods = list(next(iter(scores.values())))
    ratio = "model" in methods and "linear" in methods
    lines = [
        "| scenario | " + " | ".join(methods) + (" | model / linear |" if ratio else " |"),
        "|" + "---|" * (len(methods) + 1 + ratio),
    ]
    for scenario, by_method in scores.items():
        cells = [
            f"{cell(by_method[m]['filled_error_cm_mean'])} / "
            f"{cell(by_method[m]['filled_error_cm_p95'])}"
            for m in methods
        ]
        if ratio:
            cells.append(
                cell(
                    _ratio(
                        by_method["model"]["filled_error_cm_mean"],
                        by_method["linear"]["filled_error_cm_mean"],
                    ),
                    2,
                )
            )
        lines.append(f"| {scenario} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def body_table(performers: dict[str, Any], reference: str = "x1") -> str:
    """Per scenario and performer: model and linear error, their ratio, and the model's error
    relative to its error on the ``reference`` performer."""
    names = list(performers)
    scenarios = list(next(iter(performers.values()))["scenarios"])
    lines = [
        "| scenario | "
        + " | ".join(f"{n}: model / linear (ratio; vs {reference})" for n in names)
        + " |",
        "|" + "---|" * (len(names) + 1),
    ]
    for scenario in scenarios:
        cells = []
        for name in names:
            scores = performers[name]["scenarios"][scenario]
            model, linear = (
                scores["model"]["filled_error_cm_mean"],
                scores["linear"]["filled_error_cm_mean"],
            )
            base = (
                performers.get(reference, {})
                .get("scenarios", {})
                .get(scenario, {})
                .get("model", {})
            )
            cells.append(
                f"{cell(model)} / {cell(linear)} ({cell(_ratio(model, linear), 2)}; "
                f"{cell(_ratio(model, base.get('filled_error_cm_mean')), 2)})"
            )
        lines.append(f"| {scenario} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def content_table(scenarios: dict[str, Any]) -> str:
    """Per scenario and content of the clips (walk, wave, ...): model and linear error and their
    ratio, with the clips of each content."""
    by_content = {
        scenario: {m: scores[m].get("filled_error_cm_by_content", {}) for m in ("model", "linear")}
        for scenario, scores in scenarios.items()
    }
    contents = sorted({c for entry in by_content.values() for c in entry["model"]})
    clips = {
        c: next(e["model"][c]["clips"] for e in by_content.values() if c in e["model"])
        for c in contents
    }
    lines = [
        "| scenario | " + " | ".join(f"{c} ({clips[c]})" for c in contents) + " |",
        "|" + "---|" * (len(contents) + 1),
    ]
    for scenario, entry in by_content.items():
        cells = []
        for content in contents:
            model = entry["model"].get(content, {}).get("filled_error_cm_mean")
            linear = entry["linear"].get(content, {}).get("filled_error_cm_mean")
            cells.append(f"{cell(model)} / {cell(linear)} ({cell(_ratio(model, linear), 2)})")
        lines.append(f"| {scenario} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def bones_and_calibration_table(performers: dict[str, Any]) -> str:
    """Per performer: bone-length RMSE of completed poses (mean over scenarios) of the model and
    the
    linear baseline, and the model's 1σ / 2σ coverage with the best uncertainty factor."""
    lines = [
        "| performer | model bone RMSE | linear bone RMSE | 1σ coverage | 2σ coverage "
        "| best factor "
        "(1σ / 2σ at it) |",
        "|---|---|---|---|---|---|",
    ]
    for name, entry in performers.items():
        bones = {
            m: [s[m]["bone_rmse_cm"] for s in entry["scenarios"].values() if m in s]
            for m in ("model", "linear")
        }
        mean = {m: sum(v) / len(v) if v else None for m, v in bones.items()}
        calibration = entry.get("calibration", {}).get("model", {}).get("all", {})
        best = calibration.get("best_scale", {})
        lines.append(
            f"| {name} | {cell(mean['model'], 2)} | {cell(mean['linear'], 2)} | "
            f"{cell(calibration.get('within_1sigma'), 3)} | "
            f"{cell(calibration.get('within_2sigma'), 3)} | "
            f"{cell(best.get('factor'), 2)} ({cell(best.get('within_1sigma'), 3)} / "
            f"{cell(best.get('within_2sigma'), 3)}) |"
        )
    return "\n".join(lines)


def futures_table(performers: dict[str, Any], coordinates: str = "world") -> str:
    """Futures over all scenarios per performer and method (min-of-K / mean-of-K / mean trajectory
    ADE and FDE at 0.5 s and 1 s, APD), with the zero- and constant-velocity baselines of the same
    ticks."""
    header = (
        ["performer", "method"]
        + [
            f"{kind} {h}"
            for h in HORIZON_TAGS
            for kind in ("ADE min/mean/traj", "FDE min/mean/traj")
        ]
        + ["APD"]
    )
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for name, entry in performers.items():
        futures = entry.get("futures", {}).get("all", {})
        for method, scores in futures.items():
            block = scores.get(coordinates, {})
            samples = block.get("samples", {})
            cells = [
                f"{cell(samples.get(f'{e}_min_{h}'))}/{cell(samples.get(f'{e}_mean_{h}'))}/"
                f"{cell(samples.get(f'{e}_traj_{h}'))}"
                for h in HORIZON_TAGS
                for e in ("ade", "fde")
            ]
            lines.append(
                f"| {name} | {method} | " + " | ".join(cells) + f" | {cell(block.get('apd_cm'))} |"
            )
        any_scores = next(iter(futures.values()), {}).get(coordinates, {})
        for baseline in ("zero_velocity", "constant_velocity"):
            values = any_scores.get(baseline, {})
            cells = [cell(values.get(f"{e}_{h}")) for h in HORIZON_TAGS for e in ("ade", "fde")]
            lines.append(f"| {name} | {baseline} | " + " | ".join(cells) + " | — |")
    return "\n".join(lines)


def feet_table(performers: dict[str, Any]) -> str:
    """Foot skating (heel speed in contact, cm/s) and footstep statistics of the sampled
    futures."""
    lines = [
        "| performer | method | skating cm/s | contact fraction | f_est | v_tol95 cm/s "
        "| step s (μ/σ) |",
        "|---|---|---|---|---|---|---|",
    ]
    for name, entry in performers.items():
        futures = entry.get("futures", {}).get("all", {})
        rows = [(m, s.get("feet", {}).get("samples", {})) for m, s in futures.items()]
        if futures:
            rows.append(
                (
                    "ground truth",
                    next(iter(futures.values())).get("feet", {}).get("ground_truth", {}),
                )
            )
        for method, feet in rows:
            lines.append(
                f"| {name} | {method} | {cell(feet.get('skating_cm_s'))} | "
                f"{cell(feet.get('contact_fraction'), 2)} "
                f"| {cell(feet.get('f_est'), 2)} | {cell(feet.get('v_tol95'))} | "
                f"{cell(feet.get('step_duration_mean_s'), 2)}/"
                f"{cell(feet.get('step_duration_std_s'), 2)} |"
            )
    return "\n".join(lines)


def input_rate_table(entry: dict[str, Any], rate_hz: float) -> str:
    """Filled-joint error (cm) of every frame at the input rate against the model-rate figure of
    the same clips and masks, per scenario and method."""
    lines = [
        f"| scenario | method | model rate | {rate_hz:g} Hz, every frame | ratio |",
        "|---|---|---|---|---|",
    ]
    for scenario, by_method in entry["input_rate"].items():
        for method, scores in by_method.items():
            tick = entry["scenarios"][scenario][method]["filled_error_cm_mean"]
            fast = scores["filled_error_cm_mean"]
            lines.append(
                f"| {scenario} | {method} | {cell(tick)} | {cell(fast)} | "
                f"{cell(_ratio(fast, tick), 2)} |"
            )
    return "\n".join(lines)


def turn_table(performers: dict[str, Any]) -> str:
    """The turn test: the mean future's heading change at the horizon per commanded yaw rate."""
    lines = [
        "| performer | method | yaw rate rad/s | commanded rad | turn rad | ratio mean / median "
        "| within 25 % | the pose's own rad | ticks |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for name, entry in performers.items():
        for method, by_rate in entry.get("turns", {}).items():
            for rate, t in by_rate.items():
                lines.append(
                    f"| {name} | {method} | {rate} | {cell(t['expected_rad'], 2)} | "
                    f"{cell(t['turn_rad_mean'], 3)} | {cell(t['turn_ratio_mean'], 2)} / "
                    f"{cell(t['turn_ratio_median'], 2)} | {cell(t['within_25pct_fraction'], 2)} "
                    f"| {cell(t['body_rad_mean'], 3)} | {t['ticks']} |"
                )
    return "\n".join(lines)


def stream_report(result: dict[str, Any]) -> str:
    """Every table of an ``evaluate stream`` result."""
    performers = result["performers"]
    parts = []
    for name, entry in performers.items():
        parts.append(
            f"### performer {name}: filled-joint error, mean / p95 (cm)\n\n"
            + scenario_table(entry["scenarios"])
        )
    methods = next(iter(next(iter(performers.values()))["scenarios"].values()))
    if "model" in methods and "linear" in methods:
        parts.append("### model vs linear per performer (cm)\n\n" + body_table(performers))
        for name, entry in performers.items():
            scores = next(iter(entry["scenarios"].values()))
            if "filled_error_cm_by_content" in scores["model"]:
                parts.append(
                    f"### performer {name}: model / linear by content of the clips (cm; ratio)"
                    "\n\n" + content_table(entry["scenarios"])
                )
        parts.append(
            "### bone-length RMSE (cm) and calibration of filled joints\n\n"
            + bones_and_calibration_table(performers)
        )
    if any(entry.get("futures", {}).get("all") for entry in performers.values()):
        for coordinates in ("world", "root_relative"):
            parts.append(
                f"### futures, {coordinates} (cm)\n\n" + futures_table(performers, coordinates)
            )
        parts.append("### feet of the sampled futures\n\n" + feet_table(performers))
    if any(entry.get("turns") for entry in performers.values()):
        title = "### turn test (mean future, cmd_vel yaw-rate step)"
        parts.append(f"{title}\n\n" + turn_table(performers))
    rate = result.get("settings", {}).get("input_rate_hz", 0.0)
    for name, entry in performers.items():
        if "input_rate" in entry:
            parts.append(
                f"### performer {name}: every frame at the input rate, filled-joint error (cm)"
                "\n\n" + input_rate_table(entry, rate)
            )
    return "\n\n".join(parts)
