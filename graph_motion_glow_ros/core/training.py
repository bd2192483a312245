"""Offline maximum-likelihood training of STMG / SMG / MG: the Trainer, and the comparison of
training runs.

Single process or distributed (``torchrun``, DistributedDataParallel, gloo on CPU
and nccl on CUDA). Every batch is a deterministic function of ``(seed, step)``,
so a resumed run continues exactly where the killed one stopped, and a
distributed run sees the same global batches as a single-process run.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import asdict
from pathlib import Path
from typing import Any

import torch

from graph_motion_glow_ros.core import distributed
from graph_motion_glow_ros.core.checkpoint import make_payload, read_payload, save_atomic
from graph_motion_glow_ros.core.dataset import Standardiser
from graph_motion_glow_ros.core.model import ModelConfig, MotionFlow
from graph_motion_glow_ros.core.optimisation import (
    NegativeLogLikelihood,
    learning_rate,
    make_optimiser,
    optimisation_step,
    set_learning_rate,
)
from graph_motion_glow_ros.core.resume import check_resumable, warm_start
from graph_motion_glow_ros.core.train_config import TrainConfig
from graph_motion_glow_ros.core.training_data import TrainingData

LOG = logging.getLogger("graph_motion_glow_ros.train")


class Trainer:
    """Owns the data, the model, the optimiser and the checkpoint folder of one training run.

    ``resume``: continue from OUT/latest.pt if it exists; ``init_from``: warm start from the
    weights of that checkpoint that fit; ``model_overrides``: model-config keys over the preset.
    """

    def __init__(
        self,
        data_path: str | Path,
        out_dir: str | Path,
        variant: str,
        preset: str,
        config: TrainConfig,
        seed: int = 0,
        device: str = "auto",
        resume: bool = False,
        model_overrides: dict[str, Any] | None = None,
        init_from: str | Path | None = None,
    ) -> None:
        self.config, self.seed, self.preset = config, seed, preset
        self.out_dir = Path(out_dir)
        self.rank, self.world_size = distributed.distributed_rank()
        self.device = distributed.rank_device(device, self.rank)
        self.data = TrainingData(data_path, config, seed, self.device)
        distributed.check_batch_size(config.batch_size, self.world_size)
        self.step, self.best_val = 0, math.inf
        self.history: list[dict[str, float]] = []
        model_config = self._model_config(variant, preset, model_overrides or {})
        payload = self._resume_payload(variant, preset) if resume else None
        if payload is not None:
            model_config = ModelConfig.from_dict(payload["model_config"])
        if config.observed_joint_weight != 1.0 and not model_config.uses_graph:
            raise ValueError("observed_joint_weight < 1 needs a graph variant (stmg or smg)")
        self.flow = self._seeded_flow(model_config)
        self.optimiser = make_optimiser(self.flow, config)
        if payload is not None:
            self._restore(payload)
        else:
            if init_from is not None:
                warm_start(self.flow, Path(init_from), self.data.standardiser)
            self._initialise_actnorm()  # the ActNorms not taken from init_from
        # DDP broadcasts rank 0's parameters (ActNorm already initialised) to every rank.
        self.objective = distributed.wrap(
            NegativeLogLikelihood(self.flow, config.observed_joint_weight),
            self.device,
            self.world_size,
        )

    @property
    def is_main(self) -> bool:
        return self.rank == 0

    @property
    def frames_per_window(self) -> int:
        return self.config.window_frames - self.flow.config.history_len

    def _model_config(self, variant: str, preset: str, overrides: dict[str, Any]) -> ModelConfig:
        """The preset's model config with ``overrides`` and the training config's mask flags."""
        return ModelConfig.from_preset(
            preset,
            variant,
            num_joints=self.data.skeleton.num_joints,
            **{
                **overrides,
                "mask_aware": self.config.mask_aware,
                "condition_on_current": self.config.condition_on_current,
            },
        )

    def _resume_payload(self, variant: str, preset: str) -> dict[str, Any] | None:
        """The checked payload of OUT/latest.pt (its standardiser taken over), None if absent."""
        checkpoint = self.out_dir / "latest.pt"
        if not checkpoint.is_file():
            return None
        payload = read_payload(checkpoint)
        check_resumable(payload, checkpoint, variant, preset, self.data.sha256, self.data.path)
        self.data.standardiser = Standardiser.from_dict(payload["standardiser"])
        return payload

    def _seeded_flow(self, model_config: ModelConfig) -> MotionFlow:
        """A fresh flow on the device whose initial weights are a function of the seed alone."""
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(self.seed)
            skeleton = self.data.skeleton
            return MotionFlow(model_config, skeleton.parents, skeleton.centre).to(self.device)

    def _restore(self, payload: dict[str, Any]) -> None:
        """Weights, optimiser state, step and history of a resumed run."""
        self.flow.load_state_dict(payload["model_state"])
        self.optimiser.load_state_dict(payload["optimiser"])
        self.step = int(payload["step"])
        self.best_val = float(payload.get("best_val_nll", math.inf))
        self.history = list(payload.get("history", []))
        LOG.info("resumed %s at step %d", self.out_dir / "latest.pt", self.step)

    def _initialise_actnorm(self) -> None:
        """Data-dependent ActNorm initialisation from the whole first global batch, once,
        before any DDP wrapping."""
        batch = self.data.batch(0)
        self.flow.train()
        with torch.no_grad():
            batch.log_prob(self.flow)

    def validate(self) -> float:
        """Mean validation NLL in nats per frame over a fixed, seeded set of windows and masks
        (weighted as the training objective when ``observed_joint_weight`` < 1)."""
        self.flow.eval()
        total, frames = 0.0, 0
        with torch.no_grad():
            for batch in self.data.validation_batches():
                logp = batch.log_prob(self.flow, self.config.observed_joint_weight)
                total -= float(logp.sum())
                frames += logp.numel()
        self.flow.train()
        return total / max(1, frames)

    def save(self, name: str = "latest.pt") -> Path:
        """Write the model and the whole trainer state to OUT/``name`` atomically; the path."""
        extra = {
            "step": self.step,
            "optimiser": self.optimiser.state_dict(),
            "best_val_nll": self.best_val,
            "history": self.history,
            "train_config": asdict(self.config),
            "seed": self.seed,
            "data_path": str(self.data.path),
            "body_reference": self.data.body_reference.to_dict(),
        }
        payload = make_payload(
            self.flow,
            self.data.skeleton,
            self.data.standardiser,
            preset=self.preset,
            data_hash=self.data.sha256,
            fps=self.data.fps,
            extra=extra,
        )
        path = self.out_dir / name
        save_atomic(payload, path)
        return path

    def train(
        self, max_steps: int | None = None, max_minutes: float | None = None, progress: bool = True
    ) -> dict:
        """Optimise until ``max_steps`` or ``max_minutes``; returns a summary dict."""
        from tqdm import tqdm

        start, start_step = time.monotonic(), self.step
        bar = tqdm(
            total=max_steps,
            initial=self.step,
            disable=not (progress and self.is_main),
            unit="step",
        )
        loss_value = float("nan")
        self.flow.train()
        while max_steps is None or self.step < max_steps:
            if max_minutes is not None and time.monotonic() - start > 60.0 * max_minutes:
                break
            loss_value, lr = self._step(max_steps)
            elapsed = time.monotonic() - start
            bar.update(1)
            bar.set_postfix(
                nll=f"{loss_value:.2f}",
                bpd=f"{self._bits_per_dim(loss_value):.3f}",
                fps=f"{self._frames_since(start_step) / max(elapsed, 1e-9):.0f}",
                lr=f"{lr:.1e}",
            )
            if self.step % self.config.validate_every == 0:
                self._record_validation(loss_value, elapsed)
            if self.is_main and self.step % self.config.checkpoint_every == 0:
                self.save()
            every = self.config.snapshot_every
            if self.is_main and every and self.step % every == 0:
                self.save(f"step{self.step}.pt")
        bar.close()
        elapsed = time.monotonic() - start
        if not self.history or self.history[-1]["step"] != self.step:
            self._record_validation(loss_value, elapsed)
        if self.is_main:
            self.save()
        return self._summary(loss_value, elapsed, start_step)

    def _step(self, total_steps: int | None) -> tuple[float, float]:
        """One optimisation step on this rank's share of the step's global batch; returns the
        global mean loss and the learning rate."""
        rate = learning_rate(self.config, self.step, total_steps)
        set_learning_rate(self.optimiser, rate)
        batch = self.data.batch(self.step).share(self.rank, self.world_size)
        loss = optimisation_step(self.objective, self.optimiser, batch, self.config)
        self.step += 1
        return distributed.global_mean(loss.detach(), self.world_size), rate

    def _frames_since(self, start_step: int) -> int:
        """Predicted frames trained on (all ranks) since ``start_step``."""
        return (self.step - start_step) * self.config.batch_size * self.frames_per_window

    def _summary(self, train_nll: float, elapsed: float, start_step: int) -> dict:
        return {
            "step": self.step,
            "train_nll": train_nll,
            "val_nll": self.history[-1]["val_nll"] if self.history else float("nan"),
            "best_val_nll": self.best_val,
            "minutes": elapsed / 60.0,
            "frames_per_s": self._frames_since(start_step) / max(elapsed, 1e-9),
            "params": sum(p.numel() for p in self.flow.parameters()),
        }

    def _bits_per_dim(self, nats_per_frame: float) -> float:
        return nats_per_frame / (math.log(2.0) * 3 * self.data.skeleton.num_joints)

    def _record_validation(self, train_nll: float, elapsed: float) -> None:
        val = self.validate()
        entry = {
            "step": self.step,
            "train_nll": train_nll,
            "val_nll": val,
            "minutes": elapsed / 60.0,
        }
        self.history.append(entry)
        if self.is_main:
            LOG.info(
                "step %d  train NLL %.3f  val NLL %.3f nats/frame (%.4f bits/dim)",
                self.step,
                train_nll,
                val,
                self._bits_per_dim(val),
            )
            if val < self.best_val:
                self.best_val = val
                self.save("best.pt")


def compare_runs(runs: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """Validation NLL of training runs side by side, at equal steps and at equal wall time.

    ``runs``: label -> {"history": the trainer's validation entries (step, val_nll, minutes),
    "params": ..., any other keys copied}. Per run: steps, minutes, best and final validation NLL,
    the NLL at the largest step every run validated at, and the last NLL each run had reached by
    the shortest run's wall time.
    """
    if not runs or any(not run["history"] for run in runs.values()):
        raise ValueError("every run needs at least one validation entry")
    common_steps = set.intersection(
        *({entry["step"] for entry in run["history"]} for run in runs.values())
    )
    common_step = max(common_steps) if common_steps else None
    common_minutes = min(run["history"][-1]["minutes"] for run in runs.values())
    table = {}
    for label, run in runs.items():
        history = run["history"]
        by_minutes = [entry for entry in history if entry["minutes"] <= common_minutes + 1e-9]
        table[label] = {
            **{key: value for key, value in run.items() if key != "history"},
            "steps": history[-1]["step"],
            "minutes": history[-1]["minutes"],
            "best_val_nll": min(entry["val_nll"] for entry in history),
            "final_val_nll": history[-1]["val_nll"],
            "val_nll_at_common_step": next(
                (entry["val_nll"] for entry in history if entry["step"] == common_step), None
            ),
            "val_nll_at_common_minutes": by_minutes[-1]["val_nll"] if by_minutes else None,
        }
    return {"common_step": common_step, "common_minutes": common_minutes, "runs": table}
