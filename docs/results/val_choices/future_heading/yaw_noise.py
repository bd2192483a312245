"""Val lead: futures whose root paths turn at the held yaw rate plus a per-sample offset.

``completion.futures_to_world`` dead-reckons every sample's root along the one held control. This
runs ``evaluate stream`` with that function replaced: sample k's yaw rate is the held one plus an
offset drawn from N(0, SIGMA²) (rad/s, fixed over its horizon), so that the K samples spread over
headings as the performer's heading does after a tick. Every other argument goes to ``evaluate
stream``.

Usage: python yaw_noise.py SIGMA OUT.json [evaluate stream arguments]
"""

import sys

import numpy as np

from graph_motion_glow_ros import evaluate
from graph_motion_glow_ros.core import completion
from graph_motion_glow_ros.core.representation import integrate_controls, local_to_world

HELD_TO_WORLD = completion.futures_to_world


def spread_headings(sigma: float, seed: int = 0):  # noqa: ANN201
    """``futures_to_world`` with a yaw-rate offset ~ N(0, sigma²) per sample."""
    generator = np.random.default_rng(seed)

    def to_world(local, root, control, fps):  # noqa: ANN001, ANN202
        if local.ndim != 4 or sigma == 0.0:
            return HELD_TO_WORLD(local, root, control, fps)
        count, horizon = local.shape[:2]
        controls = np.repeat(np.asarray(control, float)[None], count, axis=0)
        controls[:, 2] += generator.normal(0.0, sigma, count)
        held = [np.repeat(c[None], horizon + 1, axis=0) for c in controls]
        roots = np.stack([integrate_controls(c, fps, root)[1:] for c in held])
        return local_to_world(local, roots)

    return to_world


if __name__ == "__main__":
    completion.futures_to_world = spread_headings(float(sys.argv[1]))
    sys.exit(evaluate.main(["stream", "--json", sys.argv[2], *sys.argv[3:]]))
