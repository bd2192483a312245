"""The ``evaluate`` tool: the paper protocol (Tables I, II) and the offline streaming protocol.

Real clips come from a few Bandai BVH files (skipped without the shared data); models are tiny and
randomly initialised, plus an oracle flow that returns the ground truth, so the plumbing (crops,
masking, standardisation, root paths, frame alignment) is checked against known answers.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from graph_motion_glow_ros import evaluate
from graph_motion_glow_ros.core import paper_eval
from graph_motion_glow_ros.core.baseline_fillers import HoldLastFiller, LinearFiller
from graph_motion_glow_ros.core.baselines import ALPHA_GRID, RidgeCompletion
from graph_motion_glow_ros.core.checkpoint import LoadedModel, make_payload, save_atomic
from graph_motion_glow_ros.core.clips import convert_bvh_file
from graph_motion_glow_ros.core.completion import CompletionConfig, StreamingCompleter
from graph_motion_glow_ros.core.dataset import (
    Standardiser,
    augment,
    load_prepared,
    save_prepared,
)
from graph_motion_glow_ros.core.evaluation_inputs import commanded
from graph_motion_glow_ros.core.masking import joint_set_indices
from graph_motion_glow_ros.core.metrics import (
    CALIBRATION_SCALES,
    bone_length_errors,
    bone_lengths,
    footstep_statistics,
    horizontal_speeds,
    reference_bone_lengths,
)
from graph_motion_glow_ros.core.model import ModelConfig, MotionFlow
from graph_motion_glow_ros.core.performer import Performer, perform, performers, play
from graph_motion_glow_ros.core.representation import (
    Clip,
    content_label,
    controls_from_root,
    to_world,
)
from graph_motion_glow_ros.core.skeleton import Skeleton
from graph_motion_glow_ros.core.stream_eval import (
    evaluate_performers,
    evaluate_streams,
)
from graph_motion_glow_ros.core.stream_setup import fit_ridge

BANDAI = Path(__file__).resolve().parents[2] / "shared" / "data" / "bandai-namco-locomotion"
# (file, split): long clips so that the paper's 110-frame crops fit; walking, running, waving.
FILES = (
    ("dataset-1/dataset-1_walk_not-confident_001.bvh", "train"),
    ("dataset-2/dataset-2_walk-turn-right_masculine_006.bvh", "train"),
    ("dataset-2/dataset-2_wave-both-hands_feminine_012.bvh", "train"),
    ("dataset-1/dataset-1_walk-back_sad_001.bvh", "train"),
    ("dataset-2/dataset-2_run_elderly_001.bvh", "val"),
    ("dataset-2/dataset-2_walk_elderly_004.bvh", "test"),
    ("dataset-2/dataset-2_walk-turn-left_masculine_007.bvh", "test"),
)
TINY = dict(
    num_steps=2,
    lstm_hidden=16,
    lstm_layers=1,
    gcn_hidden=4,
    history_hidden=4,
    history_layers=1,
    history_features=8,
    graph_scales=1,
    temporal_kernel=3,
)


pytestmark = pytest.mark.usefixtures("single_torch_thread")


@pytest.fixture(scope="module")
def skeleton() -> Skeleton:
    return Skeleton.load("bandai21")


@pytest.fixture(scope="module")
def clips(skeleton: Skeleton) -> list[tuple[Clip, str]]:
    if not BANDAI.is_dir():
        pytest.skip(f"shared mocap data not found at {BANDAI}")
    return [(convert_bvh_file(BANDAI / name, skeleton), split) for name, split in FILES]


@pytest.fixture(scope="module")
def prepared(tmp_path_factory: pytest.TempPathFactory, clips, skeleton: Skeleton) -> Path:
    path = tmp_path_factory.mktemp("data") / "small.npz"
    save_prepared(
        path, [c for c, _ in clips], skeleton, {"test": True}, splits=[s for _, s in clips]
    )
    return path


@pytest.fixture(scope="module")
def standardiser(clips, skeleton: Skeleton) -> Standardiser:
    return Standardiser.fit(augment([c for c, s in clips if s == "train"], skeleton))


def tiny_checkpoint(
    path: Path,
    variant: str,
    skeleton: Skeleton,
    standardiser: Standardiser,
    seed: int = 0,
    **overrides,
) -> Path:
    torch.manual_seed(seed)
    model = MotionFlow(
        ModelConfig(variant=variant, **{**TINY, **overrides}), skeleton.parents, skeleton.centre
    )
    save_atomic(
        make_payload(model, skeleton, standardiser, preset="tiny", data_hash="test", fps=20.0),
        path,
    )
    return path


@pytest.fixture(scope="module")
def checkpoints(
    tmp_path_factory: pytest.TempPathFactory, skeleton: Skeleton, standardiser: Standardiser
) -> dict:
    folder = tmp_path_factory.mktemp("models")
    return {
        "mg": tiny_checkpoint(folder / "mg.pt", "mg", skeleton, standardiser),
        "smg": tiny_checkpoint(folder / "smg.pt", "smg", skeleton, standardiser, mask_aware=True),
        "stmg": tiny_checkpoint(
            folder / "stmg.pt", "stmg", skeleton, standardiser, condition_on_current=True
        ),
    }


# ----------------------------------------------------------------------------- paper protocol


def test_plan_crops_one_per_clip_when_enough_clips() -> None:
    lengths = [50, 120, 300, 110, 400, 109]
    plan = paper_eval.plan_crops(lengths, 3, 110, np.random.default_rng(1))
    assert len(set(plan.clip_indices.tolist())) == 3 and plan.max_crops_per_clip == 1
    assert set(plan.clip_indices.tolist()) <= {1, 2, 3, 4}
    assert all(0 <= s <= lengths[c] - 110 for c, s in zip(plan.clip_indices, plan.starts))


def test_plan_crops_spreads_extra_crops_in_proportion_to_clip_length() -> None:
    lengths = [110, 330, 220]
    plan = paper_eval.plan_crops(lengths, 6, 110, np.random.default_rng(0))
    per_clip = np.bincount(plan.clip_indices, minlength=3)
    np.testing.assert_array_equal(
        per_clip, [1, 3, 2]
    )  # 110 frames per crop everywhere: disjoint crops
    for clip in (1, 2):
        starts = np.sort(plan.starts[plan.clip_indices == clip])
        assert (
            starts[0] == 0 and starts[-1] == lengths[clip] - 110 and np.all(np.diff(starts) >= 110)
        )
    assert "only 3 clips" in plan.note and plan.max_crops_per_clip == 3
    again = paper_eval.plan_crops(lengths, 6, 110, np.random.default_rng(0))
    np.testing.assert_array_equal(again.starts, plan.starts)
    with pytest.raises(ValueError, match="110 frames"):
        paper_eval.plan_crops([50, 60], 2, 110, np.random.default_rng(0))


def test_world_path_of_ground_truth_matches_the_clip(clips) -> None:
    clip = clips[5][0]
    plan = paper_eval.CropPlan(np.array([0]), np.array([37]), 1, 1, "")
    data = paper_eval.crop_sequences([clip], plan, 110)
    world = paper_eval.world_path(
        data.joints[:, 10:], data.controls[:, 10:], data.root[:, 10], clip.fps
    )
    np.testing.assert_allclose(world[0], to_world(clip)[47:147], atol=1e-4)


class OracleFlow(torch.nn.Module):
    """A stand-in flow whose every sampling step returns the ground truth's next frame, found by
    the window of controls it is given (forward windows while generating, time-reversed windows
    with the
    current frame while reconstructing), and which checks its inputs."""

    def __init__(
        self,
        poses: torch.Tensor,
        controls: torch.Tensor,
        reversed_controls: torch.Tensor,
        config: ModelConfig,
    ) -> None:
        super().__init__()
        self.config = config
        self.tables = {
            "forward": (poses, controls),
            "reversed": (poses.flip(1), reversed_controls),
        }
        self.anchor = torch.nn.Parameter(torch.zeros(1))
        self.calls = 0

    def _next_frame(self, table: str, controls: torch.Tensor) -> torch.Tensor:
        poses, stored = self.tables[table]
        width = controls.shape[1]
        windows = stored.unfold(1, width, 1).transpose(-1, -2)  # (N, offsets, width, 3)
        distance = (
            (controls[:, None, None] - windows[None]).abs().flatten(3).amax(dim=3)
        )  # (B, N, offsets)
        flat = distance.flatten(1).argmin(dim=1)
        sequence, offset = flat // windows.shape[1], flat % windows.shape[1]
        assert distance.flatten(1).min(dim=1).values.max() < 1e-5, (
            "controls window not found in the crops"
        )
        return poses[sequence, offset + width - 1]

    def sample_step(
        self,
        history,
        history_mask,
        controls,
        state=None,
        temperature=1.0,
        current=None,
        current_mask=None,
        generator=None,
        z=None,
        *,
        fast=True,
    ):
        self.calls += 1
        assert (history[~history_mask] == 0).all(), (
            "missing markers must be zeroed in standardised space"
        )
        return self._next_frame("forward" if current is None else "reversed", controls), state

    def encode_step(
        self,
        pose,
        history,
        history_mask,
        controls,
        state=None,
        current=None,
        current_mask=None,
        *,
        fast=True,
    ):
        return torch.zeros_like(pose), pose.new_zeros(pose.shape[0]), state


def test_oracle_model_scores_exactly_the_ground_truth(
    clips, skeleton: Skeleton, standardiser: Standardiser
) -> None:
    test_clips = [c for c, s in clips if s == "test"]
    plan = paper_eval.plan_crops(
        [c.num_frames for c in test_clips], 8, 110, np.random.default_rng(3)
    )
    data = paper_eval.crop_sequences(test_clips, plan, 110)
    reversed_controls = np.stack([controls_from_root(r[::-1], data.fps) for r in data.root])

    def as_tensor(a: np.ndarray) -> torch.Tensor:
        return torch.as_tensor(a, dtype=torch.float32)

    oracle = OracleFlow(
        as_tensor(standardiser.normalise_poses(data.joints)),
        as_tensor(standardiser.normalise_controls(data.controls)),
        as_tensor(standardiser.normalise_controls(reversed_controls)),
        ModelConfig(variant="mg", **TINY),
    )
    loaded = LoadedModel(oracle, skeleton, standardiser, {"variant": "oracle"}, Path("oracle.pt"))
    result = paper_eval.paper_evaluation(
        {"oracle": loaded}, test_clips, skeleton, sequences=8, seed=3, batch_size=5
    )
    settings = len(paper_eval.PAPER_SETTINGS)
    assert oracle.calls == 2 * (
        settings * 100 + (settings - 1) * 10
    )  # 2 batches: 100 frames (+10 reconstructed)
    truth = result["ground_truth"]
    world = np.stack(
        [to_world(test_clips[c])[s + 10 : s + 110] for c, s in zip(plan.clip_indices, plan.starts)]
    )
    direct = footstep_statistics(
        [horizontal_speeds(w[:, list(skeleton.heels)], 20.0) for w in world], 20.0
    )
    assert truth["footsteps"]["f_est"] == pytest.approx(direct["f_est"])
    assert truth["footsteps"]["v_tol95"] == pytest.approx(direct["v_tol95"])
    assert truth["bone_lengths"]["rmse_cm"] < 0.2  # retargeted data: bones are rigid
    for setting, condition in result["models"]["oracle"]["conditions"].items():
        for key in ("f_est", "v_tol95", "step_duration_mean_s", "step_duration_std_s"):
            assert condition["footsteps"][key] == pytest.approx(
                truth["footsteps"][key], abs=1e-6
            ), (setting, key)
        assert condition["generation_bone_lengths"]["rmse_cm"] == pytest.approx(
            truth["bone_lengths"]["rmse_cm"], abs=1e-3
        )
        if setting == "none":
            assert condition["reconstruction_bone_lengths"] is None
        else:
            assert condition["reconstruction_filled_error_cm"]["mean_cm"] < 1e-4
            assert condition["reconstruction_filled_error_cm"]["count"] > 0
    np.testing.assert_allclose(
        result["footstep_curves"]["oracle"]["RA"], result["footstep_curves"]["ground_truth"]
    )


def test_paper_cli_with_three_tiny_models(
    tmp_path: Path, prepared: Path, checkpoints: dict
) -> None:
    def run(out: Path, *extra: str) -> dict:
        models = [str(checkpoints[k]) for k in ("mg", "smg", "stmg")]
        argv = [
            "paper",
            "--data",
            str(prepared),
            "--checkpoints",
            *models,
            "--json",
            str(out),
            "--sequences",
            "6",
            "--quiet",
            *extra,
        ]
        assert evaluate.main(argv) == 0
        return json.loads(out.read_text())

    out = tmp_path / "paper.json"
    result = run(out, "--plots", str(tmp_path / "plots"))
    assert list(result["models"]) == ["MG", "SMG", "STMG"]
    assert result["protocol"]["sequences"] == 6 and result["crops"]["max_crops_per_clip"] > 1
    assert result["models"]["SMG"]["mask_input"] == "zeroed + mask channel"
    for entry in result["models"].values():
        assert list(entry["conditions"]) == list(paper_eval.PAPER_SETTINGS)
        ra = entry["conditions"]["RA"]
        assert (
            ra["generation_bone_lengths"]["rmse_cm"] > 0
            and ra["reconstruction_bone_lengths"]["rmse_cm"] > 0
        )
    report = out.with_suffix(".md").read_text()
    assert "Table I" in report and "Table II" in report and "| STMG | R4M |" in report
    plots = sorted(p.name for p in (tmp_path / "plots").iterdir())
    assert plots == sorted(
        f"footsteps_{s.replace('+', '_')}.png" for s in paper_eval.PAPER_SETTINGS
    )
    assert run(tmp_path / "again.json")["models"] == result["models"]  # deterministic with --seed


def test_paper_cli_reports_bad_checkpoint(tmp_path: Path, prepared: Path) -> None:
    broken = tmp_path / "broken.pt"
    broken.write_bytes(b"not a checkpoint")
    code = evaluate.main(
        [
            "paper",
            "--data",
            str(prepared),
            "--checkpoints",
            str(broken),
            "--json",
            str(tmp_path / "x.json"),
        ]
    )
    assert code == 2


# ----------------------------------------------------------------------------- streaming protocol


def test_streamed_baselines_equal_offline_baselines(clips, skeleton: Skeleton) -> None:
    """With LL hidden the hips and shoulders stay visible, so the completer's causal root frame is
    the
    clip's own: the streamed baselines must reproduce the offline ones exactly."""
    train = np.concatenate([c.joints for c, s in clips if s == "train"])
    ridge = RidgeCompletion.fit(train, skeleton.missing_sets, alpha=1e-3)
    mean_pose = ridge.mean.reshape(-1, 3)
    config = CompletionConfig(num_futures=2, horizon=5)
    methods = {
        "hold_last": StreamingCompleter(skeleton, 20.0, HoldLastFiller(mean_pose), config),
        "linear": StreamingCompleter(skeleton, 20.0, LinearFiller(ridge, mean_pose), config),
    }
    test_clips = [c for c, s in clips if s == "test"]
    result = evaluate_streams(methods, test_clips, ["LL"], skeleton, futures_every=4, warmup=10)
    scores = result["scenarios"]["LL"]
    missing = joint_set_indices("LL", skeleton)
    truth = np.concatenate([c.joints[10:] for c in test_clips]).astype(np.float64)
    mask = np.ones(truth.shape[:2], dtype=bool)
    mask[:, missing] = False
    hold = np.linalg.norm(mean_pose[missing] - truth[:, missing], axis=-1) * 100
    linear = (
        np.linalg.norm(ridge.predict(truth, mask)[:, missing] - truth[:, missing], axis=-1) * 100
    )
    assert scores["hold_last"]["filled_error_cm_mean"] == pytest.approx(hold.mean(), rel=1e-5)
    assert scores["linear"]["filled_error_cm_mean"] == pytest.approx(linear.mean(), rel=1e-5)
    assert scores["linear"]["filled_error_cm_p95"] == pytest.approx(
        np.percentile(linear, 95), rel=1e-5
    )
    assert (
        scores["linear"]["filled_error_cm_mean"]
        < 0.5 * scores["hold_last"]["filled_error_cm_mean"]
    )
    assert scores["hold_last"]["filled_joints"] == truth.shape[0] * 3
    assert scores["linear"]["passthrough_cm_max"] < 1e-9
    by_joint = scores["linear"]["filled_error_cm_by_joint"]
    assert sorted(by_joint) == sorted(str(j) for j in missing)
    for joint in missing:
        per_joint = np.linalg.norm(
            ridge.predict(truth, mask)[:, joint] - truth[:, joint], axis=-1
        ).mean()
        assert by_joint[str(joint)] == pytest.approx(100 * per_joint, rel=1e-5)
    by_content = scores["linear"]["filled_error_cm_by_content"]  # one clip of each content here
    assert sorted(by_content) == ["walk", "walk-turn-left"]
    for clip in test_clips:
        own = clip.joints[10:].astype(np.float64)
        own_mask = mask[: len(own)]
        error = np.linalg.norm(ridge.predict(own, own_mask) - own, axis=-1)[:, missing] * 100
        entry = by_content[clip.label]
        assert entry["clips"] == 1 and entry["filled_joints"] == error.size
        assert entry["filled_error_cm_mean"] == pytest.approx(error.mean(), rel=1e-5)
    assert scores["linear"]["future_ticks"] > 0 and scores["linear"]["ade_cm"] > 0


def test_stream_cli_json_shape(tmp_path: Path, prepared: Path, checkpoints: dict) -> None:
    out = tmp_path / "stream.json"
    code = evaluate.main(
        [
            "stream",
            "--data",
            str(prepared),
            "--checkpoint",
            str(checkpoints["stmg"]),
            "--mg-checkpoint",
            str(checkpoints["mg"]),
            "--quick",
            "--clips",
            "1",
            "--max-frames",
            "60",
            "--performer-scale",
            "1.15",
            "--proportion-jitter",
            "0.1",
            "--futures-without-cmd-vel",
            "--input-rate",
            "60",
            "--turn-rates",
            "0.5",
            "--cmd-vel-window",
            "0.5",
            "--cmd-vel-ahead",
            "--json",
            str(out),
            "--quiet",
        ]
    )
    assert code == 0
    result = json.loads(out.read_text())
    assert list(result["performers"]) == ["x1.15", "x1.15~0.1"]
    assert result["settings"]["input_rate_hz"] == 60.0
    assert result["settings"]["cmd_vel_window_s"] == 0.5 and result["settings"]["cmd_vel_ahead"]
    assert result["settings"]["split"] == "test" and len(result["settings"]["clips"]) == 1
    for entry in result["performers"].values():
        assert list(entry["scenarios"]) == ["RA", "R4M/bursts"]
        for scores in entry["scenarios"].values():
            assert set(scores) == {
                "model",
                "mg",
                "hold_last",
                "const_velocity",
                "linear",
                "linear_adapted",  # the ridge adapted to the performer as the model's expert is
            }
            for method in scores.values():
                for key in (
                    "filled_error_cm_mean",
                    "filled_error_cm_p95",
                    "bone_rmse_cm",
                    "ade_cm",
                    "fde_cm",
                ):
                    assert np.isfinite(method[key]), key
                assert method["passthrough_cm_max"] < 1e-6
        futures = entry["futures"]["all"]
        assert {"model", "mg", "model/no_cmd_vel", "mg/no_cmd_vel", "linear"} <= set(futures)
        for coordinates in ("world", "root_relative"):
            block = futures["model"][coordinates]
            assert block["samples"]["ade_min_0.5s"] <= block["samples"]["ade_mean_0.5s"]
            assert (
                block["samples"]["fde_min_1s"] <= block["samples"]["fde_mean_1s"]
                and block["apd_cm"] > 0
            )
            assert np.isfinite(block["zero_velocity"]["ade_1s"]) and np.isfinite(
                block["constant_velocity"]["fde_1s"]
            )
        assert np.isfinite(futures["model"]["feet"]["ground_truth"]["skating_cm_s"])
        turns = entry["turns"]  # every method with futures, both signs of the yaw-rate step
        assert {"model", "mg", "hold_last", "linear"} <= set(turns)
        assert turns["hold_last"]["+0.5"]["turn_ratio_mean"] == pytest.approx(1.0, abs=1e-6)
        assert turns["model"]["-0.5"]["ticks"] == 2 and turns["model"]["-0.5"]["expected_rad"] < 0
        calibration = entry["calibration"]["model"]
        assert (
            set(calibration) == {"RA", "R4M/bursts", "all"}
            and 0 <= calibration["all"]["within_1sigma"] <= 1
        )
        grid = CALIBRATION_SCALES  # the factor lies inside its grid, not at an edge
        assert grid[0] < calibration["all"]["best_scale"]["factor"] < grid[-1]
        typical = calibration["all"]["group_median_scale"]  # the clips' performance groups
        assert np.isfinite(typical["factor"]) and len(typical["group_factors"]) >= 1
        # every frame at 60 Hz completed: three times the model-rate frames, as accurate
        for scenario, by_method in entry["input_rate"].items():
            for name, fast in by_method.items():
                tick = entry["scenarios"][scenario][name]
                assert fast["passthrough_cm_max"] < 1e-6
                assert fast["filled_joints"] > 2.5 * tick["filled_joints"]
                assert fast["filled_error_cm_mean"] < 1.5 * tick["filled_error_cm_mean"] + 1.0
    linear = result["settings"]["methods"]["linear"]
    assert (
        linear["sweep"]["chosen"].keys() == {"RA", "R4M"}
        and linear["default_alpha"] == linear["sweep"]["chosen"]["R4M"]
    )
    report = out.with_suffix(".md").read_text()
    assert "model vs linear per performer" in report and "futures, root_relative" in report
    assert "60 Hz, every frame" in report and "turn test" in report
    content = content_label(result["settings"]["clips"][0])  # its table: "| <content> (1) |"
    assert "by content of the clips" in report and f"| {content} (1) |" in report
    for entry in result["performers"].values():
        for scores in entry["scenarios"].values():
            assert list(scores["model"]["filled_error_cm_by_content"]) == [content]


def test_performer_bones_are_scored_against_the_performers_own(clips, skeleton: Skeleton) -> None:
    """Nothing hidden: the completion is the ground truth, so the bone RMSE against the performer's
    own
    bones is ~0 at every body, while the bones of the data's body are centimetres off."""
    test_clips = [c for c, s in clips if s == "test"]
    mean_pose = np.mean(test_clips[0].joints, axis=0)
    methods = {
        "hold_last": StreamingCompleter(
            skeleton, 20.0, HoldLastFiller(mean_pose), CompletionConfig()
        )
    }
    bodies = performers([1.15], jitter=0.1)
    result = evaluate_performers(methods, test_clips, ["none"], skeleton, bodies, futures_every=0)
    for body in bodies:
        scores = result["performers"][body.name]["scenarios"]["none"]["hold_last"]
        assert scores["bone_rmse_cm"] < 0.01 and scores["passthrough_cm_max"] < 1e-6, body
    canonical = reference_bone_lengths([c.joints for c in test_clips], skeleton.bones)
    taller = perform(test_clips[0], bodies[0], bodies[0].bone_factors(skeleton, 0, 0), skeleton)
    assert bone_length_errors(to_world(taller), skeleton.bones, canonical)["rmse_cm"] > 2.0


def test_a_commanded_clip_has_the_causal_mean_of_its_controls(clips) -> None:
    """``--cmd-vel-window``: each frame's control is the mean of the latest window's controls
    (the frame and the ones before, fewer at the start); poses and root are the clip's."""
    clip = clips[5][0]
    command = commanded(clip, 0.25)  # 5 frames at 20 fps
    np.testing.assert_allclose(command.controls[10], clip.controls[6:11].mean(axis=0), rtol=1e-6)
    np.testing.assert_allclose(command.controls[2], clip.controls[:3].mean(axis=0), rtol=1e-6)
    np.testing.assert_array_equal(command.joints, clip.joints)
    np.testing.assert_array_equal(command.root, clip.root)
    assert np.std(np.diff(command.controls, axis=0)) < np.std(np.diff(clip.controls, axis=0))
    assert commanded(clip, 0.0) is clip


def test_a_command_ahead_is_the_mean_of_the_next_controls(clips) -> None:
    """``--cmd-vel-window --cmd-vel-ahead``: each frame's control is the mean of the controls of
    the window after it (fewer towards the end, the last frame its own); poses are the clip's."""
    clip = clips[5][0]
    command = commanded(clip, 0.25, ahead=True)  # 5 frames at 20 fps
    last = clip.num_frames - 1
    np.testing.assert_allclose(command.controls[10], clip.controls[11:16].mean(axis=0), rtol=1e-6)
    np.testing.assert_allclose(
        command.controls[last - 2], clip.controls[last - 1 :].mean(axis=0), rtol=1e-6
    )
    np.testing.assert_allclose(command.controls[last], clip.controls[last], rtol=1e-6)
    np.testing.assert_array_equal(command.joints, clip.joints)
    one = commanded(clip, 0.05, ahead=True)  # one frame: the next frame's control
    np.testing.assert_allclose(one.controls[:-1], clip.controls[1:], rtol=1e-6)
    assert commanded(clip, 0.0, ahead=True) is clip


def test_performer_scales_positions_and_controls(clips, skeleton: Skeleton) -> None:
    clip = clips[5][0]
    body = Performer(1.15)
    taller = perform(clip, body, body.bone_factors(skeleton, 0, 0), skeleton)
    np.testing.assert_allclose(to_world(taller), 1.15 * to_world(clip), atol=1e-5)
    np.testing.assert_allclose(taller.controls[:, :2], 1.15 * clip.controls[:, :2], rtol=1e-5)
    np.testing.assert_allclose(
        taller.controls[1:], controls_from_root(taller.root, clip.fps)[1:], atol=1e-4
    )
    assert perform(clip, Performer(), np.ones(21), skeleton) is clip
    jittered = Performer(0.85, 0.1)
    factors = jittered.bone_factors(skeleton, 0, 3)
    np.testing.assert_array_equal(factors, jittered.bone_factors(skeleton, 0, 3))  # seeded
    assert not np.allclose(factors, jittered.bone_factors(skeleton, 0, 4))  # per clip
    np.testing.assert_allclose(factors, factors[skeleton.mirror_permutation])  # left = right
    assert np.all((factors[1:] >= 0.85 * 0.9 - 1e-9) & (factors[1:] <= 0.85 * 1.1 + 1e-9))
    bones = bone_lengths(perform(clip, jittered, factors, skeleton).joints, skeleton.bones)
    expected = bone_lengths(clip.joints, skeleton.bones) * factors[[c for c, _ in skeleton.bones]]
    np.testing.assert_allclose(bones, expected, atol=1e-5)
    played = play([c for c, _ in clips[:3]], jittered, skeleton, seed=2)  # clip i: factors (2, i)
    for i, (original, _) in enumerate(clips[:3]):
        again = perform(original, jittered, jittered.bone_factors(skeleton, 2, i), skeleton)
        np.testing.assert_array_equal(played[i].joints, again.joints)


def test_ridge_alphas_are_swept_on_val_streams_inside_the_grid(prepared: Path) -> None:
    """The linear baseline's alphas come from streams of the val split; the optimum of a fixed set
    and of
    random 4-joint sets lies inside the grid, and the repaired ridge's R4M error is sane."""
    data = load_prepared(prepared)
    ridge = fit_ridge(data, ["RA", "R4M"], sweep_clips=0)
    sweep = ridge.sweep
    assert sweep["clips"] == 1 and sweep["grid"] == list(ALPHA_GRID) and not sweep["at_edge"]
    for joint_set, alpha in sweep["chosen"].items():
        assert ALPHA_GRID[0] < alpha < ALPHA_GRID[-1], (joint_set, sweep["errors_cm"][joint_set])
    assert (
        ridge.alphas == {"RA": sweep["chosen"]["RA"]}
        and ridge.default_alpha == sweep["chosen"]["R4M"]
    )
    r4m = sweep["errors_cm"]["R4M"]
    assert min(r4m) < 6.0 and min(r4m) < r4m[0], r4m  # cm; the grid floor is worse
    assert RidgeCompletion.from_dict(json.loads(json.dumps(ridge.to_dict()))).sweep == sweep


def test_with_a_body_reference_the_alphas_are_swept_on_every_scored_body(prepared: Path) -> None:
    """With the body estimate on, each val clip is streamed by every body of ``SWEEP_BODIES``
    (other sizes and proportions), so the alphas are not tuned to the data's own body only; the
    bodies' errors differ from the data's own."""
    from graph_motion_glow_ros.core.body import BodyReference
    from graph_motion_glow_ros.core.stream_setup import SWEEP_BODIES

    data = load_prepared(prepared)
    train = np.concatenate([c.joints for c in data.clips_of("train")])
    reference = BodyReference.from_poses(train, data.skeleton)
    own, bodies = (fit_ridge(data, ["RA"], ref, sweep_clips=0) for ref in (None, reference))
    assert own.sweep["clips"] == 1 and bodies.sweep["clips"] == len(SWEEP_BODIES)
    assert bodies.sweep["errors_cm"]["RA"] != own.sweep["errors_cm"]["RA"]
    # the sweep streams with the evaluation's completion settings, not the defaults
    unfitted = fit_ridge(
        data, ["RA"], reference, sweep_clips=0, completion=CompletionConfig(bone_fit=False)
    )
    assert unfitted.sweep["errors_cm"]["RA"] != bodies.sweep["errors_cm"]["RA"]


def test_stored_ridge_alphas_replace_the_sweep(tmp_path: Path, prepared: Path) -> None:
    stored = tmp_path / "alphas.yaml"
    stored.write_text("alphas: {RA: 0.1, LL: 0.001}\ndefault_alpha: 0.01\n")
    loaded = evaluate.stored_alphas(stored)
    ridge = fit_ridge(load_prepared(prepared), ["RA"], stored=loaded)
    assert ridge.alphas == {"RA": 0.1, "LL": 0.001} and ridge.default_alpha == 0.01
    assert ridge.missing_sets["LL"] == (2, 3, 4) and ridge.sweep == {"from": str(stored)}
    result = tmp_path / "stream.json"  # an earlier result: its settings.methods.linear
    result.write_text(json.dumps({"settings": {"methods": {"linear": ridge.to_dict()}}}))
    assert evaluate.stored_alphas(result)["alphas"] == {"RA": 0.1, "LL": 0.001}
    (tmp_path / "bad.yaml").write_text("alphas: 3\n")
    with pytest.raises(evaluate.EvaluationError, match="bad.yaml"):
        evaluate.stored_alphas(tmp_path / "bad.yaml")
    shipped = evaluate.stored_alphas(
        Path(__file__).resolve().parents[1] / "config" / "ridge_alphas.yaml"
    )
    assert not shipped["sweep"]["at_edge"] and set(shipped["sweep"]["chosen"]) == {
        "RA",
        "LL",
        "RA+LL",
        "R4M",
    }


def test_the_baselines_futures_hold_their_pose_without_the_foot_lock(prepared: Path) -> None:
    """The lock is made for walking samples: on a held pose carried along the commanded path it
    would hold the heels while the root moves on, a weaker baseline than the held pose."""
    from graph_motion_glow_ros.core.completion import CompletionConfig
    from graph_motion_glow_ros.core.dataset import load_prepared
    from graph_motion_glow_ros.core.stream_setup import build_stream_methods

    methods, _ = build_stream_methods(
        load_prepared(prepared), CompletionConfig(foot_lock=True), {}, sweep_clips=1
    )
    assert {"hold_last", "const_velocity", "linear", "linear_adapted"} <= set(methods)
    assert not any(method.config.foot_lock for method in methods.values())
    off = CompletionConfig(expert_adaptation_update_frames=0)
    assert (
        "linear_adapted"
        not in build_stream_methods(load_prepared(prepared), off, {}, sweep_clips=1)[0]
    )
