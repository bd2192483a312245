"""Prepared data, splits, augmentation, standardisation, windows, MoGlow loader,
prepare_data CLI."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch
from conftest_data import BANDAI_DATA

from graph_motion_glow_ros import prepare_data
from graph_motion_glow_ros.core import dataset as ds
from graph_motion_glow_ros.core.representation import Clip, integrate_controls
from graph_motion_glow_ros.core.skeleton import Skeleton

UNITS = 17.7


def test_standardiser_on_numpy_and_torch(bandai_sample_clips) -> None:
    standardiser = ds.Standardiser.fit(bandai_sample_clips)
    joints = np.concatenate([c.joints for c in bandai_sample_clips])
    np.testing.assert_allclose(
        standardiser.pose_mean, joints.astype(np.float64).mean(axis=0), atol=1e-9
    )
    normalised = standardiser.normalise_poses(joints)
    assert normalised.dtype == np.float32
    np.testing.assert_allclose(normalised.mean(axis=0), 0.0, atol=1e-3)
    std = normalised.std(axis=0)
    np.testing.assert_allclose(std[1:], 1.0, atol=1e-3)
    # hips x, y: always 0 (origin)
    assert std[0, :2].max() == 0.0 and std[0, 2] == pytest.approx(1.0, abs=1e-3)
    batch = torch.from_numpy(joints[:60].reshape(3, 20, 21, 3))
    back = standardiser.denormalise_poses(standardiser.normalise_poses(batch))
    assert isinstance(back, torch.Tensor) and back.dtype == torch.float32
    torch.testing.assert_close(back, batch, atol=1e-5, rtol=0)
    controls = torch.zeros(4, 7, 3, dtype=torch.float64)
    out = standardiser.denormalise_controls(standardiser.normalise_controls(controls))
    torch.testing.assert_close(out, controls, atol=1e-9, rtol=0)
    restored = ds.Standardiser.from_dict(json.loads(json.dumps(standardiser.to_dict())))
    np.testing.assert_array_equal(restored.pose_std, standardiser.pose_std)
    with pytest.raises(ValueError, match="standardiser"):
        ds.Standardiser.from_dict({"pose_mean": [1.0]})


def test_standardiser_std_floor() -> None:
    still = Clip(
        "still",
        "x",
        np.ones((5, 2, 3), np.float32),
        np.zeros((5, 3), np.float32),
        np.zeros((5, 3)),
        20.0,
    )
    standardiser = ds.Standardiser.fit([still])
    assert (standardiser.pose_std == ds.STD_FLOOR).all() and (
        standardiser.control_std == ds.STD_FLOOR
    ).all()


def test_split_is_deterministic_by_name() -> None:
    names = [f"dataset-2_walk_normal_{i:03d}" for i in range(4000)]
    splits = [ds.split_of(n) for n in names]
    assert splits == [ds.split_of(n) for n in names]
    for split, fraction in (("train", 0.8), ("val", 0.1), ("test", 0.1)):
        assert splits.count(split) / len(names) == pytest.approx(fraction, abs=0.03)
    # sha1-based, so these never change between runs, machines or Python versions.
    assert [ds.split_of(n) for n in "ghijk"] == ["train", "val", "test", "train", "test"]
    assert ds.split_of("a", val_fraction=0.0, test_fraction=1.0) == "test"
    with pytest.raises(ValueError):
        ds.split_of("a", 0.6, 0.6)


def test_group_split_keeps_every_take_of_a_performance_on_one_side() -> None:
    from graph_motion_glow_ros.core.representation import performance_group

    assert (
        performance_group("dataset-2_walk-turn-left_active_041")
        == "dataset-2_walk-turn-left_active"
    )
    assert (
        performance_group("dataset-1_raise-up-both-hands_normal_003.bvh")
        == "dataset-1_raise-up-both-hands_normal"
    )
    assert performance_group("my_take_07") == "my_take"
    groups = [
        f"dataset-{d}_{c}_{s}"
        for d in (1, 2)
        for c in ("walk", "run", "bow", "wave-left-hand")
        for s in ("active", "normal", "tired", "proud", "sad", "old")
    ]
    names = [f"{g}_{take:03d}" for g in groups for take in range(1, 9)]
    by_group = {
        g: {ds.split_of(n, split_by="group") for n in names if n.startswith(g + "_")}
        for g in groups
    }
    assert all(len(sides) == 1 for sides in by_group.values())
    assert {side for sides in by_group.values() for side in sides} == {"train", "val", "test"}
    by_file = {
        g: {ds.split_of(n, split_by="file") for n in names if n.startswith(g + "_")}
        for g in groups
    }
    # what the group split prevents
    assert sum(len(sides) > 1 for sides in by_file.values()) > len(groups) // 2
    with pytest.raises(ValueError):
        ds.split_of("a", split_by="take")


def test_augment_quadruples_and_keeps_labels(bandai21: Skeleton, bandai_sample_clips) -> None:
    clips = bandai_sample_clips[:3]
    out = ds.augment(clips, bandai21)
    assert len(out) == 12
    assert [c.name for c in out[3:6]] == [c.name + ds.MIRROR_SUFFIX for c in clips]
    assert out[-1].name == clips[-1].name + ds.MIRROR_SUFFIX + ds.REVERSE_SUFFIX
    assert {c.label for c in out} == {c.label for c in clips}
    assert len(ds.augment(clips, bandai21, mirror=False)) == 6
    assert len(ds.augment(clips, bandai21, reverse=False)) == 6


def test_prepared_file_round_trip(tmp_path: Path, bandai21: Skeleton, bandai_sample_clips) -> None:
    path = tmp_path / "prepared.npz"
    content_hash = ds.save_prepared(
        path, bandai_sample_clips, bandai21, {"kind": "test", "licence": "CC BY-NC 4.0"}
    )
    data = ds.load_prepared(path)
    assert data.content_hash == content_hash and len(content_hash) == 64
    assert (
        data.skeleton == bandai21 and data.fps == 20.0 and data.source["licence"] == "CC BY-NC 4.0"
    )
    assert data.splits == [ds.split_of(c.name) for c in bandai_sample_clips]
    for a, b in zip(data.clips, bandai_sample_clips):
        assert (a.name, a.label) == (b.name, b.label)
        np.testing.assert_array_equal(a.joints, b.joints)
        np.testing.assert_array_equal(a.controls, b.controls)
        np.testing.assert_array_equal(a.root, b.root)
    assert sum(len(data.clips_of(s)) for s in ds.SPLITS) == len(data.clips)
    ds.save_prepared(
        path, bandai_sample_clips, bandai21, {}, splits=["val"] * len(bandai_sample_clips)
    )
    again = ds.load_prepared(path)
    assert (
        again.splits == ["val"] * len(bandai_sample_clips) and again.content_hash != content_hash
    )


def test_wrong_or_corrupt_prepared_files(
    tmp_path: Path, bandai21: Skeleton, bandai_sample_clips
) -> None:
    good = tmp_path / "good.npz"
    ds.save_prepared(good, bandai_sample_clips[:2], bandai21, {})
    raw = bytearray(good.read_bytes())
    flipped = tmp_path / "flipped.npz"
    raw[len(raw) // 2] ^= 0xFF
    flipped.write_bytes(bytes(raw))
    truncated = tmp_path / "truncated.npz"
    truncated.write_bytes(good.read_bytes()[:5000])
    other = tmp_path / "other.npz"
    np.savez(other, clips=np.zeros(3))
    text = tmp_path / "text.npz"
    text.write_text("hello")
    for path in (flipped, truncated, other, text):
        with pytest.raises(ValueError, match=path.name):
            ds.load_prepared(path)
    with pytest.raises(FileNotFoundError, match="missing.npz"):
        ds.load_prepared(tmp_path / "missing.npz")


def test_window_dataset(bandai_sample_clips) -> None:
    standardiser = ds.Standardiser.fit(bandai_sample_clips)
    window, stride = 30, 7
    tiny = Clip(
        "tiny",
        "x",
        np.zeros((5, 21, 3), np.float32),
        np.zeros((5, 3), np.float32),
        np.zeros((5, 3)),
        20.0,
    )
    windows = ds.WindowDataset(
        [*bandai_sample_clips, tiny], standardiser, window=window, stride=stride
    )
    assert windows.skipped_clips == 1
    assert len(windows) == sum((c.num_frames - window) // stride + 1 for c in bandai_sample_clips)
    poses, controls = windows[1]
    assert poses.shape == (window, 21, 3) and controls.shape == (window, 3)
    assert poses.dtype == controls.dtype == torch.float32
    first = bandai_sample_clips[0]
    expected = standardiser.normalise_poses(first.joints[stride : stride + window])
    np.testing.assert_allclose(poses.numpy(), expected, atol=1e-5)
    batch = next(iter(torch.utils.data.DataLoader(windows, batch_size=4)))
    assert batch.poses.shape == (4, window, 21, 3) and batch.controls.shape == (4, window, 3)


def moglow_file(path: Path, frames: int = 30) -> np.ndarray:
    """A synthetic MoGlow npz: clip 0 walks straight, clip 1 turns clockwise,
    clip 2 sidesteps left."""
    clips = np.zeros((3, frames, 66))
    # joint 3: left, up, forward
    clips[:, :, 3 * 3 : 3 * 3 + 3] = [UNITS * 0.1, UNITS * 0.05, UNITS * 0.3]
    clips[0, :, 64] = 1.0
    clips[1, :, 64] = 1.0
    clips[1, :, 65] = 0.05
    clips[2, :, 63] = 0.5
    np.savez(path, clips=clips)
    return clips


def moglow_reference_path(clip: np.ndarray) -> np.ndarray:
    """Root (x, y, yaw) by MoGlow's plotting recurrence in its own y-up axes, mapped to REP 103."""
    heading, position, out = 0.0, np.zeros(3), []
    for dx, dz, dr in clip[:, 63:]:
        out.append([position[2], position[0], heading])  # REP (x, y) = MoGlow (z, x)
        heading -= dr  # rotation about +y (up) by -dr
        c, s = math.cos(heading), math.sin(heading)
        position = position + np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]]) @ np.array(
            [dx, 0.0, dz]
        )
    return np.array(out) / [UNITS, UNITS, 1.0]


def test_moglow_loader_converts_axes_units_and_controls(
    tmp_path: Path, bandai21: Skeleton
) -> None:
    raw = moglow_file(tmp_path / "all_locomotion_test_20fps.npz")
    clips = ds.load_moglow_npz(
        tmp_path / "all_locomotion_test_20fps.npz", bandai21, units_per_metre=UNITS
    )
    assert len(clips) == 3 and clips[0].joints.shape == (30, 21, 3)
    # forward, left, up
    np.testing.assert_allclose(clips[0].joints[:, 3], [[0.3, 0.1, 0.05]] * 30, atol=1e-6)
    walk, turn, side = clips
    np.testing.assert_allclose(walk.controls, [[20.0 / UNITS, 0.0, 0.0]] * 30, atol=1e-5)
    assert turn.controls[:, 2] == pytest.approx(-1.0, abs=1e-5)  # positive MoGlow yaw = clockwise
    assert (side.controls[:, 1] > 0).all() and np.abs(side.controls[:, [0, 2]]).max() < 1e-6
    for clip, source in zip(clips, raw):
        np.testing.assert_allclose(clip.root, moglow_reference_path(source), atol=1e-9)
        np.testing.assert_allclose(
            integrate_controls(clip.controls, 20.0, clip.root[0]), clip.root, atol=1e-5
        )
    with pytest.raises(ValueError, match="bad.npz"):
        np.savez(tmp_path / "bad.npz", clips=np.zeros((2, 5, 60)))
        ds.load_moglow_npz(tmp_path / "bad.npz", bandai21)


def test_moglow_tree_matches_bandai21_up_to_the_arm_attachment(bandai21: Skeleton) -> None:
    differing = [j for j, (a, b) in enumerate(zip(ds.MOGLOW_PARENTS, bandai21.parents)) if a != b]
    assert differing == [13, 17]
    assert all(ds.MOGLOW_PARENTS[j] == 11 and bandai21.parents[j] == 10 for j in differing)


def test_prepare_data_cli_skips_bad_files(tmp_path: Path) -> None:
    if not BANDAI_DATA.is_dir():
        pytest.skip(f"shared mocap data not found at {BANDAI_DATA}")
    source = tmp_path / "bvh"
    source.mkdir()
    for path in prepare_data.find_bvh_files(BANDAI_DATA)[:3]:
        (source / path.name).symlink_to(path)
    (source / "broken.bvh").write_text("HIERARCHY\nROOT Hips\n{\n")
    (source / "README.md").write_text("Licence: CC BY-NC 4.0\n")
    out, stats_path = tmp_path / "prepared.npz", tmp_path / "stats.json"
    code = prepare_data.main(
        ["--bvh-dir", str(source), "--out", str(out), "--json", str(stats_path), "--workers", "1"]
    )
    assert code == 0
    stats = json.loads(stats_path.read_text())
    assert stats["clips"] == 3 and len(stats["skipped"]) == 1
    skipped = stats["skipped"][0]
    assert skipped["file"].endswith("broken.bvh") and "unexpected end of file" in skipped["reason"]
    keys = (
        "frames",
        "fps",
        "bone_length_std_mm_max",
        "forward_speed_median_mps",
        "yaw_rate_mean_radps",
        "splits",
    )
    assert all(key in stats for key in (*keys, "seconds"))
    data = ds.load_prepared(out)
    assert len(data.clips) == 3 and data.content_hash == stats["content_hash"]
    assert "CC BY-NC" in data.source["attribution"] and data.source["heading_time_constant_s"] > 0
    assert prepare_data.main(["--bvh-dir", str(tmp_path / "nothing"), "--out", str(out)]) == 1


def test_prepare_data_cli_reads_moglow_files(tmp_path: Path) -> None:
    moglow_file(tmp_path / "all_locomotion_train_20fps.npz")
    moglow_file(tmp_path / "all_locomotion_test_20fps.npz")
    out = tmp_path / "moglow.npz"
    files = [
        str(tmp_path / "all_locomotion_train_20fps.npz"),
        str(tmp_path / "all_locomotion_test_20fps.npz"),
    ]
    assert prepare_data.main(["--moglow-npz", *files, "--out", str(out)]) == 0
    assert ds.load_prepared(out).splits == ["train"] * 3 + ["test"] * 3
