"""Val: the linear expert's correction fitted with another loss, then exported (``train``).

The correction (``core/expert_correction.py``) is fitted on the mean Euclidean error of the
missing joints, whose optimum is a median: where a seen arm's gesture is done by one hand or by
both, it commits to the likelier one of the training frames. With ``squared`` the distance term
is the squared error (the optimum is the mean, which hedges between the two); ``euclidean`` is the
loss as it is. Every other setting is the config file's.

Usage: python export.py {euclidean,squared} TRAIN_ARGS ...
"""

import sys

import torch

from graph_motion_glow_ros import train
from graph_motion_glow_ros.core import expert_correction


def squared_loss(
    error: torch.Tensor, log_variance: torch.Tensor, missing: torch.Tensor
) -> torch.Tensor:
    """The squared error of the missing joints (m², divided by 0.1 m: its gradient is the
    Euclidean term's at 5 cm) plus the bundled loss's Gaussian negative log-likelihood."""
    squared = error.pow(2).sum(dim=-1)
    nll = 0.5 * (log_variance + squared.detach() / 3.0 * torch.exp(-log_variance))
    count = missing.sum().clamp_min(1.0)
    return ((squared / 0.1 + nll) * missing).sum() / count


if __name__ == "__main__":
    if sys.argv[1] == "squared":
        expert_correction._loss = squared_loss
    sys.exit(train.main(sys.argv[2:]))
