"""Val lead: the linear expert's statistics adapted online to the performer's complete ticks.

The node's linear expert is a ridge from the training split's mean and covariance of root-local
joints. This runs ``evaluate stream`` with the flow filler's expert replaced by a subclass of
``core.performer_expert.PerformerExpert`` (every tick whose joints are all observed added to
running sums; every ``UPDATE`` such ticks the ridge of the posterior mean statistics of the stored
ones, worth ``PRIOR`` frames, and the performer's) whose completion MODE sets: ``alone`` (the
adapted ridge with its residual variance: what the node adopted), ``corrected`` (the learned
correction applied to the adapted ridge's completion), ``stored_variance`` (the adapted completion
with the stored expert's variance), ``predictive`` (the residual variance times 1 + d / (n0 + n), d
the observed coordinates: the error of coefficients estimated from n0 + n frames), ``checked`` (the
residual variance or, where larger, the mean squared error per axis that the adapted ridge made on
the whole ticks it predicted before learning them, the latest missing set hidden, once 5 such
checks exist for a joint; ``checked_only``: that mean squared error in place of the residual
variance, smaller or larger), ``scaledC`` (the residual variance times C), ``armsC`` (times C at
the arms' joints only), ``limbsA,B[,C]`` (times A at the arms', B at the legs', C, default 1,
at the other joints'). Run it with a completer config whose ``expert_adaptation_update_frames`` is
0 (the node's own adaptation off); every other argument goes to ``evaluate stream``.

Usage: python run.py PRIOR UPDATE MODE OUT.json [evaluate stream arguments]
"""

import sys

import numpy as np

from graph_motion_glow_ros import evaluate
from graph_motion_glow_ros.core import fillers
from graph_motion_glow_ros.core.expert_correction import CorrectedLinearExpert
from graph_motion_glow_ros.core.performer_expert import PerformerExpert


class LeadExpert(PerformerExpert):
    """The node's adapted expert with the completion of ``mode``."""

    def __init__(self, stored, prior: float, update: int, mode: str, outliers) -> None:  # noqa: ANN001
        super().__init__(stored, prior, update, outliers=outliers)
        self.mode = mode

    def observe(self, pose: np.ndarray, mask: np.ndarray) -> None:
        """With ``checked``: before a whole tick is learned, the adapted ridge predicts the joints
        of the latest missing set from the rest of it; its squared errors per joint are kept."""
        if self.mode in ("checked", "checked_only") and self.adapted is not None and mask.all():
            recent = self.recent
            if recent is not None and np.isfinite(pose).all():
                if self.squared is None:
                    self.squared, self.checks = np.zeros(len(mask)), np.zeros(len(mask))
                predicted = self.adapted.conditional(pose, recent)[0]
                squared = ((predicted - pose) ** 2).mean(axis=1)
                self.squared += np.where(recent, 0.0, squared)
                self.checks += ~recent
        super().observe(pose, mask)

    def forget(self) -> None:
        super().forget()
        self.recent, self.squared, self.checks = None, None, None

    def conditional(self, pose: np.ndarray, mask: np.ndarray):  # noqa: ANN201
        if self.mode in ("checked", "checked_only"):
            self.recent = mask.copy()
        if self.adapted is None:
            return self.stored.conditional(pose, mask)
        if self.mode == "corrected" and isinstance(self.stored, CorrectedLinearExpert):
            corrected = CorrectedLinearExpert(self.adapted, self.stored.correction)
            corrected._mean, corrected._scale = self.stored._mean, self.stored._scale
            return corrected.conditional(pose, mask)
        mean, variance = self.adapted.conditional(pose, mask)
        if self.mode == "stored_variance":
            variance = self.stored.conditional(pose, mask)[1]
        if self.mode in ("checked", "checked_only") and self.squared is not None:
            enough = self.checks >= 5
            checked = self.squared / np.maximum(self.checks, 1)
            if self.mode == "checked":
                checked = np.maximum(variance, checked)
            variance = np.where(enough & ~mask, checked, variance)
        if self.mode.startswith("limbs"):  # "limbsA,B[,C]": arms x A, legs x B, the rest x C
            arms, legs, *rest = (float(c) for c in self.mode[len("limbs") :].split(","))
            joint = np.arange(len(mask))
            trunk = rest[0] if rest else 1.0
            factor = np.where((joint >= 1) & (joint <= 8), legs, trunk)
            variance = variance * np.where(joint >= 13, arms, factor)
        elif self.mode.startswith("arms"):  # the arms' joints (13-20) only
            arms = np.arange(len(mask)) >= 13
            variance = np.where(arms, variance * float(self.mode[len("arms") :]), variance)
        elif self.mode.startswith("scaled"):
            variance = variance * float(self.mode[len("scaled") :])
        if self.mode == "predictive":
            variance = variance * (1.0 + 3 * mask.sum() / (self.prior_frames + self.frames))
        return mean, variance


PRIOR, UPDATE, MODE = float(sys.argv[1]), int(sys.argv[2]), sys.argv[3]
INIT = fillers.FlowFiller.__init__


def init(self, loaded, config) -> None:  # noqa: ANN001
    """``FlowFiller.__init__``, then its expert wrapped."""
    INIT(self, loaded, config)
    if self.linear is not None:  # the config's outlier hypotheses before and after a refit
        self.linear = LeadExpert(self.linear, PRIOR, UPDATE, MODE, outliers=self.outliers)


if __name__ == "__main__":
    fillers.FlowFiller.__init__ = init
    sys.exit(evaluate.main(["stream", "--json", sys.argv[4], *sys.argv[5:]]))
