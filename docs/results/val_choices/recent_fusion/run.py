"""Val: the linear expert's fusion factor multiplied for joints seen in the ring buffer's frames.

A joint filled now but observed in one of the last frames the flow was conditioned on (a burst's
start, a gap's first half second) has the flow's history behind it, which the per-frame expert
lacks. This runs ``evaluate stream`` with the fusion factor ``a_j`` (the flow's variance factor,
``docs/model.md`` §12) of such joints multiplied by M (M = 1: the node as it is; M < 1 trusts the
flow more there), every other setting the node's.

Usage: python run.py M EVALUATE_ARGS ...
"""

import sys

import numpy as np

from graph_motion_glow_ros import evaluate
from graph_motion_glow_ros.core.fillers import Estimate, FlowFiller, History, with_linear_expert

COMPLETE = FlowFiller.complete
FUSE = FlowFiller._with_linear_expert


def patch(multiplier: float) -> None:
    """FlowFiller.complete remembers which joints the ring buffer observed; the fusion reads it."""

    def complete(
        self: FlowFiller,
        history: History,
        observed: np.ndarray,
        mask: np.ndarray,
        control: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray]:
        self.recent = history.arrays(len(mask))[1].any(axis=0)
        try:
            return COMPLETE(self, history, observed, mask, control)
        finally:
            self.recent = None

    def fuse(self: FlowFiller, estimate: Estimate, mask: np.ndarray) -> Estimate:
        recent = getattr(self, "recent", None)
        if recent is None:
            return FUSE(self, estimate, mask)
        factors = np.where(recent & ~mask, self.linear_factors * multiplier, self.linear_factors)
        scale = self.config.uncertainty_scale
        parts, outliers = self.sigma_parts, self.outliers
        return with_linear_expert(estimate, mask, self.linear, scale, factors, parts, outliers)

    FlowFiller.complete = complete
    FlowFiller._with_linear_expert = fuse


if __name__ == "__main__":
    patch(float(sys.argv[1]))
    sys.exit(evaluate.main(sys.argv[2:]))
