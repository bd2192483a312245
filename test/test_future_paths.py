"""Where futures go in the world: each future's own control (core.future_paths)."""

from __future__ import annotations

import numpy as np
import pytest

from graph_motion_glow_ros.core.future_paths import ControlSpread, futures_to_world
from graph_motion_glow_ros.core.representation import integrate_controls


def test_no_spread_draws_nothing_and_every_future_holds_the_control() -> None:
    spread = ControlSpread((0.0, 0.0, 0.0), antithetic=True, seed=3)
    state = spread.generator.bit_generator.state
    assert np.array_equal(spread.deviations(5), np.zeros((5, 3)))
    assert spread.generator.bit_generator.state == state  # the draws of later ticks unchanged


@pytest.mark.parametrize("antithetic", [True, False])
def test_deviations_follow_the_spread_and_pair_up(antithetic: bool) -> None:
    """K = 5: futures 2, 3 negate 0, 1 (the last alone) when antithetic; each component's
    spread is its σ over many ticks."""
    spread = ControlSpread((0.2, 0.1, 0.0), antithetic=antithetic, seed=0)
    ticks = np.stack([spread.deviations(5) for _ in range(4000)])
    assert np.array_equal(ticks[..., 2], np.zeros((4000, 5)))
    assert np.allclose(ticks[..., :2].std(axis=(0, 1)), (0.2, 0.1), rtol=0.05)
    paired = np.allclose(ticks[:, 2:4], -ticks[:, :2])
    assert paired == antithetic
    assert not np.allclose(ticks[:, 4], -ticks[:, 0])


def test_each_future_is_placed_on_the_path_of_its_own_control() -> None:
    rng = np.random.default_rng(1)
    local = rng.normal(size=(3, 4, 21, 3))
    root = np.array([0.5, -1.0, 0.3])
    controls = np.array([[1.0, 0.0, 0.0], [1.0, 0.2, 0.5], [0.0, 0.0, -1.0]])
    world = futures_to_world(local, root, controls, 20.0)
    for k in range(3):
        alone = futures_to_world(local[k : k + 1], root, controls[k], 20.0)
        assert np.allclose(world[k], alone[0])
    held = futures_to_world(local, root, controls[1], 20.0)
    assert np.array_equal(
        held, futures_to_world(local, root, np.repeat(controls[1:2], 3, 0), 20.0)
    )
    path = integrate_controls(np.repeat(controls[2:3], 5, axis=0), 20.0, root)[1:]
    hips_at_origin = np.zeros((1, 4, 21, 3))
    assert np.allclose(
        futures_to_world(hips_at_origin, root, controls[2], 20.0)[0, :, 0, :2], path[:, :2]
    )
