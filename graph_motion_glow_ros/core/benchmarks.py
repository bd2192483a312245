"""Model benchmarks, ROS-free: per-frame sampling cost (fast vs eager), training throughput.

``bench --only sampling`` and ``bench --only training`` print these rows (docs/model.md, speed).
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable, Sequence
from functools import partial
from pathlib import Path
from typing import Any

import torch

from graph_motion_glow_ros.core.masking import MaskConfig, random_training_mask
from graph_motion_glow_ros.core.model import FlowState, ModelConfig, MotionFlow
from graph_motion_glow_ros.core.skeleton import Skeleton

WARMUP_FRAMES = 5
Row = dict[str, Any]


def _training_step(
    model: MotionFlow,
    optimiser: torch.optim.Optimizer,
    poses: torch.Tensor,
    controls: torch.Tensor,
    mask: torch.Tensor,
) -> None:
    """One optimiser step on the negative log-likelihood of a batch."""
    logp, _ = model.log_prob(poses, controls, mask)
    optimiser.zero_grad(set_to_none=True)
    (-logp.mean()).backward()
    optimiser.step()


def median_ms(run_once: Callable[[], None], repeats: int, warmup: int = WARMUP_FRAMES) -> float:
    """Median wall time of ``run_once`` in milliseconds over ``repeats`` calls after ``warmup``
    calls."""
    for _ in range(warmup):
        run_once()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        run_once()
        times.append(time.perf_counter() - start)
    return 1e3 * statistics.median(times)


def frame_sampler(model: MotionFlow, batch: int, fast: bool, seed: int = 0) -> Callable[[], None]:
    """A closure that samples one frame per call and carries history and state,
    like ``generate``."""
    config = model.config
    generator = torch.Generator().manual_seed(seed)
    history = torch.randn((batch, config.history_len, config.num_joints, 3), generator=generator)
    controls = torch.randn((batch, config.history_len + 1, 3), generator=generator)
    mask = torch.ones(history.shape[:3], dtype=torch.bool)
    carry: dict[str, Any] = {"history": history, "state": model.initial_state(batch)}

    def run_once() -> None:
        state: FlowState = carry["state"]
        pose, carry["state"] = model.sample_step(
            carry["history"], mask, controls, state, generator=generator, fast=fast
        )
        carry["history"] = torch.cat([carry["history"][:, 1:], pose[:, None]], dim=1)

    if fast:
        return run_once

    def run_eager() -> None:
        with torch.no_grad():
            run_once()

    return run_eager


def sampling_rows(
    skeleton_name: str,
    presets: Sequence[str],
    variants: Sequence[str],
    batches: Sequence[int],
    repeats: int,
) -> list[Row]:
    """Per-frame sampling cost (ms) of the fast plan and the eager path for every preset x variant
    x batch."""
    skeleton = Skeleton.load(skeleton_name)
    rows: list[Row] = []
    for preset in presets:
        for variant in variants:
            torch.manual_seed(0)
            config = ModelConfig.from_preset(preset, variant, num_joints=skeleton.num_joints)
            model = MotionFlow(config, skeleton.parents, skeleton.centre).eval()
            for batch in batches:
                rows.append(
                    {
                        "variant": variant,
                        "preset": Path(preset).stem,
                        "batch": batch,
                        "ms_per_frame": median_ms(frame_sampler(model, batch, fast=True), repeats),
                        "eager_ms_per_frame": median_ms(
                            frame_sampler(model, batch, fast=False), repeats
                        ),
                        "params": model.num_parameters(),
                    }
                )
                row = rows[-1]
                row["speedup"] = row["eager_ms_per_frame"] / row["ms_per_frame"]
    return rows


def training_rows(
    skeleton_name: str,
    presets: Sequence[str],
    variants: Sequence[str],
    batch: int,
    window: int,
    repeats: int,
) -> list[Row]:
    """Training throughput: median optimisation-step time (forward, backward, Adam) on random
    standardised windows of ``batch`` x ``window`` frames with mask-aware random occlusion, as
    frames predicted per second.
    """
    skeleton = Skeleton.load(skeleton_name)
    rows: list[Row] = []
    for preset in presets:
        for variant in variants:
            torch.manual_seed(0)
            config = ModelConfig.from_preset(
                preset, variant, num_joints=skeleton.num_joints, mask_aware=True
            )
            model = MotionFlow(config, skeleton.parents, skeleton.centre).train()
            optimiser = torch.optim.Adam(model.parameters(), lr=1e-4)
            generator = torch.Generator().manual_seed(0)
            poses = torch.randn((batch, window, skeleton.num_joints, 3), generator=generator)
            controls = torch.randn((batch, window, 3), generator=generator)
            mask = random_training_mask(batch, window, skeleton, generator, MaskConfig())

            step = partial(_training_step, model, optimiser, poses, controls, mask)
            seconds = median_ms(step, repeats, warmup=1) / 1e3
            frames = batch * (window - config.history_len)
            rows.append(
                {
                    "variant": variant,
                    "preset": Path(preset).stem,
                    "batch": batch,
                    "window": window,
                    "step_s": seconds,
                    "frames_per_s": frames / seconds,
                    "params": model.num_parameters(),
                }
            )
    return rows


def format_table(rows: Sequence[Row], columns: Sequence[str]) -> str:
    """Rows as a fixed-width text table (floats with 3 decimals)."""
    cells = [
        [f"{row[c]:.3f}" if isinstance(row[c], float) else str(row[c]) for c in columns]
        for row in rows
    ]
    widths = [max(len(c), *(len(r[i]) for r in cells)) for i, c in enumerate(columns)]
    lines = ["  ".join(c.rjust(w) for c, w in zip(columns, widths))]
    lines += ["  ".join(v.rjust(w) for v, w in zip(r, widths)) for r in cells]
    return "\n".join(lines)
