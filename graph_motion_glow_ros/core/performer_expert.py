"""The linear expert adapted to the performer (``expert_adaptation_*``, docs/model.md §15).

The stored linear expert is a ridge from the training split's statistics of root-local joints
(``core.baselines.RidgeCompletion``): a regression of every performer from the training data's.
The performer's own frames say more: a two-hand wave, once seen whole, tells how this performer's
right arm follows the left. The completer therefore adds every tick whose joints are all observed
(root-local, in the training body's proportions) to running sums, and after every
``update_frames`` such ticks refits the expert from the posterior mean statistics of the stored
ones, worth ``prior_frames`` frames, and the performer's (``RidgeCompletion.adapted``). Until the
first refit the stored expert (with its learned correction) completes; after it, the adapted
ridge alone, with its own error variance (the correction was learned on the stored ridge) times
per-joint factors, and the fusion with the flow takes its own outlier probability: a performer's
arm, once learned, is the adapted ridge's, their legs stay mostly the flow's.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from graph_motion_glow_ros.core.baselines import RidgeCompletion
from graph_motion_glow_ros.core.completion_config import checked_factors, expert_outliers
from graph_motion_glow_ros.core.expert_correction import (
    CorrectedLinearExpert,
    FrameExpert,
    stored_linear_expert,
)

if TYPE_CHECKING:
    from graph_motion_glow_ros.core.completion_config import CompletionConfig


class PerformerExpert:
    """A :class:`~graph_motion_glow_ros.core.expert_correction.FrameExpert` that learns the
    performer: ``observe`` the ticks, ``conditional`` as the stored expert's until the first
    refit, then as the adapted ridge's."""

    def __init__(
        self,
        stored: RidgeCompletion | CorrectedLinearExpert,
        prior_frames: float,
        update: int,
        variance_factors: Sequence[float] | None = None,
        outliers: tuple[float, float] | None = None,
    ) -> None:
        """``variance_factors`` (V,): the adapted ridge's variance per joint times these (None:
        1); ``outliers``: the fusion's (p, S) once adapted (None: none)."""
        if prior_frames <= 0 or update < 1:
            raise ValueError(
                "expert_adaptation_prior_frames must be > 0 and expert_adaptation_update_frames"
                f" >= 1 (0: off), got {prior_frames} and {update}"
            )
        self.stored = stored
        self.ridge = stored.ridge if isinstance(stored, CorrectedLinearExpert) else stored
        self.prior_frames, self.update = float(prior_frames), int(update)
        num_joints = self.ridge.mean.shape[0] // 3
        factors = np.ones(num_joints) if variance_factors is None else variance_factors
        self.variance_factors = checked_factors(
            factors, num_joints, "expert_adaptation_variance_factors", "one per joint of the model"
        )
        self.outliers = outliers
        self.forget()

    def forget(self) -> None:
        """Back to the stored expert (a new performer)."""
        dims = self.ridge.mean.shape[0]
        self.total, self.outer = np.zeros(dims), np.zeros((dims, dims))
        self.frames, self._since_refit = 0, 0
        self.adapted: RidgeCompletion | None = None

    def observe(self, pose: np.ndarray, mask: np.ndarray) -> None:
        """Learn from a tick's pose (V, 3) root-local, training body, if ``mask`` (V,) observes
        every joint and it is finite; refit after every ``update`` such ticks."""
        if not mask.all() or not np.isfinite(pose).all():
            return
        x = np.asarray(pose, dtype=np.float64).reshape(-1)
        self.total += x
        self.outer += np.outer(x, x)
        self.frames += 1
        self._since_refit += 1
        if self._since_refit >= self.update:
            self._since_refit = 0
            self.adapted = self.ridge.adapted(
                self.total, self.outer, self.frames, self.prior_frames
            )

    def conditional(self, pose: np.ndarray, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``pose (V, 3)``, ``mask (V,)`` observed → completion (V, 3), variance per axis (V,)."""
        if self.adapted is None:
            return self.stored.conditional(pose, mask)
        mean, variance = self.adapted.conditional(pose, mask)
        return mean, variance * self.variance_factors

    def diagnostics(self) -> dict[str, object]:
        """Which expert completes and how many whole ticks it has learned from."""
        ticks = f"{self.update} whole tick{'s' if self.update > 1 else ''}"
        state = "adapted" if self.adapted is not None else f"stored (until {ticks})"
        return {"performer_expert": state, "performer_expert_ticks": self.frames}


def is_adapted(expert: FrameExpert | None) -> bool:
    """Whether ``expert`` is a :class:`PerformerExpert` that has learned the performer."""
    return isinstance(expert, PerformerExpert) and expert.adapted is not None


def linear_expert(payload: dict[str, Any], config: CompletionConfig) -> FrameExpert | None:
    """The model file's linear expert as the config asks
    (:func:`~graph_motion_glow_ros.core.expert_correction.stored_linear_expert`), in a
    :class:`PerformerExpert` unless ``expert_adaptation_update_frames`` is 0 (off)."""
    stored = stored_linear_expert(payload, config.linear_expert, config.expert_correction)
    update = config.expert_adaptation_update_frames
    if stored is None or update == 0:
        return stored
    return PerformerExpert(
        stored,
        config.expert_adaptation_prior_frames,
        update,
        config.expert_adaptation_variance_factors,
        expert_outliers(config, adapted=True),
    )


class LearnsPerformer:
    """The filler methods that hand a tick's frame to a :class:`PerformerExpert` held as
    ``linear`` (the flow filler's linear expert)."""

    linear: FrameExpert | None

    def observe_performer(self, observed: np.ndarray, mask: np.ndarray) -> None:
        """A tick's frame (V, 3) root-local, training body, ``mask`` (V,) observed."""
        if isinstance(self.linear, PerformerExpert):
            self.linear.observe(observed, mask)

    def forget_performer(self) -> None:
        """Back to the stored expert (a new performer)."""
        if isinstance(self.linear, PerformerExpert):
            self.linear.forget()

    def performer_diagnostics(self) -> dict[str, object]:
        """The adapted expert's :meth:`PerformerExpert.diagnostics`, or that it is off."""
        if isinstance(self.linear, PerformerExpert):
            return self.linear.diagnostics()
        return {"performer_expert": "off"}
