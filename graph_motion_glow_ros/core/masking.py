"""Occlusion masks: which joints are observed in which frame (True = observed).

One definition serves training augmentation, evaluation and the replay tool.

Joint sets, resolved against a :class:`Skeleton`:

- every key of ``skeleton.missing_sets`` (bandai21: ``RA``, ``LL``, ``LA``, ``RL``, ``arms``,
  ``legs``);
- unions written with ``+``, e.g. ``RA+LL``;
- ``R<k>M``, e.g. ``R4M``: k distinct joints drawn uniformly from all joints, drawn anew for every
  occlusion *event* (once for the whole clip with pattern ``always``, once per burst otherwise);
- ``all`` (every joint: total loss) and ``none`` (no joint).

Temporal patterns, each a list of occlusion events (frame intervals). Durations in seconds are
rounded to whole frames (at least one frame):

- ``always``: one event covering the clip;
- ``bursts``: ``duration_s`` occluded in every ``period_s``; the phase (offset of the first burst
  within a period) is uniformly random unless ``phase_s`` is given;
- ``long``: one event of ``duration_s`` starting at ``start_s``, or when ``start_s`` is None at a
  uniformly random frame that leaves at least ``earliest_start_s`` of observation before it and
  lets the gap end inside the clip where the clip is long enough (otherwise it is cut at the clip's
  end);
- ``random_bursts``: observed gaps and occlusions alternate, starting with a gap; their lengths are
  uniform in ``[min_gap_s, max_gap_s]`` and ``[min_duration_s, max_duration_s]``.

Scenario names combine both: ``"<joint set>/<pattern>"``; a joint set alone means ``always``;
``"none"`` is the complete clip; ``"total_loss:<seconds>"`` is ``all/long`` with that duration.
"""

from __future__ import annotations

import re
from dataclasses import asdict, dataclass, field
from typing import Any, Mapping, Sequence

import numpy as np
import torch

from .config_files import reject_unknown_keys
from .skeleton import Skeleton

PATTERN_DEFAULTS: dict[str, dict[str, float | None]] = {
    "always": {},
    "bursts": {"period_s": 1.0, "duration_s": 0.5, "phase_s": None},
    "long": {"duration_s": 3.0, "start_s": None, "earliest_start_s": 0.5},
    "random_bursts": {
        "min_duration_s": 0.2,
        "max_duration_s": 1.5,
        "min_gap_s": 0.2,
        "max_gap_s": 2.0,
    },
}
PATTERNS = tuple(PATTERN_DEFAULTS)

SCENARIOS = (
    "none",
    "RA",
    "LL",
    "RA+LL",
    "R4M",
    "RA/bursts",
    "LL/bursts",
    "RA+LL/bursts",
    "R4M/bursts",
    "RA/long",
    "LL/long",
    "arms/long",
    "legs/long",
    "R4M/random_bursts",
    "total_loss:5",
)

_RANDOM_JOINTS = re.compile(r"R(\d+)M")
_TOTAL_LOSS = re.compile(r"total_loss:(\d+(?:\.\d*)?)")


def joint_set_indices(
    joint_set: str, skeleton: Skeleton, rng: np.random.Generator | None = None
) -> np.ndarray:
    """Sorted joint indices named by ``joint_set`` (``R<k>M`` draws k joints from ``rng``)."""
    chosen: set[int] = set()
    for part in joint_set.split("+"):
        random_joints = _RANDOM_JOINTS.fullmatch(part)
        if part == "all":
            chosen.update(range(skeleton.num_joints))
        elif part == "none":
            continue
        elif part in skeleton.missing_sets:
            chosen.update(skeleton.missing_sets[part])
        elif random_joints is not None:
            count = int(random_joints.group(1))
            if rng is None:
                raise ValueError(
                    f"joint set {joint_set!r} draws random joints: pass a numpy Generator"
                )
            if not 0 < count <= skeleton.num_joints:
                raise ValueError(
                    f"joint set {joint_set!r}: need 1..{skeleton.num_joints} random joints"
                )
            chosen.update(
                int(j) for j in rng.choice(skeleton.num_joints, size=count, replace=False)
            )
        else:
            raise ValueError(
                f"unknown joint set {part!r} in {joint_set!r}: skeleton {skeleton.name!r} defines "
                f"{sorted(skeleton.missing_sets)}; also 'all', 'none', 'R<k>M' and unions with '+'"
            )
    return np.array(sorted(chosen), dtype=np.int64)


def _frames(seconds: float, fps: float) -> int:
    """A duration in whole frames, at least one."""
    return max(1, int(round(seconds * fps)))


def _pattern_params(pattern: str, params: Mapping[str, Any]) -> dict[str, Any]:
    if pattern not in PATTERN_DEFAULTS:
        raise ValueError(f"unknown occlusion pattern {pattern!r}: expected one of {PATTERNS}")
    defaults = PATTERN_DEFAULTS[pattern]
    unknown = sorted(set(params) - set(defaults))
    if unknown:
        raise ValueError(
            f"pattern {pattern!r} takes {sorted(defaults)}, got unknown parameters {unknown}"
        )
    return {**defaults, **params}


def occlusion_events(
    pattern: str, num_frames: int, fps: float, rng: np.random.Generator, **params: Any
) -> list[tuple[int, int]]:
    """Occluded frame intervals ``[start, stop)`` of a temporal pattern,
    inside ``[0, num_frames)``."""
    p = _pattern_params(pattern, params)
    events: list[tuple[int, int]] = []
    if pattern == "always":
        events.append((0, num_frames))
    elif pattern == "bursts":
        period, duration = _frames(p["period_s"], fps), _frames(p["duration_s"], fps)
        if duration > period:
            raise ValueError(
                f"bursts: duration_s {p['duration_s']} is longer than period_s {p['period_s']}"
            )
        phase = (
            int(rng.integers(period))
            if p["phase_s"] is None
            else int(round(p["phase_s"] * fps)) % period
        )
        for start in range(phase - period, num_frames, period):
            events.append((max(start, 0), min(start + duration, num_frames)))
    elif pattern == "long":
        duration = _frames(p["duration_s"], fps)
        if p["start_s"] is None:
            earliest = int(round(p["earliest_start_s"] * fps))
            start = int(rng.integers(earliest, max(earliest, num_frames - duration) + 1))
        else:
            start = int(round(p["start_s"] * fps))
        events.append((start, min(start + duration, num_frames)))
    else:  # random_bursts
        durations = (_frames(p["min_duration_s"], fps), _frames(p["max_duration_s"], fps))
        gaps = (_frames(p["min_gap_s"], fps), _frames(p["max_gap_s"], fps))
        if durations[0] > durations[1] or gaps[0] > gaps[1]:
            raise ValueError(f"random_bursts: a minimum exceeds its maximum in {p}")
        start = int(rng.integers(gaps[0], gaps[1] + 1))
        while start < num_frames:
            stop = start + int(rng.integers(durations[0], durations[1] + 1))
            events.append((start, min(stop, num_frames)))
            start = stop + int(rng.integers(gaps[0], gaps[1] + 1))
    return [(a, b) for a, b in events if a < b]


def occlusion_mask(
    joint_set: str,
    pattern: str,
    num_frames: int,
    fps: float,
    skeleton: Skeleton,
    rng: np.random.Generator,
    **params: Any,
) -> np.ndarray:
    """Observation mask ``(T, V)`` bool, True = observed, for a joint set occluded in a pattern."""
    mask = np.ones((num_frames, skeleton.num_joints), dtype=bool)
    if joint_set == "none":
        return mask
    for start, stop in occlusion_events(pattern, num_frames, fps, rng, **params):
        mask[start:stop, joint_set_indices(joint_set, skeleton, rng)] = False
    return mask


@dataclass(frozen=True)
class Scenario:
    """A parsed scenario name: which joints, which temporal pattern, fixed pattern parameters."""

    joint_set: str
    pattern: str
    params: dict[str, float] = field(default_factory=dict)


def parse_scenario(name: str) -> Scenario:
    """Parse ``'RA'``, ``'RA/bursts'``, ``'none'`` or ``'total_loss:5'`` (see the module
    docstring)."""
    total_loss = _TOTAL_LOSS.fullmatch(name)
    if total_loss is not None:
        return Scenario("all", "long", {"duration_s": float(total_loss.group(1))})
    joint_set, _, pattern = name.partition("/")
    pattern = pattern or "always"
    if not joint_set or pattern not in PATTERN_DEFAULTS:
        raise ValueError(
            f"invalid scenario {name!r}: expected '<joint set>[/<pattern>]' with a pattern in "
            f"{PATTERNS}, 'none' or 'total_loss:<seconds>'"
        )
    return Scenario(joint_set, pattern)


def scenario_mask(
    name: str,
    num_frames: int,
    fps: float,
    skeleton: Skeleton,
    rng: np.random.Generator,
    **params: Any,
) -> np.ndarray:
    """Observation mask ``(T, V)`` of a named scenario; ``params`` set the pattern's other
    parameters."""
    scenario = parse_scenario(name)
    fixed = sorted(set(params) & set(scenario.params))
    if fixed:
        raise ValueError(f"scenario {name!r} fixes {fixed} in its name")
    return occlusion_mask(
        scenario.joint_set,
        scenario.pattern,
        num_frames,
        fps,
        skeleton,
        rng,
        **scenario.params,
        **params,
    )


@dataclass(frozen=True)
class MaskConfig:
    """Per-sample mixture of occlusions for mask-aware training.

    Each sample draws *what* is occluded (one of ``p_complete``, ``p_limb``, ``p_random_joints``,
    ``p_all_joints``; these sum to 1) and *when* (one of ``p_always``, ``p_bursts``,
    ``p_random_bursts``, ``p_long``; these sum to 1). Ranges are ``(low, high)``, drawn uniformly
    per sample; durations are seconds at ``fps``. The joint set of a sample stays fixed over its
    frames.

    - limb: one of ``limb_sets`` (joint-set names, see :func:`joint_set_indices`), uniformly;
    - random joints: k distinct joints, k uniform in ``1..max_random_joints``;
    - bursts: ``duty`` × ``period`` occluded in every period, random phase;
    - random bursts: on/off switching with a per-frame switch probability 1 / mean run length,
      the mean run length drawn from ``random_burst_mean_s`` (geometric run lengths);
    - long: one gap of ``long_duration_s`` at a uniformly random position inside the window.
    """

    p_complete: float = 0.2
    p_limb: float = 0.4
    p_random_joints: float = 0.3
    p_all_joints: float = 0.1
    limb_sets: tuple[str, ...] = ("RA", "LA", "LL", "RL", "RA+LL", "arms", "legs")
    max_random_joints: int = 6
    p_always: float = 0.3
    p_bursts: float = 0.3
    p_random_bursts: float = 0.2
    p_long: float = 0.2
    burst_period_s: tuple[float, float] = (0.4, 2.0)
    burst_duty: tuple[float, float] = (0.2, 0.8)
    random_burst_mean_s: tuple[float, float] = (0.1, 1.0)
    long_duration_s: tuple[float, float] = (0.5, 3.0)
    fps: float = 20.0

    def __post_init__(self) -> None:
        for group in (self.what_probabilities, self.when_probabilities):
            if any(p < 0 for p in group) or abs(sum(group) - 1.0) > 1e-6:
                raise ValueError(
                    f"MaskConfig: probabilities {group} must be non-negative and sum to 1"
                )
        for name in ("burst_period_s", "burst_duty", "random_burst_mean_s", "long_duration_s"):
            low, high = getattr(self, name)
            if not 0 < low <= high:
                raise ValueError(
                    f"MaskConfig: {name} must satisfy 0 < low <= high, got {(low, high)}"
                )
        if self.burst_duty[1] > 1:
            raise ValueError(f"MaskConfig: burst_duty must not exceed 1, got {self.burst_duty}")
        if not self.limb_sets or self.max_random_joints < 1 or self.fps <= 0:
            raise ValueError(
                "MaskConfig: need at least one limb set, max_random_joints >= 1 and fps > 0"
            )

    @property
    def what_probabilities(self) -> tuple[float, float, float, float]:
        return (self.p_complete, self.p_limb, self.p_random_joints, self.p_all_joints)

    @property
    def when_probabilities(self) -> tuple[float, float, float, float]:
        return (self.p_always, self.p_bursts, self.p_random_bursts, self.p_long)

    def to_dict(self) -> dict[str, Any]:
        return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> "MaskConfig":
        reject_unknown_keys(cls, data, "MaskConfig")
        return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in data.items()})


def _uniform(low: float, high: float, size: int, generator: torch.Generator) -> torch.Tensor:
    return low + (high - low) * torch.rand(size, generator=generator, device=generator.device)


def _uniform_int(
    low: torch.Tensor | int, high: torch.Tensor | int, size: int, generator: torch.Generator
) -> torch.Tensor:
    """Integers uniform in ``[low, high]`` (inclusive, elementwise)."""
    u = torch.rand(size, generator=generator, device=generator.device)
    return (low + torch.floor(u * (high - low + 1))).long()


def _categories(
    probabilities: Sequence[float], batch: int, generator: torch.Generator
) -> torch.Tensor:
    """``(B,)`` long: one category index per sample, drawn with ``probabilities``."""
    return torch.multinomial(
        torch.tensor(probabilities, device=generator.device),
        batch,
        replacement=True,
        generator=generator,
    )


def _occluded_joints(
    batch: int, skeleton: Skeleton, generator: torch.Generator, config: MaskConfig
) -> torch.Tensor:
    """``(B, V)`` bool, True = this sample's occluded joints."""
    device, num_joints = generator.device, skeleton.num_joints
    what = _categories(config.what_probabilities, batch, generator)
    limb_table = torch.zeros(len(config.limb_sets), num_joints, dtype=torch.bool, device=device)
    for row, name in enumerate(config.limb_sets):
        limb_table[row, torch.from_numpy(joint_set_indices(name, skeleton)).to(device)] = True
    limbs = limb_table[_uniform_int(0, len(config.limb_sets) - 1, batch, generator)]
    if config.max_random_joints > num_joints:
        raise ValueError(
            f"MaskConfig: max_random_joints {config.max_random_joints} exceeds {num_joints} joints"
        )
    count = _uniform_int(1, config.max_random_joints, batch, generator)
    rank = (
        torch.rand(batch, num_joints, generator=generator, device=device)
        .argsort(dim=1)
        .argsort(dim=1)
    )
    random_joints = rank < count[:, None]
    kind = what[:, None]
    return ((kind == 1) & limbs) | ((kind == 2) & random_joints) | (kind == 3)


def _occluded_frames(
    batch: int, num_frames: int, generator: torch.Generator, config: MaskConfig
) -> torch.Tensor:
    """``(B, T)`` bool, True = this sample's occluded frames."""
    device, fps = generator.device, config.fps
    when = _categories(config.when_probabilities, batch, generator)[:, None]
    t = torch.arange(num_frames, device=device)[None, :]

    period = torch.clamp(
        torch.round(_uniform(*config.burst_period_s, batch, generator) * fps), min=1
    ).long()
    duration = torch.clamp(
        torch.round(_uniform(*config.burst_duty, batch, generator) * period), min=1
    ).long()
    phase = _uniform_int(0, period - 1, batch, generator)
    bursts = torch.remainder(t - phase[:, None], period[:, None]) < duration[:, None]

    mean_run = torch.clamp(_uniform(*config.random_burst_mean_s, batch, generator) * fps, min=1.0)
    switches = (
        torch.rand(batch, num_frames, generator=generator, device=device) < 1.0 / mean_run[:, None]
    )
    initial = torch.rand(batch, 1, generator=generator, device=device) < 0.5
    random_bursts = initial ^ (torch.cumsum(switches.long(), dim=1) % 2 == 1)

    gap = torch.clamp(
        torch.round(_uniform(*config.long_duration_s, batch, generator) * fps), 1, num_frames
    ).long()
    start = _uniform_int(0, num_frames - gap, batch, generator)
    long_gap = (t >= start[:, None]) & (t < (start + gap)[:, None])

    return (
        (when == 0)
        | ((when == 1) & bursts)
        | ((when == 2) & random_bursts)
        | ((when == 3) & long_gap)
    )


def random_training_mask(
    batch: int, num_frames: int, skeleton: Skeleton, generator: torch.Generator, config: MaskConfig
) -> torch.Tensor:
    """Random observation masks ``(B, T, V)`` bool (True = observed) on ``generator``'s device."""
    occluded_joints = _occluded_joints(batch, skeleton, generator, config)
    occluded_frames = _occluded_frames(batch, num_frames, generator, config)
    return ~(occluded_frames[:, :, None] & occluded_joints[:, None, :])
