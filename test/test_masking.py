"""Occlusion masks (core/masking.py): joint sets, temporal patterns, scenarios, training masks."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from graph_motion_glow_ros.core.masking import (
    SCENARIOS,
    MaskConfig,
    joint_set_indices,
    occlusion_mask,
    parse_scenario,
    random_training_mask,
    scenario_mask,
)
from graph_motion_glow_ros.core.skeleton import Skeleton

FPS = 20.0


@pytest.fixture(scope="module")
def skeleton() -> Skeleton:
    return Skeleton.load("bandai21")


def runs(flags: np.ndarray) -> list[tuple[int, int]]:
    """Maximal runs ``[start, stop)`` of True in a 1-D bool array."""
    edges = np.diff(np.concatenate([[0], flags.astype(int), [0]]))
    return list(zip(np.nonzero(edges == 1)[0].tolist(), np.nonzero(edges == -1)[0].tolist()))


def test_limb_sets_follow_the_skeleton(skeleton: Skeleton) -> None:
    perm = skeleton.mirror_permutation
    sets = skeleton.missing_sets
    assert sorted(perm[list(sets["RA"])]) == list(sets["LA"])
    assert sorted(perm[list(sets["LL"])]) == list(sets["RL"])
    assert list(joint_set_indices("arms", skeleton)) == sorted(sets["RA"] + sets["LA"])
    assert list(joint_set_indices("legs", skeleton)) == sorted(sets["LL"] + sets["RL"])
    assert all("Arm" in skeleton.joints[j] or "Hand" in skeleton.joints[j] for j in sets["arms"])
    assert all(any(k in skeleton.joints[j] for k in ("Leg", "Foot", "Toes")) for j in sets["legs"])
    assert list(joint_set_indices("RA+LL", skeleton)) == [2, 3, 4, 18, 19, 20]
    assert len(joint_set_indices("all", skeleton)) == 21
    with pytest.raises(ValueError, match="'XX'"):
        joint_set_indices("RA+XX", skeleton)
    with pytest.raises(ValueError, match="numpy Generator"):
        joint_set_indices("R4M", skeleton)


@pytest.mark.parametrize(
    "name, missing", [("none", []), ("RA", [18, 19, 20]), ("RA+LL", [2, 3, 4, 18, 19, 20])]
)
def test_always_scenarios(skeleton: Skeleton, name: str, missing: list[int]) -> None:
    mask = scenario_mask(name, 50, FPS, skeleton, np.random.default_rng(0))
    assert mask.shape == (50, 21) and mask.dtype == bool
    expected = np.ones(21, dtype=bool)
    expected[missing] = False
    assert (mask == expected).all()


def test_bursts_period_and_duration(skeleton: Skeleton) -> None:
    phases = set()
    for seed in range(8):
        mask = scenario_mask("RA/bursts", 200, FPS, skeleton, np.random.default_rng(seed))
        occluded = ~mask[:, 18]
        assert (mask[:, 18:21] == mask[:, 18:19]).all() and mask[:, :18].all()
        # 0.5 s of every 1 s: exactly 10 of every 20 consecutive frames, in one run of 10 frames
        window_sums = np.convolve(occluded, np.ones(20, dtype=int), mode="valid")
        assert (window_sums == 10).all()
        interior = [r for r in runs(occluded) if r[0] > 0 and r[1] < 200]
        assert interior and all(b - a == 10 for a, b in interior)
        phases.add(int(np.argmax(occluded)))
    assert len(phases) > 1  # the phase is randomised


def test_burst_parameters(skeleton: Skeleton) -> None:
    rng = np.random.default_rng(0)
    mask = occlusion_mask(
        "LL", "bursts", 100, FPS, skeleton, rng, period_s=2.0, duration_s=0.25, phase_s=0.5
    )
    assert runs(~mask[:, 2]) == [(10, 15), (50, 55), (90, 95)]
    with pytest.raises(ValueError, match="longer than period_s"):
        occlusion_mask(
            "LL",
            "bursts",
            100,
            FPS,
            skeleton,
            np.random.default_rng(0),
            period_s=0.5,
            duration_s=1.0,
        )


def test_long_gap(skeleton: Skeleton) -> None:
    starts = set()
    for seed in range(10):
        occluded = ~scenario_mask("LL/long", 200, FPS, skeleton, np.random.default_rng(seed))[:, 3]
        ((start, stop),) = runs(occluded)
        assert stop - start == 60 and 10 <= start <= 140
        starts.add(start)
    assert len(starts) > 1
    fixed = scenario_mask(
        "LL/long", 200, FPS, skeleton, np.random.default_rng(0), start_s=1.0, duration_s=2.0
    )
    assert runs(~fixed[:, 4]) == [(20, 60)]


def test_total_loss(skeleton: Skeleton) -> None:
    assert parse_scenario("total_loss:5").params == {"duration_s": 5.0}
    mask = scenario_mask("total_loss:5", 200, FPS, skeleton, np.random.default_rng(0), start_s=2.0)
    assert (~mask[40:140]).all() and mask[:40].all() and mask[140:].all()
    short = scenario_mask("total_loss:5", 60, FPS, skeleton, np.random.default_rng(0))
    # cut at the clip's end, after 0.5 s of observation
    assert short[:10].all() and (~short[10:]).all()
    with pytest.raises(ValueError, match="fixes"):
        scenario_mask("total_loss:5", 60, FPS, skeleton, np.random.default_rng(0), duration_s=1.0)


def test_random_four_markers_are_drawn_per_event(skeleton: Skeleton) -> None:
    always = scenario_mask("R4M", 40, FPS, skeleton, np.random.default_rng(3))
    assert (always == always[0]).all() and (~always[0]).sum() == 4
    bursts = scenario_mask("R4M/bursts", 400, FPS, skeleton, np.random.default_rng(3))
    occluded_sets = {tuple(np.nonzero(~bursts[a])[0]) for a, b in runs(~bursts.all(axis=1))}
    assert all(len(s) == 4 for s in occluded_sets) and len(occluded_sets) > 1


def test_random_bursts_lengths(skeleton: Skeleton) -> None:
    occluded = ~scenario_mask(
        "R4M/random_bursts", 2000, FPS, skeleton, np.random.default_rng(5)
    ).all(axis=1)
    bursts = runs(occluded)
    gaps = runs(~occluded)
    assert len(bursts) > 20
    assert all(4 <= b - a <= 30 for a, b in bursts[:-1])
    assert all(4 <= b - a <= 40 for a, b in gaps[1:-1])
    assert len({b - a for a, b in bursts}) > 5  # lengths vary


def test_scenarios_are_reproducible_and_valid(skeleton: Skeleton) -> None:
    for name in SCENARIOS:
        a = scenario_mask(name, 150, FPS, skeleton, np.random.default_rng(11))
        b = scenario_mask(name, 150, FPS, skeleton, np.random.default_rng(11))
        assert a.shape == (150, 21) and (a == b).all()
        assert (name == "none") == a.all()
    for bad in ("", "RA/sometimes", "/bursts", "total_loss:"):
        with pytest.raises(ValueError):
            scenario_mask(bad, 10, FPS, skeleton, np.random.default_rng(0))
    with pytest.raises(ValueError, match="unknown parameters"):
        scenario_mask("RA/bursts", 10, FPS, skeleton, np.random.default_rng(0), length_s=1.0)


# ---------------------------------------------------------------------------------------------
# Training masks


def config(**overrides) -> MaskConfig:
    """A config with one 'what' and one 'when' choice unless overridden."""
    base = dict(
        p_complete=0.0,
        p_limb=0.0,
        p_random_joints=0.0,
        p_all_joints=0.0,
        p_always=0.0,
        p_bursts=0.0,
        p_random_bursts=0.0,
        p_long=0.0,
    )
    return MaskConfig(**{**base, **overrides})


def test_training_mask_shape_and_reproducibility(skeleton: Skeleton) -> None:
    masks = [
        random_training_mask(64, 40, skeleton, torch.Generator().manual_seed(7), MaskConfig())
        for _ in range(2)
    ]
    assert masks[0].shape == (64, 40, 21) and masks[0].dtype == torch.bool
    assert torch.equal(masks[0], masks[1])
    other = random_training_mask(64, 40, skeleton, torch.Generator().manual_seed(8), MaskConfig())
    assert not torch.equal(masks[0], other)


def test_training_mask_what_fractions(skeleton: Skeleton) -> None:
    cfg = config(p_complete=0.2, p_limb=0.4, p_random_joints=0.3, p_all_joints=0.1, p_always=1.0)
    mask = random_training_mask(4000, 10, skeleton, torch.Generator().manual_seed(0), cfg)
    assert (mask == mask[:, :1]).all()  # 'always': constant over time
    missing = (~mask[:, 0]).sum(dim=1)
    assert abs((missing == 0).float().mean().item() - 0.2) < 0.03
    assert abs((missing == 21).float().mean().item() - 0.1) < 0.02
    limb_sets = {frozenset(joint_set_indices(n, skeleton).tolist()) for n in cfg.limb_sets}
    rows = [frozenset(torch.nonzero(~m).ravel().tolist()) for m in mask[:, 0]]
    limb_like = sum(r in limb_sets for r in rows) / len(rows)
    assert 0.4 <= limb_like < 0.5  # limb draws, plus random draws that happen to equal a limb
    assert missing.max() == 21 and ((missing > 0) & (missing < 21)).any()


def test_training_mask_limb_exact(skeleton: Skeleton) -> None:
    mask = random_training_mask(
        16,
        20,
        skeleton,
        torch.Generator().manual_seed(0),
        config(p_limb=1.0, p_always=1.0, limb_sets=("RA",)),
    )
    expected = torch.ones(21, dtype=torch.bool)
    expected[[18, 19, 20]] = False
    assert (mask == expected).all()


def test_training_mask_bursts_vary_over_time(skeleton: Skeleton) -> None:
    cfg = config(p_all_joints=1.0, p_bursts=1.0, burst_period_s=(1.0, 1.0), burst_duty=(0.5, 0.5))
    occluded = ~random_training_mask(32, 80, skeleton, torch.Generator().manual_seed(1), cfg)[
        :, :, 0
    ]
    windows = occluded.float().unfold(1, 20, 1).sum(-1)
    assert (windows == 10).all()
    assert len({int(torch.argmax(row.int())) for row in occluded}) > 1  # random phase per sample


def test_training_mask_long_gaps_and_random_bursts(skeleton: Skeleton) -> None:
    cfg = config(p_all_joints=1.0, p_long=1.0, long_duration_s=(1.0, 1.0))
    occluded = ~random_training_mask(32, 60, skeleton, torch.Generator().manual_seed(2), cfg)[
        :, :, 0
    ]
    for row in occluded.numpy():
        ((start, stop),) = runs(row)
        assert stop - start == 20
    cfg = config(p_limb=1.0, p_random_bursts=1.0, random_burst_mean_s=(0.25, 0.25))
    occluded = ~random_training_mask(
        200, 200, skeleton, torch.Generator().manual_seed(3), cfg
    ).all(dim=2)
    lengths = [b - a for row in occluded.numpy() for a, b in runs(row)[1:-1]]
    assert abs(np.mean(lengths) - 5.0) < 0.5  # geometric run lengths with mean 0.25 s = 5 frames


def test_mask_config_round_trip_and_validation() -> None:
    cfg = MaskConfig(
        p_complete=0.5, p_limb=0.5, p_random_joints=0.0, p_all_joints=0.0, limb_sets=("LL",)
    )
    assert MaskConfig.from_dict(cfg.to_dict()) == cfg
    with pytest.raises(ValueError, match="sum to 1"):
        MaskConfig(p_complete=0.9)
    with pytest.raises(ValueError, match="unknown keys"):
        MaskConfig.from_dict({"p_whatever": 1.0})
    with pytest.raises(ValueError, match="burst_period_s"):
        MaskConfig(burst_period_s=(2.0, 1.0))
