"""BVH reader, forward kinematics and resampling: known answers, errors, and the real data set."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from conftest_data import BANDAI_DATA, BVH_FIXTURES

from graph_motion_glow_ros.core import bvh
from graph_motion_glow_ros.core.clips import find_bvh_files
from graph_motion_glow_ros.core.representation import mirror, reverse_time
from graph_motion_glow_ros.core.skeleton import Skeleton
from graph_motion_glow_ros.prepare_data import convert_bvh_dir, dataset_stats

CHAIN = BVH_FIXTURES / "chain_zxy.bvh"


def chain_skeleton() -> Skeleton:
    return Skeleton(
        name="chain",
        joints=("Base", "Arm"),
        parents=(-1, 0),
        bvh_names=("Base", "Arm"),
        mirror_pairs=(),
        centre=0,
        hips=0,
        facing_hips=(0, 1),
        facing_shoulders=(0, 1),
        heels=(),
    )


def write(tmp_path: Path, text: str, name: str = "case.bvh") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def test_chain_with_90_degree_rotations_and_end_site() -> None:
    motion = bvh.parse_bvh(CHAIN)
    assert motion.joint_names == ("Base", "Arm", "Arm" + bvh.END_SITE_SUFFIX)
    assert motion.parents == (-1, 0, 1)
    assert motion.end_site == (False, False, True)
    assert motion.frames.shape == (2, 9)
    assert motion.fps == pytest.approx(30.0, rel=1e-5)
    positions = bvh.joint_positions(motion, include_end_sites=True)
    np.testing.assert_allclose(positions[0], [[1, 2, 3], [1, 12, 3], [-4, 12, 3]], atol=1e-9)
    np.testing.assert_allclose(positions[1], [[0, 0, 0], [10, 0, 0], [15, 0, 0]], atol=1e-9)
    assert bvh.joint_positions(motion).shape == (2, 2, 3)  # End Sites left out
    np.testing.assert_allclose(
        bvh.local_rotations(motion)[0, 1], [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-12
    )


def test_rotation_order_is_the_channel_order() -> None:
    # Pelvis: X=90 then Y=90 (R = Rx Ry); Thigh: Y=90 then X=90 (R = Ry Rx); 3-channel joints.
    positions = bvh.joint_positions(
        bvh.parse_bvh(BVH_FIXTURES / "order_xyz.bvh"), include_end_sites=True
    )
    np.testing.assert_allclose(
        positions[0], [[0, 0, 0], [0, 1, 0], [0, -1, 0], [0, -2, 0]], atol=1e-9
    )


def test_position_channels_of_non_root_joints_replace_the_offset() -> None:
    motion = bvh.parse_bvh(BVH_FIXTURES / "position_channels.bvh")
    assert [len(c) for c in motion.channels] == [3, 4, 1, 0]
    positions = bvh.joint_positions(motion, include_end_sites=True)
    np.testing.assert_allclose(
        positions[0], [[0, 0, 0], [0, 5, 0], [2, 5, 0], [3, 5, 0]], atol=1e-9
    )
    # Slider at its channels (3, 7, 0) rotated 90° about z; Tip x from its channel, y, z from
    # OFFSET.
    np.testing.assert_allclose(
        positions[1], [[10, 0, 0], [13, 7, 0], [13, 11, 0], [13, 12, 0]], atol=1e-9
    )


def test_world_joints_use_metres_and_rep103_axes() -> None:
    world = bvh.bvh_to_world_joints(
        bvh.parse_bvh(CHAIN), chain_skeleton(), fps=30.0, scale=0.01, up_axis="y"
    )
    # BVH (x, y, z) cm, Y up → REP 103 (z, x, y) m.
    np.testing.assert_allclose(world[0], [[0.03, 0.01, 0.02], [0.03, 0.01, 0.12]], atol=1e-9)
    assert np.linalg.det(bvh.AXIS_TO_REP["y"]) == pytest.approx(1.0)
    z_up = bvh.bvh_to_world_joints(
        bvh.parse_bvh(CHAIN), chain_skeleton(), fps=30.0, scale=1.0, up_axis="z"
    )
    np.testing.assert_allclose(z_up[0, 1], [1, 12, 3], atol=1e-9)


def test_resampling_slerps_rotations_so_bones_keep_their_length(tmp_path: Path) -> None:
    lines = "\n".join(f"0 0 0 0 0 {angle} 0 0 0" for angle in (0, 30, 60, 90))
    hierarchy = CHAIN.read_text().split("MOTION")[0]
    path = write(tmp_path, f"{hierarchy}MOTION\nFrames: 4\nFrame Time: {1 / 30}\n{lines}\n")
    world = bvh.bvh_to_world_joints(
        bvh.parse_bvh(path), chain_skeleton(), fps=20.0, scale=1.0, up_axis="z"
    )
    assert world.shape == (3, 2, 3)  # 0.1 s at 20 fps
    angles = np.radians([0.0, 45.0, 90.0])  # source frames 0, 1.5, 3 (yaw about the file's y)
    expected = np.stack([10 * np.cos(angles), np.zeros(3), -10 * np.sin(angles)], axis=-1)
    np.testing.assert_allclose(world[:, 1], expected, atol=1e-9)
    np.testing.assert_allclose(
        np.linalg.norm(world[:, 1] - world[:, 0], axis=-1), 10.0, atol=1e-12
    )


def test_slerp_takes_the_short_way() -> None:
    q0 = np.array([1.0, 0.0, 0.0, 0.0])
    q1 = -np.array([np.cos(np.pi / 4), 0.0, 0.0, np.sin(np.pi / 4)])  # 90° about z, negated sign
    middle = bvh.quat_slerp(q0, q1, 0.5)
    np.testing.assert_allclose(
        np.abs(middle), [np.cos(np.pi / 8), 0, 0, np.sin(np.pi / 8)], atol=1e-12
    )


def test_unknown_skeleton_joint_names_the_file_and_joint() -> None:
    skeleton = Skeleton.from_dict(
        {
            **chain_skeleton().to_dict(),
            "joints": [
                {"name": "Base", "parent": -1, "bvh": "Base"},
                {"name": "Hand", "parent": 0, "bvh": "Hand_L"},
            ],
        }
    )
    with pytest.raises(bvh.BvhError, match=r"chain_zxy\.bvh.*Hand_L"):
        bvh.bvh_to_world_joints(bvh.parse_bvh(CHAIN), skeleton)


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda t: t[: t.index("OFFSET 10.0") + 9], r":8: unexpected end of file"),
        (lambda t: t.replace("OFFSET 10.0", "OFFSET 1O.0"), r":8: malformed number '1O.0'"),
        (
            lambda t: t.replace("CHANNELS 3 Zrotation", "CHANNELS 3 Wrotation"),
            r":9: unknown channel 'Wrotation'",
        ),
        (
            lambda t: t.replace("0 0 0 0 0 0 0 0 0", "0 0 0 0 0 0 0 0"),
            r":20: motion line has 8 values",
        ),
        (
            lambda t: t.replace("1 2 3 90 0", "1 2 x 90 0"),
            r":19: malformed or non-finite number 'x'",
        ),
        (
            lambda t: t.replace("1 2 3 90 0", "1 2 nan 90 0"),
            r":19: malformed or non-finite number 'nan'",
        ),
        (lambda t: t.replace("Frames: 2", "Frames: 3"), r":20: file ends after 2 of 3 frames"),
        (lambda t: t.replace("Frames: 2", "Frames: 1"), r":20: 2 motion lines but 'Frames: 1'"),
        (lambda t: t.replace("Frames: 2", "Frames: two"), r":17: malformed frame count 'two'"),
        (
            lambda t: t.replace("Frame Time: 0.0333333", "Frame Time: 0"),
            r":18: malformed frame time",
        ),
        (lambda t: t[: t.index("MOTION")], r"unexpected end of file|no MOTION"),
        (lambda t: t.replace("JOINT Arm", "JOINT Base"), r"duplicate joint names \['Base'\]"),
    ],
)
def test_bad_files_raise_bvh_error_with_file_and_line(tmp_path: Path, edit, message: str) -> None:
    path = write(tmp_path, edit(CHAIN.read_text()), "broken.bvh")
    with pytest.raises(bvh.BvhError, match=message) as info:
        bvh.parse_bvh(path)
    assert str(path) in str(info.value)


def test_missing_file_is_a_bvh_error(tmp_path: Path) -> None:
    with pytest.raises(bvh.BvhError, match="nothing.bvh"):
        bvh.parse_bvh(tmp_path / "nothing.bvh")


def test_every_bandai_file_converts_and_meets_the_data_targets(bandai21: Skeleton) -> None:
    """All shared files: parse, resample, FK, clips; bone lengths, speeds, turn signs,
    involutions."""
    if not BANDAI_DATA.is_dir():
        pytest.skip(f"shared mocap data not found at {BANDAI_DATA}")
    files = find_bvh_files(BANDAI_DATA)
    clips, skipped = convert_bvh_dir(BANDAI_DATA, bandai21, workers=1)
    assert skipped == [] and len(clips) == len(files) > 1000
    for clip in clips:
        assert clip.joints.shape[1:] == (21, 3) and np.isfinite(clip.joints).all()
    stats = dataset_stats(clips, ["train"] * len(clips), bandai21)
    assert stats["bone_length_std_mm_max"] < 1.0
    assert stats["root_integration_error_m_max"] < 0.02
    assert 0.9 < stats["forward_speed_median_mps"]["walk"] < 1.5
    assert stats["forward_speed_median_mps"]["walk-back"] < 0
    assert (
        stats["yaw_rate_mean_radps"]["walk-turn-left"]
        > 0
        > stats["yaw_rate_mean_radps"]["walk-turn-right"]
    )
    # floor: BVH y = 0
    assert 0.0 < stats["foot_min_height_m"]["min"] and stats["foot_min_height_m"]["max"] < 0.1
    for clip in clips[::10]:
        twice = mirror(mirror(clip, bandai21), bandai21)
        np.testing.assert_allclose(twice.joints, clip.joints, atol=1e-5)
        back = reverse_time(reverse_time(clip))
        np.testing.assert_allclose(back.joints, clip.joints, atol=1e-5)
        np.testing.assert_allclose(back.root, clip.root, atol=1e-5)
        np.testing.assert_allclose(back.controls, clip.controls, atol=1e-5)
