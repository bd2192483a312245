"""Val lead: the outlier hypotheses everywhere but at the joints the expert takes alone.

At a joint whose ``linear_expert_factors`` entry is 1000 (the expert alone: spine, chest, neck,
shoulders, upper arms) the val choice says the flow is not to be trusted beside the expert, yet
the "expert wrong" hypothesis moves the mean towards the flow there (on 100 val clips those joints
lose 0.03–0.12 cm with the hypotheses). This keeps the precision-weighted mean at such joints and
the node's fusion elsewhere.

Usage: python expert_alone_kept.py EVALUATE_ARGS ...
"""

import sys

import numpy as np

from graph_motion_glow_ros import evaluate
from graph_motion_glow_ros.core import fillers

FUSE = fillers.fuse_estimates
EXPERT_ALONE = 1000.0


def fuse(
    flow_mean: np.ndarray,
    flow_sigma: np.ndarray,
    linear_mean: np.ndarray,
    linear_variance: np.ndarray,
    factors: np.ndarray | float = 1.0,
    sigma_parts: np.ndarray | None = None,
    outliers: tuple[float, float] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """``fuse_estimates``, its mean without the outlier hypotheses where ``factors`` >= 1000."""
    args = (flow_mean, flow_sigma, linear_mean, linear_variance, factors, sigma_parts)
    mean, sigma = FUSE(*args, outliers)
    plain, _ = FUSE(*args)
    alone = np.broadcast_to(np.asarray(factors) >= EXPERT_ALONE, sigma.shape)
    return np.where(alone[:, None], plain, mean), sigma


if __name__ == "__main__":
    fillers.fuse_estimates = fuse
    sys.exit(evaluate.main(sys.argv[1:]))
