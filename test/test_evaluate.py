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
from graph_motion_glow_ros.core.baselines import RidgeCompletion
from graph_motion_glow_ros.core.checkpoint import LoadedModel, make_payload, save_atomic
from graph_motion_glow_ros.core.completion import CompletionConfig, StreamingCompleter
from graph_motion_glow_ros.core.dataset import Standardiser, augment, save_prepared
from graph_motion_glow_ros.core.masking import joint_set_indices
from graph_motion_glow_ros.core.metrics import footstep_statistics, horizontal_speeds
from graph_motion_glow_ros.core.model import ModelConfig, MotionFlow
from graph_motion_glow_ros.core.representation import Clip, to_world
from graph_motion_glow_ros.core.skeleton import Skeleton
from graph_motion_glow_ros.core.stream_eval import HoldLastFiller, LinearFiller, evaluate_streams
from graph_motion_glow_ros.prepare_data import convert_bvh_file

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
TINY = dict(num_steps=2, lstm_hidden=16, lstm_layers=1, gcn_hidden=4, history_hidden=4, history_layers=1,
            history_features=8, graph_scales=1, temporal_kernel=3)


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
    save_prepared(path, [c for c, _ in clips], skeleton, {"test": True}, splits=[s for _, s in clips])
    return path


@pytest.fixture(scope="module")
def standardiser(clips, skeleton: Skeleton) -> Standardiser:
    return Standardiser.fit(augment([c for c, s in clips if s == "train"], skeleton))


def tiny_checkpoint(path: Path, variant: str, skeleton: Skeleton, standardiser: Standardiser, seed: int = 0,
                    **overrides) -> Path:
    torch.manual_seed(seed)
    model = MotionFlow(ModelConfig(variant=variant, **{**TINY, **overrides}), skeleton.parents, skeleton.centre)
    save_atomic(make_payload(model, skeleton, standardiser, preset="tiny", data_hash="test", fps=20.0), path)
    return path


@pytest.fixture(scope="module")
def checkpoints(tmp_path_factory: pytest.TempPathFactory, skeleton: Skeleton, standardiser: Standardiser) -> dict:
    folder = tmp_path_factory.mktemp("models")
    return {
        "mg": tiny_checkpoint(folder / "mg.pt", "mg", skeleton, standardiser),
        "smg": tiny_checkpoint(folder / "smg.pt", "smg", skeleton, standardiser, mask_aware=True),
        "stmg": tiny_checkpoint(folder / "stmg.pt", "stmg", skeleton, standardiser, condition_on_current=True),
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
    np.testing.assert_array_equal(per_clip, [1, 3, 2])  # 110 frames per crop everywhere: disjoint crops
    for clip in (1, 2):
        starts = np.sort(plan.starts[plan.clip_indices == clip])
        assert starts[0] == 0 and starts[-1] == lengths[clip] - 110 and np.all(np.diff(starts) >= 110)
    assert "only 3 clips" in plan.note and plan.max_crops_per_clip == 3
    again = paper_eval.plan_crops(lengths, 6, 110, np.random.default_rng(0))
    np.testing.assert_array_equal(again.starts, plan.starts)
    with pytest.raises(ValueError, match="110 frames"):
        paper_eval.plan_crops([50, 60], 2, 110, np.random.default_rng(0))


def test_world_path_of_ground_truth_matches_the_clip(clips) -> None:
    clip = clips[5][0]
    plan = paper_eval.CropPlan(np.array([0]), np.array([37]), 1, 1, "")
    data = paper_eval.crop_sequences([clip], plan, 110)
    world = paper_eval.world_path(data.joints[:, 10:], data.controls[:, 10:], data.root[:, 10], clip.fps)
    np.testing.assert_allclose(world[0], to_world(clip)[47:147], atol=1e-4)


class OracleFlow(torch.nn.Module):
    """A stand-in flow that 'generates' the ground truth (found by its controls) and checks its inputs."""

    def __init__(self, poses: torch.Tensor, controls: torch.Tensor, config: ModelConfig) -> None:
        super().__init__()
        self.poses, self.controls, self.config = poses, controls, config
        self.anchor = torch.nn.Parameter(torch.zeros(1))
        self.calls = 0

    def _truth(self, seed: torch.Tensor, mask: torch.Tensor, controls: torch.Tensor) -> torch.Tensor:
        assert (seed[~mask] == 0).all(), "missing markers must be zeroed in standardised space"
        distance = (controls[:, None] - self.controls[None]).abs().flatten(2).amax(dim=2)
        return self.poses[distance.argmin(dim=1)]

    def generate(self, seed, mask, controls, temperature, generator):  # noqa: ANN001 - MotionFlow API
        self.calls += 1
        return self._truth(seed, mask, controls)[:, 10:]

    def reconstruct_history(self, seed, mask, controls, reversed_controls, temperature, generator):  # noqa: ANN001
        self.calls += 1
        assert reversed_controls.shape == controls.shape
        truth = self._truth(seed, mask, controls)
        return torch.where(mask[..., None], seed, truth[:, :10]), truth[:, 10:]


def test_oracle_model_scores_exactly_the_ground_truth(clips, skeleton: Skeleton, standardiser: Standardiser) -> None:
    test_clips = [c for c, s in clips if s == "test"]
    plan = paper_eval.plan_crops([c.num_frames for c in test_clips], 8, 110, np.random.default_rng(3))
    data = paper_eval.crop_sequences(test_clips, plan, 110)
    oracle = OracleFlow(
        torch.as_tensor(standardiser.normalise_poses(data.joints), dtype=torch.float32),
        torch.as_tensor(standardiser.normalise_controls(data.controls), dtype=torch.float32),
        ModelConfig(variant="mg", **TINY),
    )
    loaded = LoadedModel(oracle, skeleton, standardiser, {"variant": "oracle"}, Path("oracle.pt"))
    result = paper_eval.paper_evaluation({"oracle": loaded}, test_clips, skeleton, sequences=8, seed=3,
                                         batch_size=5)
    assert oracle.calls == 2 * 5  # two batches per setting
    truth = result["ground_truth"]
    world = np.stack([to_world(test_clips[c])[s + 10: s + 110] for c, s in zip(plan.clip_indices, plan.starts)])
    direct = footstep_statistics([horizontal_speeds(w[:, list(skeleton.heels)], 20.0) for w in world], 20.0)
    assert truth["footsteps"]["f_est"] == pytest.approx(direct["f_est"])
    assert truth["footsteps"]["v_tol95"] == pytest.approx(direct["v_tol95"])
    assert truth["bone_lengths"]["rmse_cm"] < 0.2  # retargeted data: bones are rigid
    for setting, condition in result["models"]["oracle"]["conditions"].items():
        for key in ("f_est", "v_tol95", "step_duration_mean_s", "step_duration_std_s"):
            assert condition["footsteps"][key] == pytest.approx(truth["footsteps"][key], abs=1e-6), (setting, key)
        assert condition["generation_bone_lengths"]["rmse_cm"] == pytest.approx(
            truth["bone_lengths"]["rmse_cm"], abs=1e-3)
        if setting == "none":
            assert condition["reconstruction_bone_lengths"] is None
        else:
            assert condition["reconstruction_filled_error_cm"]["mean_cm"] < 1e-4
            assert condition["reconstruction_filled_error_cm"]["count"] > 0
    np.testing.assert_allclose(result["footstep_curves"]["oracle"]["RA"], result["footstep_curves"]["ground_truth"])


def test_paper_cli_with_three_tiny_models(tmp_path: Path, prepared: Path, checkpoints: dict) -> None:
    def run(out: Path, *extra: str) -> dict:
        models = [str(checkpoints[k]) for k in ("mg", "smg", "stmg")]
        argv = ["paper", "--data", str(prepared), "--checkpoints", *models, "--json", str(out), "--sequences", "6",
                "--quiet", *extra]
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
        assert ra["generation_bone_lengths"]["rmse_cm"] > 0 and ra["reconstruction_bone_lengths"]["rmse_cm"] > 0
    report = out.with_suffix(".md").read_text()
    assert "Table I" in report and "Table II" in report and "| STMG | R4M |" in report
    plots = sorted(p.name for p in (tmp_path / "plots").iterdir())
    assert plots == sorted(f"footsteps_{s.replace('+', '_')}.png" for s in paper_eval.PAPER_SETTINGS)
    assert run(tmp_path / "again.json")["models"] == result["models"]  # deterministic with --seed


def test_paper_cli_reports_bad_checkpoint(tmp_path: Path, prepared: Path) -> None:
    broken = tmp_path / "broken.pt"
    broken.write_bytes(b"not a checkpoint")
    code = evaluate.main(["paper", "--data", str(prepared), "--checkpoints", str(broken), "--json",
                          str(tmp_path / "x.json")])
    assert code == 2


# ----------------------------------------------------------------------------- streaming protocol


def test_streamed_baselines_equal_offline_baselines(clips, skeleton: Skeleton) -> None:
    """With LL hidden the hips and shoulders stay visible, so the completer's causal root frame is the
    clip's own: the streamed baselines must reproduce the offline ones exactly."""
    train = np.concatenate([c.joints for c, s in clips if s == "train"])
    ridge = RidgeCompletion.fit(train, skeleton.missing_sets, alpha=1e-3)
    mean_pose = ridge.mean.reshape(-1, 3)
    config = CompletionConfig(num_futures=2, horizon=5)
    methods = {"hold_last": StreamingCompleter(skeleton, 20.0, HoldLastFiller(mean_pose), config),
               "linear": StreamingCompleter(skeleton, 20.0, LinearFiller(ridge, mean_pose), config)}
    test_clips = [c for c, s in clips if s == "test"]
    result = evaluate_streams(methods, test_clips, ["LL"], skeleton, futures_every=4, warmup=10)
    scores = result["scenarios"]["LL"]
    missing = joint_set_indices("LL", skeleton)
    truth = np.concatenate([c.joints[10:] for c in test_clips]).astype(np.float64)
    mask = np.ones(truth.shape[:2], dtype=bool)
    mask[:, missing] = False
    hold = np.linalg.norm(mean_pose[missing] - truth[:, missing], axis=-1) * 100
    linear = np.linalg.norm(ridge.predict(truth, mask)[:, missing] - truth[:, missing], axis=-1) * 100
    assert scores["hold_last"]["filled_error_cm_mean"] == pytest.approx(hold.mean(), rel=1e-5)
    assert scores["linear"]["filled_error_cm_mean"] == pytest.approx(linear.mean(), rel=1e-5)
    assert scores["linear"]["filled_error_cm_p95"] == pytest.approx(np.percentile(linear, 95), rel=1e-5)
    assert scores["linear"]["filled_error_cm_mean"] < 0.5 * scores["hold_last"]["filled_error_cm_mean"]
    assert scores["hold_last"]["filled_joints"] == truth.shape[0] * 3
    assert scores["linear"]["passthrough_cm_max"] < 1e-9
    assert scores["linear"]["future_ticks"] > 0 and scores["linear"]["ade_cm"] > 0


def test_stream_cli_json_shape(tmp_path: Path, prepared: Path, checkpoints: dict) -> None:
    out = tmp_path / "stream.json"
    code = evaluate.main(["stream", "--data", str(prepared), "--checkpoint", str(checkpoints["stmg"]),
                          "--mg-checkpoint", str(checkpoints["mg"]), "--split", "test", "--scenarios", "RA",
                          "R4M/bursts", "--clips", "1", "--futures-every", "10", "--json", str(out), "--quiet"])
    assert code == 0
    result = json.loads(out.read_text())
    assert list(result["scenarios"]) == ["RA", "R4M/bursts"]
    for scores in result["scenarios"].values():
        assert set(scores) == {"model", "mg", "hold_last", "const_velocity", "linear"}
        for method in scores.values():
            for key in ("filled_error_cm_mean", "filled_error_cm_p95", "bone_rmse_cm", "ade_cm", "fde_cm"):
                assert np.isfinite(method[key]), key
            assert method["passthrough_cm_max"] < 1e-6
    calibration = result["calibration"]["model"]
    assert set(calibration) == {"RA", "R4M/bursts", "all"} and 0 <= calibration["all"]["within_1sigma"] <= 1
    assert len(result["settings"]["clips"]) == 1 and result["settings"]["methods"]["model"]["condition_on_current"]
