"""Evaluation metrics: bone lengths, footsteps, completion errors, futures, calibration.

Inputs are in the project's units (metres, REP 103: z up); every reported length is in
centimetres (``scale_to_cm`` converts, default 100 for metres) and every speed in cm/s.
Definitions and the paper's reference values: docs/evaluation.md.
"""

from __future__ import annotations

import math
from typing import Any, Sequence

import numpy as np

CM_PER_METRE = 100.0
# Footstep tolerance grid (cm/s): 0 to 400 cm/s in 0.5 cm/s steps. Fine enough to resolve the
# rise of the footstep count on walking (its maximum lies near 10-30 cm/s on the Bandai walks) and
# wide enough to pass it on running (near 200 cm/s, where the rolling ankle never stops).
DEFAULT_TOLERANCES_CM_S = np.arange(0.0, 400.0 + 0.25, 0.5)
CALIBRATION_SCALES = np.round(np.arange(0.2, 6.0001, 0.05), 2)  # the grid of calibration_scale

ArrayOrSequences = np.ndarray | Sequence[np.ndarray]


def _sequences(data: ArrayOrSequences, trailing_dims: int) -> list[np.ndarray]:
    """A list of sequences from one array (``trailing_dims`` dims), a batch of them or a list."""
    if isinstance(data, np.ndarray) and data.ndim == trailing_dims:
        return [data]
    return [np.asarray(d, dtype=np.float64) for d in data]


# ---------------------------------------------------------------------------------------------
# Bone lengths


def bone_lengths(joints: np.ndarray, bones: Sequence[tuple[int, int]]) -> np.ndarray:
    """Lengths ``(..., n_bones)`` of ``(child, parent)`` bones from joints ``(..., V, 3)``."""
    child = [c for c, _ in bones]
    parent = [p for _, p in bones]
    return np.linalg.norm(joints[..., child, :] - joints[..., parent, :], axis=-1)


def reference_bone_lengths(
    sequences: ArrayOrSequences, bones: Sequence[tuple[int, int]]
) -> np.ndarray:
    """Reference length ``(n_bones,)`` of each bone: the median over all frames of all
    sequences."""
    lengths = np.concatenate([bone_lengths(s, bones) for s in _sequences(sequences, 3)])
    return np.median(lengths, axis=0)


def bone_length_errors(
    joints: ArrayOrSequences,
    bones: Sequence[tuple[int, int]],
    reference: np.ndarray,
    scale_to_cm: float = CM_PER_METRE,
) -> dict[str, float]:
    """Bone-length RMSE against ``reference`` and mean per-bone std over time, both in cm.

    ``joints``: one sequence ``(T, V, 3)``, a batch ``(N, T, V, 3)`` or a list of sequences;
    ``reference``: ``(n_bones,)`` for all of them or ``(N, n_bones)``, one per sequence.
    ``rmse_cm = sqrt(mean over sequences, frames, bones of (l - l*)^2)``;
    ``sigma_cm`` = std over time of each bone's length, averaged over bones and sequences.
    """
    lengths = [bone_lengths(s, bones) * scale_to_cm for s in _sequences(joints, 3)]
    references_cm = np.broadcast_to(
        np.asarray(reference, dtype=np.float64) * scale_to_cm, (len(lengths), len(bones))
    )
    squared = np.concatenate(
        [((length - r) ** 2).ravel() for length, r in zip(lengths, references_cm)]
    )
    sigma = np.mean([length.std(axis=0).mean() for length in lengths])
    return {"rmse_cm": float(np.sqrt(squared.mean())), "sigma_cm": float(sigma)}


# ---------------------------------------------------------------------------------------------
# Footsteps


def horizontal_speeds(
    positions: np.ndarray, fps: float, scale_to_cm: float = CM_PER_METRE
) -> np.ndarray:
    """Horizontal speeds ``(T-1, J)`` in cm/s of world points ``(T, J, 3)`` (z up):
    ``v(t) = fps * |(x, y)(t+1) - (x, y)(t)|``."""
    step = np.diff(np.asarray(positions, dtype=np.float64)[..., :2], axis=0)
    return fps * scale_to_cm * np.linalg.norm(step, axis=-1)


def contact_run_lengths(speeds: np.ndarray, tolerance: float) -> np.ndarray:
    """Lengths (in speed samples) of the maximal runs of ``speed < tolerance`` of every column of
    ``speeds (N, J)``: one run = one footstep of one heel."""
    contact = np.asarray(speeds) < tolerance
    padded = np.zeros((contact.shape[0] + 2, contact.shape[1]), dtype=np.int8)
    padded[1:-1] = contact
    edges = np.diff(padded, axis=0)
    starts = np.nonzero(edges.T == 1)
    stops = np.nonzero(edges.T == -1)
    return stops[1] - starts[1]


def footstep_curve(
    speeds: ArrayOrSequences, tolerances: np.ndarray = DEFAULT_TOLERANCES_CM_S
) -> np.ndarray:
    """Footstep count ``(K,)`` at each tolerance: runs of ``speed < v_tol`` summed over the heels
    of a
    sequence, averaged over sequences. ``speeds``: ``(N, J)`` cm/s per sequence."""
    tolerances = np.asarray(tolerances, dtype=np.float64)
    counts = np.zeros(len(tolerances))
    sequences = _sequences(speeds, 2)
    if not sequences:
        raise ValueError("footstep_curve: no sequences")
    for s in sequences:
        contact = s[None, :, :] < tolerances[:, None, None]  # (K, N, J)
        previous = np.zeros_like(contact)
        previous[:, 1:] = contact[:, :-1]
        counts += (contact & ~previous).sum(axis=(1, 2))
    return counts / len(sequences)


def footstep_statistics(
    speeds: ArrayOrSequences, fps: float, tolerances: np.ndarray = DEFAULT_TOLERANCES_CM_S
) -> dict[str, object]:
    """The paper's footstep analysis on heel speeds (cm/s, one ``(N, J)`` array per sequence).

    ``f_est`` = the maximum of the footstep curve; ``v_tol95`` = the smallest tolerance whose count
    reaches 95 % of that maximum; step durations (s) = contact run lengths / fps at ``v_tol95``,
    pooled over heels and sequences (mean and population std).
    """
    tolerances = np.asarray(tolerances, dtype=np.float64)
    counts = footstep_curve(speeds, tolerances)
    if counts.max() <= 0:
        raise ValueError("footstep_statistics: no heel is below any tolerance of the grid")
    index95 = int(np.argmax(counts >= 0.95 * counts.max()))
    v_tol95 = float(tolerances[index95])
    durations = (
        np.concatenate([contact_run_lengths(s, v_tol95) for s in _sequences(speeds, 2)]) / fps
    )
    return {
        "f_est": float(counts.max()),
        "v_tol95": v_tol95,
        "step_duration_mean_s": float(durations.mean()),
        "step_duration_std_s": float(durations.std()),
        "curve": (tolerances, counts),
    }


# ---------------------------------------------------------------------------------------------
# Completion and futures


def filled_joint_errors(
    pred: np.ndarray,
    truth: np.ndarray,
    observed_mask: np.ndarray,
    scale_to_cm: float = CM_PER_METRE,
) -> np.ndarray:
    """Euclidean errors (cm) of the filled joints, i.e. where ``observed_mask (..., V)`` is False,
    of ``pred`` against ``truth`` (both ``(..., V, 3)``); a flat array, one value per filled
    joint."""
    missing = ~np.asarray(observed_mask, dtype=bool)
    return scale_to_cm * np.linalg.norm(
        np.asarray(pred)[missing] - np.asarray(truth)[missing], axis=-1
    )


def observed_passthrough_error(
    pred: np.ndarray,
    truth: np.ndarray,
    observed_mask: np.ndarray,
    scale_to_cm: float = CM_PER_METRE,
) -> float:
    """Largest error (cm) at observed joints: 0 when observations are passed through unchanged."""
    observed = np.asarray(observed_mask, dtype=bool)
    if not observed.any():
        return 0.0
    return float(
        scale_to_cm
        * np.linalg.norm(np.asarray(pred)[observed] - np.asarray(truth)[observed], axis=-1).max()
    )


def error_summary(errors_cm: np.ndarray) -> dict[str, float]:
    """Mean and 95th percentile of per-joint errors (NaN when there are none) and their count."""
    errors_cm = np.asarray(errors_cm, dtype=np.float64).ravel()
    if errors_cm.size == 0:
        return {"mean_cm": math.nan, "p95_cm": math.nan, "count": 0}
    return {
        "mean_cm": float(errors_cm.mean()),
        "p95_cm": float(np.percentile(errors_cm, 95)),
        "count": errors_cm.size,
    }


def min_of_k_ade_fde(
    samples: np.ndarray, truth: np.ndarray, scale_to_cm: float = CM_PER_METRE
) -> tuple[float, float]:
    """Best-of-K average and final displacement errors (cm) of future samples ``(K, H, V, 3)``
    against ``truth (H, V, 3)``: ADE_k = mean per-joint error over all H steps, FDE_k = mean
    per-joint error at the last step; each minimised over the K samples independently."""
    errors = scale_to_cm * np.linalg.norm(
        np.asarray(samples) - np.asarray(truth)[None], axis=-1
    )  # (K, H, V)
    return float(errors.mean(axis=(1, 2)).min()), float(errors[:, -1].mean(axis=1).min())


def calibration(
    pred_mean: np.ndarray, pred_std: np.ndarray, truth: np.ndarray, observed_mask: np.ndarray
) -> dict[str, float]:
    """Coverage of a per-joint isotropic uncertainty at the filled joints (``observed_mask``
    False).

    ``pred_mean``, ``truth``: ``(T, V, 3)``; ``pred_std``: ``(T, V)``, one σ per joint and axis.
    ``within_ks`` = fraction of the filled joints' axis errors with ``|error| <= k σ``; for a
    calibrated Gaussian it equals ``erf(k / sqrt 2)``: 0.683 (k = 1) and 0.954 (k = 2).
    """
    missing = ~np.asarray(observed_mask, dtype=bool)
    error = np.abs(np.asarray(pred_mean)[missing] - np.asarray(truth)[missing])  # (n, 3)
    sigma = np.asarray(pred_std)[missing][:, None]
    result: dict[str, float] = {"count": int(missing.sum())}
    for k in (1, 2):
        result[f"within_{k}sigma"] = float((error <= k * sigma).mean()) if error.size else math.nan
        result[f"nominal_{k}sigma"] = math.erf(k / math.sqrt(2.0))
    return result


def calibration_scale(
    pred_mean: np.ndarray,
    pred_std: np.ndarray,
    truth: np.ndarray,
    observed_mask: np.ndarray,
    grid: np.ndarray = CALIBRATION_SCALES,
) -> dict[str, float]:
    """The factor c of ``grid`` for which ``c * pred_std`` is best calibrated at the filled joints.

    Shapes as in :func:`calibration`. Best = the smallest largest deviation of the 1σ and 2σ
    coverage from the nominal 0.683 / 0.954, each relative to its half tolerance band (0.08 and
    0.04: the target bands 60-76 % and 90-98 %). Returns the factor and the coverages at it.
    """
    missing = ~np.asarray(observed_mask, dtype=bool)
    error = np.abs(np.asarray(pred_mean)[missing] - np.asarray(truth)[missing])
    sigma = np.asarray(pred_std)[missing][:, None]
    if not error.size:
        return {"factor": math.nan, "within_1sigma": math.nan, "within_2sigma": math.nan}
    nominal = [math.erf(k / math.sqrt(2.0)) for k in (1, 2)]
    coverage = np.array([[(error <= k * c * sigma).mean() for k in (1, 2)] for c in grid])
    deviation = np.maximum(
        np.abs(coverage[:, 0] - nominal[0]) / 0.08, np.abs(coverage[:, 1] - nominal[1]) / 0.04
    )
    best = int(np.argmin(deviation))
    return {
        "factor": float(grid[best]),
        "within_1sigma": float(coverage[best, 0]),
        "within_2sigma": float(coverage[best, 1]),
    }


def group_calibration_scale(
    pred_mean: np.ndarray,
    pred_std: np.ndarray,
    truth: np.ndarray,
    observed_mask: np.ndarray,
    groups: np.ndarray,
) -> dict[str, Any]:
    """The median over performance groups of each group's :func:`calibration_scale` factor.

    Shapes as in :func:`calibration`, ``groups`` (T,) the group of every frame. Pooled over all
    frames, a few groups with many takes and heavy tails (e.g. one arm gesture) decide the factor;
    the median calibrates the typical performance. Returns the factor, the per-group factors and
    the pooled coverage at the factor.
    """
    groups = np.asarray(groups)
    arrays = (pred_mean, pred_std, truth, observed_mask)
    per_group = {
        str(g): calibration_scale(*(np.asarray(a)[groups == g] for a in arrays))["factor"]
        for g in np.unique(groups)
    }
    factors = [f for f in per_group.values() if np.isfinite(f)]
    factor = float(np.median(factors)) if factors else math.nan
    pooled = calibration(pred_mean, np.asarray(pred_std) * factor, truth, observed_mask)
    return {
        "factor": factor,
        "group_factors": per_group,
        "within_1sigma": pooled["within_1sigma"],
        "within_2sigma": pooled["within_2sigma"],
    }


def _filled_error_sums(
    completed: Sequence[np.ndarray],
    worlds: Sequence[np.ndarray],
    masks: Sequence[np.ndarray],
    warmup: int,
) -> tuple[np.ndarray, np.ndarray]:
    """Per clip and joint, the summed filled error (cm) after ``warmup`` and the count of filled
    frames: two (clips, V) arrays."""
    keep = slice(warmup, None)
    totals, counts = [], []
    for poses, world, mask in zip(completed, worlds, masks):
        missing = ~np.asarray(mask[keep], dtype=bool)
        errors = CM_PER_METRE * np.linalg.norm(poses[keep] - world[keep], axis=-1)
        totals.append((errors * missing).sum(axis=0))
        counts.append(missing.sum(axis=0))
    return np.array(totals), np.array(counts)


def filled_error_by_joint(
    completed: Sequence[np.ndarray],
    worlds: Sequence[np.ndarray],
    masks: Sequence[np.ndarray],
    warmup: int = 10,
) -> dict[str, float]:
    """Mean filled error (cm) of each joint that was ever filled after ``warmup``, keyed by its
    model index (where the error of a joint set comes from); per clip: ``completed`` and
    ``worlds`` (T, V, 3), ``masks`` (T, V)."""
    totals, counts = _filled_error_sums(completed, worlds, masks, warmup)
    total, count = totals.sum(axis=0), counts.sum(axis=0)
    return {str(j): float(total[j] / count[j]) for j in np.flatnonzero(count > 0)}


def filled_error_by_content(
    completed: Sequence[np.ndarray],
    worlds: Sequence[np.ndarray],
    masks: Sequence[np.ndarray],
    contents: Sequence[str],
    warmup: int = 10,
) -> dict[str, dict[str, float]]:
    """Mean filled error (cm), count of filled joint-frames and clips per content of the clips
    (``contents``, one per clip, e.g. ``walk``; the arrays as in :func:`filled_error_by_joint`):
    which motions the error comes from."""
    totals, counts = _filled_error_sums(completed, worlds, masks, warmup)
    result: dict[str, dict[str, float]] = {}
    for content in sorted(set(contents)):
        rows = [i for i, c in enumerate(contents) if c == content]
        count = int(counts[rows].sum())
        if count:
            mean = float(totals[rows].sum() / count)
            result[content] = {"filled_error_cm_mean": mean, "filled_joints": count,
                               "clips": len(rows)}  # fmt: skip
    return result
