"""The model skeleton definition (docs/data.md)."""

from __future__ import annotations

import numpy as np
import pytest

from graph_motion_glow_ros.core.skeleton import Skeleton

EXPECTED_ORDER = [
    "Hips",
    "UpperLeg_L",
    "LowerLeg_L",
    "Foot_L",
    "Toes_L",
    "UpperLeg_R",
    "LowerLeg_R",
    "Foot_R",
    "Toes_R",
    "Spine",
    "Chest",
    "Neck",
    "Head",
    "Shoulder_L",
    "UpperArm_L",
    "LowerArm_L",
    "Hand_L",
    "Shoulder_R",
    "UpperArm_R",
    "LowerArm_R",
    "Hand_R",
]


def test_bandai21_matches_design() -> None:
    skeleton = Skeleton.load("bandai21")
    assert list(skeleton.joints) == EXPECTED_ORDER
    assert skeleton.centre == 10
    assert skeleton.missing_sets["RA"] == (18, 19, 20)
    assert skeleton.missing_sets["LL"] == (2, 3, 4)
    assert skeleton.heels == (3, 7)
    assert skeleton.parents[13] == skeleton.parents[17] == 10  # shoulders hang off the chest
    assert len(skeleton.bones) == 20


def test_mirror_permutation_is_an_involution() -> None:
    perm = Skeleton.load().mirror_permutation
    np.testing.assert_array_equal(perm[perm], np.arange(21))
    assert perm[18] == 14 and perm[2] == 6


def test_dict_round_trip() -> None:
    skeleton = Skeleton.load()
    assert Skeleton.from_dict(skeleton.to_dict()) == skeleton


def test_invalid_definitions_are_rejected(tmp_path) -> None:
    data = Skeleton.load().to_dict()
    data["joints"][3]["parent"] = 7  # parent after child
    with pytest.raises(ValueError, match="parent of joint 3"):
        Skeleton.from_dict(data)
    bad = tmp_path / "bad.yaml"
    bad.write_text("- not a mapping\n")
    with pytest.raises(ValueError, match="bad.yaml"):
        Skeleton.load(bad)
    with pytest.raises(FileNotFoundError, match="no_such_skeleton"):
        Skeleton.load("no_such_skeleton")
