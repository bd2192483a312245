"""Architecture of a ``MotionFlow`` (``core/model.py``): variants, presets, graph scales.

Presets live in ``config/models/<preset>.yaml`` (see ``docs/model.md`` §7).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import yaml

from graph_motion_glow_ros.core.config_files import reject_unknown_keys, resolve_config
from graph_motion_glow_ros.core.graph import NORMALISATIONS

VARIANTS = ("stmg", "smg", "mg")


def parse_graph_scales(spec: Any, num_steps: int) -> tuple[int, ...]:
    """Kernel scale ``D`` per flow step from an int (every step), a list of ints, ``"DxN"`` items.

    ``"1x10,2x4,3x2"`` and ``["1x10", "2x4", "3x2"]`` both mean D=1 for 10 steps, then 2 for 4,
    then 3 for 2.
    """
    if isinstance(spec, int):
        return (spec,) * num_steps
    items = spec.split(",") if isinstance(spec, str) else list(spec)
    scales: list[int] = []
    for item in items:
        try:
            if isinstance(item, str) and "x" in item:
                scale, count = item.strip().split("x")
                scales += [int(scale)] * int(count)
            else:
                scales.append(int(item))
        except ValueError as exc:
            raise ValueError(
                f"model config: bad graph_scales item {item!r} (use D or 'DxN')"
            ) from exc
    return tuple(scales)


@dataclass
class ModelConfig:
    """Architecture of a :class:`MotionFlow`; presets live in ``config/models/<preset>.yaml``."""

    variant: str = "stmg"
    num_joints: int = 21
    num_steps: int = 8
    lstm_hidden: int = 96
    lstm_layers: int = 2
    graph_scales: Any = 1  # D per step; normalised to a tuple of num_steps ints
    gcn_hidden: int = 4  # S-GCN width inside every coupling
    history_len: int = 10
    history_hidden: int = 8  # ST-GCN encoder width
    history_layers: int = 2
    history_features: int = 64  # encoder output (flattened ST-GCN features projected to this size)
    history_graph_scale: int = 1
    temporal_kernel: int = 9  # SMG forces 1
    mask_aware: bool = False  # the history mask is an extra input channel
    condition_on_current: bool = (
        False  # the observed part of the current frame is in the condition
    )
    graph_normalisation: str = "subset"

    def __post_init__(self) -> None:
        if self.variant not in VARIANTS:
            raise ValueError(f"unknown model variant {self.variant!r}; expected one of {VARIANTS}")
        if self.graph_normalisation not in NORMALISATIONS:
            raise ValueError(
                f"unknown graph normalisation {self.graph_normalisation!r}; "
                f"expected one of {NORMALISATIONS}"
            )
        for name in (
            "num_joints",
            "num_steps",
            "lstm_hidden",
            "lstm_layers",
            "gcn_hidden",
            "history_len",
            "history_hidden",
            "history_layers",
            "history_features",
            "temporal_kernel",
        ):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"model config: {name} must be >= 1, got {getattr(self, name)}")
        if self.variant == "smg":
            self.temporal_kernel = 1
        self.graph_scales = parse_graph_scales(self.graph_scales, self.num_steps)
        if self.variant != "mg":
            if len(self.graph_scales) != self.num_steps:
                raise ValueError(
                    f"model config: graph_scales gives {len(self.graph_scales)} scales "
                    f"for {self.num_steps} steps"
                )
            if min(self.graph_scales + (self.history_graph_scale,)) < 0:
                raise ValueError("model config: graph scales must be >= 0")

    @property
    def uses_graph(self) -> bool:
        return self.variant != "mg"

    def to_dict(self) -> dict[str, Any]:
        data = asdict(self)
        data["graph_scales"] = list(self.graph_scales)
        return data

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> "ModelConfig":
        reject_unknown_keys(cls, data, "model config")
        return cls(**data)

    @classmethod
    def from_preset(cls, name: str | Path, variant: str, **overrides: Any) -> "ModelConfig":
        """Load ``config/models/<name>.yaml`` (or a YAML path): its ``common`` keys, then
        ``variants.<variant>``, then ``overrides``."""
        path = _preset_path(name)
        with open(path, encoding="utf-8") as handle:
            data = yaml.safe_load(handle)
        if not isinstance(data, dict) or not isinstance(data.get("common", {}), dict):
            raise ValueError(f"{path}: expected a mapping with 'common' and 'variants' sections")
        per_variant = (data.get("variants") or {}).get(variant) or {}
        merged = {**(data.get("common") or {}), **per_variant, **overrides, "variant": variant}
        try:
            return cls.from_dict(merged)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{path}: {exc}") from exc


def _preset_path(name: str | Path) -> Path:
    return resolve_config("models", name, "model preset")
