"""The per-frame ridge regression of the missing joints from the observed joints of the same
frame (:class:`RidgeCompletion`), on root-local frames ``(T, V, 3)`` with masks ``(T, V)`` (True =
observed): the baseline the completer must beat (docs/evaluation.md) and the completer's linear
expert. Observed joints are passed through unchanged and values at missing entries are never read
(they may be NaN). The streaming baselines that ``evaluate`` runs (hold-last, constant velocity,
this ridge inside the completer) are in :mod:`graph_motion_glow_ros.core.baseline_fillers`.
"""

from __future__ import annotations

import threading
from typing import Any, Mapping, Sequence

import numpy as np

DEFAULT_ALPHAS = (1e-6, 1e-5, 1e-4, 1e-3, 1e-2, 1e-1, 1.0, 10.0)
# Ridge strengths swept on validation streams (core.stream_setup.sweep_ridge_alphas): wide enough
# that the optimum of every joint set, random ones included, lies inside.
ALPHA_GRID = tuple(10.0**k for k in range(-9, 3))


# (observed coordinates, missing coordinates, weights (|O|, |M|), per-axis error variance (V,))
_SolvedSet = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]
CACHED_SETS = 4096  # missing sets whose weights are kept (a live stream's occlusions vary)


_CACHE_LOCK = threading.Lock()  # the node's lanes share one regression


def _bounded_insert(cache: dict, key: Any, value: Any) -> None:
    """``cache[key] = value``, dropping the oldest entries beyond ``CACHED_SETS``."""
    with _CACHE_LOCK:
        cache[key] = value
        while len(cache) > CACHED_SETS:
            del cache[next(iter(cache))]


def _coordinates(joints: np.ndarray) -> np.ndarray:
    """Indices of the x, y, z coordinates of ``joints`` in a flattened ``V * 3`` frame."""
    return (3 * joints[:, None] + np.arange(3)).ravel()


def _check(joints: np.ndarray, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    joints, mask = np.asarray(joints, dtype=np.float64), np.asarray(mask, dtype=bool)
    if joints.ndim != 3 or joints.shape[-1] != 3 or mask.shape != joints.shape[:2]:
        raise ValueError(
            f"expected joints (T, V, 3) and mask (T, V), got {joints.shape} and {mask.shape}"
        )
    return joints, mask


class RidgeCompletion:
    """Per-frame ridge regression of missing coordinates from the observed coordinates of the
    frame.

    The model is the mean, scale and correlation matrix of the training coordinates (V·3 of them):
    for observed coordinates O and missing ones M, in standardised coordinates,
    ``z_M = z_O (C_OO + α I)^-1 C_OM`` (the bias is the mean, unpenalised). Any missing set can
    therefore be solved from these statistics: the weights of each set are computed on first use
    and cached. ``alphas`` holds the ridge strength chosen for each named set; other sets use
    ``default_alpha``; ``sweep`` records how they were chosen (plain data, kept by ``to_dict``).
    """

    def __init__(
        self,
        mean: np.ndarray,
        scale: np.ndarray,
        correlation: np.ndarray,
        missing_sets: Mapping[str, Sequence[int]],
        alphas: Mapping[str, float],
        default_alpha: float,
        sweep: Mapping[str, Any] | None = None,
    ) -> None:
        self.mean = np.asarray(mean, dtype=np.float64)
        self.scale = np.asarray(scale, dtype=np.float64)
        self.correlation = np.asarray(correlation, dtype=np.float64)
        dims = self.mean.shape[0]
        if dims % 3 or self.scale.shape != (dims,) or self.correlation.shape != (dims, dims):
            raise ValueError(
                f"RidgeCompletion: inconsistent statistics: mean {self.mean.shape}, scale "
                f"{self.scale.shape}, correlation {self.correlation.shape}"
            )
        self.missing_sets = {
            name: tuple(int(j) for j in joints) for name, joints in missing_sets.items()
        }
        self.alphas = {name: float(a) for name, a in alphas.items()}
        self.default_alpha = float(default_alpha)
        self.sweep = dict(sweep) if sweep is not None else None  # how the alphas were chosen
        self._alpha_by_set = {
            frozenset(self.missing_sets[name]): a for name, a in self.alphas.items()
        }
        self._weights: dict[frozenset[int], _SolvedSet] = {}  # missing set -> its regression

    @property
    def num_joints(self) -> int:
        return self.mean.shape[0] // 3

    @staticmethod
    def _statistics(frames: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Mean, scale (std, 1 where constant) and correlation of flattened frames ``(N, D)``."""
        mean = frames.mean(axis=0)
        std = frames.std(axis=0)
        scale = np.where(std > 1e-9, std, 1.0)
        z = (frames - mean) / scale
        return mean, scale, z.T @ z / len(frames)

    @classmethod
    def fit(
        cls,
        train_joints: np.ndarray,
        missing_sets: Mapping[str, Sequence[int]],
        alpha: float | Sequence[float] = DEFAULT_ALPHAS,
        validation_every: int = 5,
        block_frames: int = 50,
    ) -> "RidgeCompletion":
        """Fit on training frames ``(N, V, 3)`` (root-local). A single ``alpha`` is used as given;
        a sequence of alphas is swept: the frames are cut into blocks of ``block_frames`` and every
        ``validation_every``-th block is held out (blocks, not single frames, so that neighbouring
        frames do not leak; interleaved, so that clips sorted by content are sampled evenly); each
        named set takes the alpha with the lowest mean filled-joint error on the held-out blocks
        and ``default_alpha`` is the one with the lowest error averaged over the sets. The final
        model
        uses the statistics of all frames."""
        train_joints = np.asarray(train_joints, dtype=np.float64)
        if train_joints.ndim != 3 or train_joints.shape[-1] != 3:
            raise ValueError(
                "RidgeCompletion.fit: expected training frames (N, V, 3), got "
                f"{train_joints.shape}"
            )
        frames = train_joints.reshape(len(train_joints), -1)
        grid = [float(a) for a in np.atleast_1d(np.asarray(alpha, dtype=np.float64))]
        if len(grid) == 1:
            return cls(
                *cls._statistics(frames),
                missing_sets,
                {name: grid[0] for name in missing_sets},
                grid[0],
            )
        held_out = (
            np.arange(len(frames)) // block_frames
        ) % validation_every == validation_every - 1
        if held_out.sum() < 1 or (~held_out).sum() < 2:
            raise ValueError(
                f"RidgeCompletion.fit: {len(frames)} frames are too few for an alpha sweep "
                f"(every {validation_every}th block of {block_frames} frames is held out)"
            )
        validation = train_joints[held_out]
        statistics = cls._statistics(frames[~held_out])
        errors = np.zeros((len(missing_sets), len(grid)))
        for col, a in enumerate(grid):
            probe = cls(*statistics, missing_sets, {}, a)
            for row, joints in enumerate(missing_sets.values()):
                mask = np.ones(validation.shape[:2], dtype=bool)
                mask[:, list(joints)] = False
                filled = probe.predict(validation, mask)
                errors[row, col] = np.linalg.norm(filled - validation, axis=-1)[~mask].mean()
        alphas = {name: grid[int(np.argmin(errors[row]))] for row, name in enumerate(missing_sets)}
        default_alpha = grid[int(np.argmin(errors.mean(axis=0)))]
        return cls(*cls._statistics(frames), missing_sets, alphas, default_alpha)

    def with_alphas(
        self,
        alphas: Mapping[str, float],
        default_alpha: float,
        missing_sets: Mapping[str, Sequence[int]] | None = None,
        sweep: Mapping[str, Any] | None = None,
    ) -> "RidgeCompletion":
        """The same statistics with other ridge strengths (per named set, and for every other
        set)."""
        sets = self.missing_sets if missing_sets is None else missing_sets
        return RidgeCompletion(
            self.mean, self.scale, self.correlation, sets, alphas, default_alpha, sweep
        )

    def _solved(self, missing: frozenset[int]) -> _SolvedSet:
        """The regression of one missing set: observed and missing coordinate indices, the weights
        between them and the per-axis error variance of each joint (:meth:`conditional`'s),
        solved on first use and cached."""
        cached = self._weights.get(missing)
        if cached is None:
            missing_joints = np.array(sorted(missing))
            miss = _coordinates(missing_joints)
            obs = _coordinates(np.setdiff1d(np.arange(self.num_joints), missing_joints))
            alpha = self._alpha_by_set.get(missing, self.default_alpha)
            c_om = self.correlation[np.ix_(obs, miss)]
            c_oo = self.correlation[np.ix_(obs, obs)] + alpha * np.eye(len(obs))
            weights = np.linalg.solve(c_oo, c_om)
            explained = np.einsum("om,om->m", c_om, weights) + alpha * (weights**2).sum(axis=0)
            own = np.diag(self.correlation)[miss]  # 1, or 0 for a constant coordinate
            variance = np.zeros(3 * self.num_joints)
            variance[miss] = np.maximum(own - explained, 0.0) * self.scale[miss] ** 2
            cached = (obs, miss, weights, variance.reshape(-1, 3).mean(axis=1))
            _bounded_insert(self._weights, missing, cached)
        return cached

    def _regress(self, observed: np.ndarray, solved: _SolvedSet) -> np.ndarray:
        """The missing coordinates ``(N, |M|)`` from the observed ones ``(N, |O|)``."""
        obs, miss, weights, _ = solved
        z_obs = (observed - self.mean[obs]) / self.scale[obs]
        return self.mean[miss] + self.scale[miss] * (z_obs @ weights)

    def conditional(self, pose: np.ndarray, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """One frame: ``pose (V, 3)`` with ``mask (V,)`` observed -> the regression's completion
        (V, 3) (observed joints passed through) and the per-axis variance (m²) of its error at
        each filled joint, 0 at the observed ones: the mean over x, y, z of the error variance on
        the training coordinates, ``diag(C_MM - C_MO W - α WᵀW)`` for the weights ``W = (C_OO +
        α I)^-1 C_OM``, in metres (the Gaussian conditional variance when α = 0)."""
        missing = frozenset(np.flatnonzero(~mask).tolist())
        if not missing:
            return pose.copy(), np.zeros(len(mask))
        solved = self._solved(missing)
        obs, miss = solved[0], solved[1]
        flat = np.asarray(pose, dtype=np.float64).reshape(-1).copy()
        flat[miss] = self._regress(flat[obs][None], solved)[0]
        return flat.reshape(-1, 3), solved[3]

    def predict(self, joints: np.ndarray, mask: np.ndarray) -> np.ndarray:
        """Complete ``joints (T, V, 3)`` where ``mask (T, V)`` is False;
        observed joints pass through."""
        joints, mask = _check(joints, mask)
        if joints.shape[1] != self.num_joints:
            raise ValueError(
                f"RidgeCompletion: fitted on {self.num_joints} joints, got {joints.shape[1]}"
            )
        out = np.where(mask[..., None], joints, 0.0).reshape(len(joints), -1)
        patterns, inverse = np.unique(mask, axis=0, return_inverse=True)
        for row, observed in enumerate(patterns):
            if observed.all():
                continue
            frames = np.nonzero(inverse.ravel() == row)[0]
            solved = self._solved(frozenset(np.nonzero(~observed)[0].tolist()))
            obs, miss = solved[0], solved[1]
            out[np.ix_(frames, miss)] = self._regress(out[np.ix_(frames, obs)], solved)
        return out.reshape(joints.shape)

    def adapted(
        self, total: np.ndarray, outer: np.ndarray, count: int, prior_frames: float
    ) -> "RidgeCompletion":
        """The regression of the posterior mean statistics of these (worth ``prior_frames``
        frames) and ``count`` more frames with coordinate sums ``total`` (D,) and outer-product
        sums ``outer`` (D, D): mean = (n0 μ + Σx) / (n0 + n), second moment alike; the same sets
        and ridge strengths."""
        n0 = float(prior_frames)
        covariance = self.correlation * np.outer(self.scale, self.scale)
        mean = (n0 * self.mean + total) / (n0 + count)
        second = (n0 * (covariance + np.outer(self.mean, self.mean)) + outer) / (n0 + count)
        covariance = second - np.outer(mean, mean)
        std = np.sqrt(np.maximum(np.diag(covariance), 0.0))
        scale = np.where(std > 1e-9, std, 1.0)
        correlation = covariance / np.outer(scale, scale)
        return RidgeCompletion(
            mean, scale, correlation, self.missing_sets, self.alphas, self.default_alpha
        )

    def to_dict(self) -> dict[str, Any]:
        """Plain data (lists and floats) for checkpoints, JSON or YAML."""
        return {
            "mean": self.mean.tolist(),
            "scale": self.scale.tolist(),
            "correlation": self.correlation.tolist(),
            "missing_sets": {name: list(joints) for name, joints in self.missing_sets.items()},
            "alphas": dict(self.alphas),
            "default_alpha": self.default_alpha,
            **({"sweep": self.sweep} if self.sweep is not None else {}),
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> "RidgeCompletion":
        try:
            return cls(
                data["mean"],
                data["scale"],
                data["correlation"],
                data["missing_sets"],
                data["alphas"],
                data["default_alpha"],
                data.get("sweep"),
            )
        except KeyError as exc:
            raise ValueError(f"RidgeCompletion.from_dict: missing key {exc}") from exc
