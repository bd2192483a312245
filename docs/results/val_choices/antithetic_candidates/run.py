"""Val: the completion's candidates drawn in antithetic pairs (candidate c + C/2 of a frame takes
the negated noise of candidate c), as the futures are (``antithetic_futures``).

Each candidate stays an exact draw; a pair's mean has a smaller Monte Carlo error where the flow is
near-linear in z. This runs ``evaluate stream`` with ``FlowFiller._sample`` drawing z that way for
``antithetic``, as the node for ``independent``.

Usage: python run.py antithetic|independent EVALUATE_ARGS ...
"""

import sys

import torch

from graph_motion_glow_ros import evaluate
from graph_motion_glow_ros.core.fillers import FlowFiller
from graph_motion_glow_ros.core.model import FlowState


def antithetic_sample(
    self: FlowFiller,
    inputs: tuple[torch.Tensor, ...],
    state: FlowState,
    temperature: float,
    draws: int,
) -> tuple[torch.Tensor, FlowState]:
    """``FlowFiller._sample`` with each frame's draws in antithetic pairs."""
    rows = inputs[0].shape[0]
    z = torch.randn(
        (rows, draws, self.model.config.num_joints, 3),
        generator=self.generator,
        device=self.device,
    )
    half = draws // 2
    z[:, half : 2 * half] = -z[:, :half]
    z = z.reshape(rows * draws, *z.shape[2:]) * temperature
    if self.traced is not None:
        return self.traced(*inputs[:3], state, z, *inputs[3:])
    hist, hist_mask, controls, *current = (t.repeat_interleave(draws, 0) for t in inputs)
    observed = dict(zip(("current", "current_mask"), current))
    return self.model.sample_step(hist, hist_mask, controls, state, z=z, **observed)


if __name__ == "__main__":
    if sys.argv[1] == "antithetic":
        FlowFiller._sample = antithetic_sample
    sys.exit(evaluate.main(sys.argv[2:]))
