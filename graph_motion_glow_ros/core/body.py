"""The performer's body: bone lengths, body-shape augmentation and the canonical-proportion map.

The training data has one skeleton; a user's performer does not. Three pieces live here:

- :func:`rescale_bones` changes the bone lengths of root-local poses (training augmentation and the
  ``--proportion-jitter`` evaluation);
- :class:`BodyEstimator` estimates the performer's bone lengths online from observed joints (robust
  running medians, starting from the canonical skeleton);
- :class:`BodyMap` maps root-local poses between the performer's proportions and the canonical ones
  (one factor per joint from the bone lengths on its path to the hips), and back.

Joint arrays are ``(..., V, 3)`` root-local metres (origin on the floor under the hips, z up).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, TypeVar

import numpy as np
import torch

from graph_motion_glow_ros.core.skeleton import Skeleton

Array = TypeVar("Array", np.ndarray, torch.Tensor)


def bone_lengths(joints: np.ndarray, skeleton: Skeleton) -> np.ndarray:
    """(..., V, 3) → (..., V): length of the bone ending at each joint (0 at the root)."""
    parents = np.maximum(np.asarray(skeleton.parents), 0)
    lengths = np.linalg.norm(joints - joints[..., parents, :], axis=-1)
    lengths[..., 0] = 0.0
    return lengths


def subtrees(skeleton: Skeleton) -> list[np.ndarray]:
    """Per joint, the joints of its subtree (itself first, then its descendants)."""
    members: list[list[int]] = [[j] for j in range(skeleton.num_joints)]
    for child, parent in reversed(list(skeleton.bones)):  # children before parents
        members[parent] += members[child]
    return [np.array(m) for m in members]


def fit_bone_lengths(
    joints: np.ndarray,
    fixed: np.ndarray,
    lengths: np.ndarray,
    bones: list[tuple[int, int]],
    trees: list[np.ndarray],
    iterations: int = 6,
    branches: bool = True,
) -> np.ndarray:
    """Move the free joints of poses so that their bones take the given lengths.

    joints (..., V, 3); fixed (V,) bool, joints that stay where they are (the observed ones);
    lengths (V,) length of the bone ending at each joint; bones (child, parent), parents first;
    trees: :func:`subtrees`. Only bones with a free end change, in three kinds:

    - a free joint whose parent and only child are fixed (an elbow, a knee) goes to the nearest
      point of the circle where both its bones have their lengths (on the line when none);
    - a free branch with no fixed joint below moves as a whole along its first bone, parents
      first: every bone direction of the branch is kept and its lengths are exact (only when
      ``branches``);
    - the other bones (free joints with several fixed neighbours) get ``iterations`` passes that
      stretch or shrink each bone along itself, moving its free ends (half each when both are).

    Returns the fitted poses (a copy); a pose with a non-finite value is returned unfitted (the
    fit would spread it to the joints around it).
    """
    out = np.array(joints, dtype=np.float64, copy=True)
    finite = np.isfinite(out).all(axis=(-2, -1))
    if not np.all(finite):
        out[finite] = fit_bone_lengths(
            out[finite], fixed, lengths, bones, trees, iterations, branches
        )
        return out
    hanging = np.array([not fixed[tree].any() for tree in trees])
    children: dict[int, list[int]] = {}
    for child, parent in bones:
        children.setdefault(parent, []).append(child)
    hinges = {
        c: (p, children[c][0])
        for c, p in bones
        if not fixed[c] and fixed[p] and len(children.get(c, ())) == 1 and fixed[children[c][0]]
    }
    constrained = [(c, p) for c, p in bones if not hanging[c] and not (fixed[c] and fixed[p])]
    between = [(c, p) for c, p in constrained if c not in hinges and p not in hinges]
    shares = [1.0 if fixed[p] else 0.0 if fixed[c] else 0.5 for c, p in between]
    for _ in range(iterations if between else 0):
        for (child, parent), child_share in zip(between, shares, strict=True):
            change = _stretch(out, child, parent, lengths[child])
            out[..., child, :] += child_share * change
            out[..., parent, :] -= (1.0 - child_share) * change
    for joint, (parent, child) in hinges.items():
        ends = out[..., joint, :], out[..., parent, :], out[..., child, :]
        out[..., joint, :] = _on_hinge_circle(*ends, lengths[joint], lengths[child])
    for child, parent in bones if branches else ():
        if hanging[child]:
            out[..., trees[child], :] += _stretch(out, child, parent, lengths[child])[..., None, :]
    return out


def _stretch(joints: np.ndarray, child: int, parent: int, length: float) -> np.ndarray:
    """(..., 3) the move of ``child`` along its bone that gives the bone ``length``."""
    bone = joints[..., child, :] - joints[..., parent, :]
    norm = np.linalg.norm(bone, axis=-1, keepdims=True)
    return bone * (length / np.maximum(norm, 1e-9) - 1.0)


def _on_hinge_circle(
    estimate: np.ndarray, parent: np.ndarray, child: np.ndarray, upper: float, lower: float
) -> np.ndarray:
    """(..., 3) the point nearest ``estimate`` at ``upper`` from ``parent`` and ``lower`` from
    ``child`` (all (..., 3)); where the two spheres do not meet, the point on the line between
    them that splits the misfit."""
    axis = child - parent
    span = np.maximum(np.linalg.norm(axis, axis=-1, keepdims=True), 1e-9)
    axis = axis / span
    along = np.clip((upper**2 - lower**2 + span**2) / (2.0 * span), -upper, upper)
    radius = np.sqrt(np.maximum(upper**2 - along**2, 0.0))
    centre = parent + along * axis
    offset = estimate - centre
    offset = offset - (offset * axis).sum(axis=-1, keepdims=True) * axis
    norm = np.linalg.norm(offset, axis=-1, keepdims=True)
    return centre + radius * offset / np.maximum(norm, 1e-9)


def path_matrix(skeleton: Skeleton) -> np.ndarray:
    """(V, V) 0/1 matrix: ``P[j, b] = 1`` when the bone ending at joint b lies on the path
    hips → j.

    The hips' own row holds the bones of the paths to the heels (their mean gives the hips height).
    """
    num = skeleton.num_joints
    paths = np.zeros((num, num))
    for joint in range(1, num):
        node = joint
        while node > 0:
            paths[joint, node] = 1.0
            node = skeleton.parents[node]
    heels = list(skeleton.heels) or [j for j in range(num) if j not in skeleton.parents]
    paths[0] = paths[heels].mean(axis=0)
    return paths


def joint_factors(
    bone_factors: np.ndarray, reference: np.ndarray, paths: np.ndarray
) -> np.ndarray:
    """Per-joint length factor: bone factors (..., V) averaged along each joint's path, weighted by
    the reference bone lengths (V,). Returns (..., V)."""
    weights = paths * reference[None, :]
    return (bone_factors @ weights.T) / np.maximum(weights.sum(axis=1), 1e-9)


def rescale_bones(joints: Array, factors: Array, skeleton: Skeleton) -> Array:
    """Scale every bone of root-local poses by its factor, keeping every bone direction.

    joints (..., V, 3); factors (..., V): factor of the bone ending at each joint (the root entry
    is ignored). The pose is rebuilt from the hips down the tree; the hips height is scaled by the
    length-weighted factor of the leg chains so that the feet stay near the floor. Works on numpy
    arrays and torch tensors alike.
    """
    out = joints.clone() if isinstance(joints, torch.Tensor) else joints.copy()
    lengths = bone_lengths(
        np.asarray(
            joints.detach().cpu() if isinstance(joints, torch.Tensor) else joints, dtype=np.float64
        ),
        skeleton,
    )
    reference = lengths.reshape(-1, skeleton.num_joints).mean(axis=0)
    heels = path_matrix(skeleton)[0] * reference
    weights = heels / max(heels.sum(), 1e-9)
    if isinstance(factors, torch.Tensor):
        hips_factor = factors @ torch.as_tensor(
            weights, dtype=factors.dtype, device=factors.device
        )
    else:
        hips_factor = factors @ weights
    out[..., 0, 2] = joints[..., 0, 2] * hips_factor
    for joint, parent in skeleton.bones:
        bone = joints[..., joint, :] - joints[..., parent, :]
        out[..., joint, :] = out[..., parent, :] + bone * factors[..., joint, None]
    return out


def random_body_factors(
    shape: tuple[int, ...],
    skeleton: Skeleton,
    scale_range: tuple[float, float],
    jitter: float,
    generator: torch.Generator,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Random bodies: a uniform scale (log-uniform in ``scale_range``) times a per-segment factor
    (uniform in 1 ± ``jitter``, the same for a left segment and its mirror image).

    Returns (scale (*shape,), bone factors (*shape, V)).
    """
    low, high = np.log(scale_range[0]), np.log(scale_range[1])
    scale = torch.exp(low + (high - low) * torch.rand(shape, generator=generator))
    segment = 1.0 + jitter * (
        2.0 * torch.rand((*shape, skeleton.num_joints), generator=generator) - 1.0
    )
    first_of_pair = torch.as_tensor(
        np.minimum(np.arange(skeleton.num_joints), skeleton.mirror_permutation)
    )
    return scale, scale[..., None] * segment[..., first_of_pair]


@dataclass(frozen=True)
class BodyReference:
    """The canonical body of a model's training data: bone lengths (V,) and hips height, metres."""

    bone_lengths: np.ndarray
    hips_height: float

    @classmethod
    def from_poses(cls, joints: np.ndarray, skeleton: Skeleton) -> "BodyReference":
        """Median bone lengths and hips height of root-local poses (N, V, 3)."""
        lengths = np.median(
            bone_lengths(joints.reshape(-1, skeleton.num_joints, 3), skeleton), axis=0
        )
        return cls(lengths, float(np.median(joints[..., skeleton.hips, 2])))

    def to_dict(self) -> dict[str, Any]:
        return {"bone_lengths": self.bone_lengths.tolist(), "hips_height": self.hips_height}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> "BodyReference":
        try:
            return cls(
                np.asarray(data["bone_lengths"], dtype=np.float64), float(data["hips_height"])
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"invalid body reference: {exc}") from exc


def _row_medians(rows: np.ndarray) -> np.ndarray:
    """Median of each row of (N, W), by partial sorting (several times faster than np.median)."""
    width = rows.shape[1]
    middle = width // 2
    if width % 2:
        return np.partition(rows, middle, axis=1)[:, middle]
    parted = np.partition(rows, (middle - 1, middle), axis=1)
    return 0.5 * (parted[:, middle - 1] + parted[:, middle])


class BodyEstimator:
    """Online estimate of the performer's bone lengths from observed joints.

    Every frame in which both ends of a bone are observed adds one length sample; a bone's estimate
    is the median of its last ``window`` samples. Once a bone has ``min_samples`` samples, a sample
    more than ``outlier_ratio`` away from the current estimate is rejected (a swapped or ghost
    marker). A bone never seen takes the factor of its mirror image if that one is calibrated, else
    the median factor of the calibrated bones (one body scale), else 1: the estimate starts from
    the canonical skeleton.
    """

    def __init__(
        self,
        reference: BodyReference,
        skeleton: Skeleton,
        window: int = 200,
        min_samples: int = 5,
        outlier_ratio: float = 0.25,
    ) -> None:
        self.reference = reference
        self.skeleton = skeleton
        self.window = max(1, int(window))
        self.min_samples = max(1, int(min_samples))
        self.outlier_ratio = float(outlier_ratio)
        self._children = np.array([c for c, _ in skeleton.bones])
        self._parents = np.array([p for _, p in skeleton.bones])
        self._mirror = skeleton.mirror_permutation
        self.reset()

    def reset(self) -> None:
        """Back to the canonical skeleton (a new performer)."""
        self._samples = np.full((self.skeleton.num_joints, self.window), np.nan)
        self._next = np.zeros(self.skeleton.num_joints, dtype=np.int64)
        self._count = np.zeros(self.skeleton.num_joints, dtype=np.int64)
        self.rejected = 0
        self.latest_rejected = 0  # samples of the latest frame rejected
        self._own = np.ones(self.skeleton.num_joints)  # each bone's own median (1 before a sample)
        self._factors = np.ones(self.skeleton.num_joints)
        self._scale: float | None = None

    @property
    def calibrated(self) -> np.ndarray:
        """(V,) bool: bones (by child joint) with at least ``min_samples`` accepted samples."""
        return self._count >= self.min_samples

    @property
    def scale(self) -> float:
        """One body scale: the median factor of the calibrated bones (1 before any); computed
        once per change of the estimate."""
        if self._scale is None:
            calibrated = self.calibrated
            self._scale = float(np.median(self._factors[calibrated])) if calibrated.any() else 1.0
        return self._scale

    def update(self, local: np.ndarray, mask: np.ndarray) -> np.ndarray:
        """Add the bones of one root-local frame (V, 3) with its mask (V,);
        returns bone factors (V,)."""
        both = mask[self._children] & mask[self._parents]
        self.latest_rejected = 0
        if both.any():
            children = self._children[both]
            lengths = np.linalg.norm(local[children] - local[self._parents[both]], axis=-1)
            ratios = lengths / np.maximum(self.reference.bone_lengths[children], 1e-6)
            current = self._own[children]
            settled = self._count[children] >= self.min_samples
            outlier = settled & (np.abs(ratios / current - 1.0) > self.outlier_ratio)
            outlier |= ~np.isfinite(ratios) | (ratios <= 0.0)
            self.latest_rejected = int(outlier.sum())
            self.rejected += self.latest_rejected
            accepted = children[~outlier]
            self._samples[accepted, self._next[accepted]] = ratios[~outlier]
            self._next[accepted] = (self._next[accepted] + 1) % self.window
            self._count[accepted] += 1
            self._update_medians(accepted)
            self._factors = self._filled(self._own)
            self._scale = None
        return self._factors

    def bone_factors(self) -> np.ndarray:
        """(V,) performer / canonical length of the bone ending at each joint (1 at the root)."""
        return self._factors

    def _update_medians(self, bones: np.ndarray) -> None:
        """Median of each given bone's samples (a full window: one vectorised median)."""
        full = bones[self._count[bones] >= self.window]
        if len(full):
            self._own[full] = _row_medians(self._samples[full])
        for bone in bones[self._count[bones] < self.window]:
            self._own[bone] = np.median(self._samples[bone, : self._count[bone]])

    def _filled(self, own: np.ndarray) -> np.ndarray:
        calibrated = self.calibrated
        factors = np.where(calibrated, own, own[self._mirror])
        fallback = float(np.median(own[calibrated])) if calibrated.any() else 1.0
        factors = np.where(calibrated | calibrated[self._mirror], factors, fallback)
        factors[0] = 1.0
        return factors

    def summary(self) -> dict[str, Any]:
        """Diagnostics: body scale, which bones are calibrated, rejected samples."""
        calibrated = self.calibrated
        return {
            "scale": self.scale,
            "calibrated_bones": [self.skeleton.joints[j] for j in self._children if calibrated[j]],
            "uncalibrated_bones": [
                self.skeleton.joints[j] for j in self._children if not calibrated[j]
            ],
            "rejected_samples": self.rejected,
        }


class BodyMap:
    """Maps root-local poses between the performer's proportions and the canonical ones.

    Each joint j has one factor ``k_j``: the performer / canonical length of its path from the hips
    (the hips' own: of the legs). ``to_canonical`` moves every joint's offset from the hips'
    reference point by ``1 / k_j`` about that point, and the point itself by the legs' factor;
    ``to_performer`` is its exact inverse. Exact for a uniformly scaled body, a first-order
    correction for other proportions, and defined for any set of observed joints. Linear velocities
    scale with the legs.
    """

    def __init__(self, reference: BodyReference, skeleton: Skeleton) -> None:
        self.reference = reference
        self._paths = path_matrix(skeleton)
        self._bones, self._trees = list(skeleton.bones), subtrees(skeleton)
        self.set_bone_factors(np.ones(skeleton.num_joints))

    def set_bone_factors(self, bone_factors: np.ndarray) -> None:
        """Bone factors (V,) from :class:`BodyEstimator`."""
        bone_factors = np.asarray(bone_factors, float)
        self.bone_lengths = bone_factors * self.reference.bone_lengths  # the performer's (V,)
        self.joint_factors = joint_factors(bone_factors, self.reference.bone_lengths, self._paths)
        self.leg_factor = float(self.joint_factors[0])
        self._canonical_hips = np.array([0.0, 0.0, self.reference.hips_height])
        self._performer_hips = self._canonical_hips * self.leg_factor

    def to_canonical(self, local: np.ndarray) -> np.ndarray:
        """(..., V, 3) performer → canonical proportions."""
        return self._canonical_hips + (local - self._performer_hips) / self.joint_factors[:, None]

    def to_performer(self, canonical: np.ndarray) -> np.ndarray:
        """(..., V, 3) canonical → performer proportions."""
        return (
            self._performer_hips + (canonical - self._canonical_hips) * self.joint_factors[:, None]
        )

    def fit_bones(
        self, local: np.ndarray, observed: np.ndarray, branches: bool = True
    ) -> np.ndarray:
        """Performer poses (..., V, 3) whose filled joints (``observed`` (V,) False) are moved so
        that every bone has the performer's estimated length (:func:`fit_bone_lengths`, free
        branches too when ``branches``); the first-order map leaves them up to a few millimetres
        off."""
        return fit_bone_lengths(
            local, observed, self.bone_lengths, self._bones, self._trees, branches=branches
        )

    def control_to_canonical(self, control: np.ndarray) -> np.ndarray:
        """(..., 3) forward, left m/s and yaw rad/s of the performer → of the canonical body."""
        return np.concatenate([control[..., :2] / self.leg_factor, control[..., 2:]], axis=-1)

    def control_to_performer(self, control: np.ndarray) -> np.ndarray:
        """Inverse of :meth:`control_to_canonical`."""
        return np.concatenate([control[..., :2] * self.leg_factor, control[..., 2:]], axis=-1)


class IdentityBodyMap:
    """The map of a model without a body reference: the performer is taken as the canonical
    body."""

    joint_factors = 1.0

    @staticmethod
    def to_canonical(local: np.ndarray) -> np.ndarray:
        return local

    @staticmethod
    def fit_bones(local: np.ndarray, observed: np.ndarray, branches: bool = True) -> np.ndarray:
        return local  # no estimated bones to fit

    to_performer = to_canonical
    control_to_canonical = control_to_performer = to_canonical


IDENTITY_BODY = IdentityBodyMap()


class PerformerBody:
    """The performer's body as a completer tracks it: the online estimate and the map it gives.

    Args:
        reference: the model's (training) body.
        skeleton: the joint tree.
        window, min_samples, outlier_ratio: :class:`BodyEstimator` settings.
    """

    def __init__(
        self,
        reference: BodyReference,
        skeleton: Skeleton,
        window: int,
        min_samples: int,
        outlier_ratio: float,
    ) -> None:
        self.reference = reference
        self.estimator = BodyEstimator(reference, skeleton, window, min_samples, outlier_ratio)
        self.map = BodyMap(reference, skeleton)
        self._num_joints = skeleton.num_joints

    @property
    def scale(self) -> float:
        return self.estimator.scale

    def reset(self) -> None:
        """Back to the canonical body (a new performer)."""
        self.estimator.reset()
        self.map.set_bone_factors(np.ones(self._num_joints))

    def update(self, observed_local: np.ndarray, mask: np.ndarray) -> BodyMap:
        """Add a frame's observed bones (root-local (V, 3), mask (V,)) and return the new map."""
        self.map.set_bone_factors(self.estimator.update(observed_local, mask))
        return self.map

    @property
    def latest_frame_agrees(self) -> bool:
        """Whether every bone of the latest updated frame agreed with the estimate (none of its
        samples rejected as a swapped or ghost marker's)."""
        return self.estimator.latest_rejected == 0

    def diagnostics(self) -> dict[str, object]:
        """Scale, calibrated and uncalibrated bones, rejected samples (for /diagnostics)."""
        summary = self.estimator.summary()
        return {
            "body_estimation": "on",
            "body_scale": summary["scale"],
            "body_calibrated_bones": len(summary["calibrated_bones"]),
            "body_uncalibrated": " ".join(summary["uncalibrated_bones"]),
            "body_rejected_samples": summary["rejected_samples"],
        }
