"""The offline trainer: the ``train`` CLI, checkpoints, exact resume, distributed training, bad
input, export.

Every run trains a tiny model (``TINY_MODEL``) for a few steps on six real Bandai clips, four in
the train split and two in the val split, with a tiny training YAML (``TINY_TRAINING``).
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import shutil
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml
from model_fixtures import bandai_clip_path

from graph_motion_glow_ros import evaluate, train
from graph_motion_glow_ros.core import checkpoint
from graph_motion_glow_ros.core.baselines import RidgeCompletion
from graph_motion_glow_ros.core.checkpoint import load_model, read_payload, save_atomic
from graph_motion_glow_ros.core.clips import convert_bvh_file
from graph_motion_glow_ros.core.dataset import Standardiser, augment, load_prepared, save_prepared
from graph_motion_glow_ros.core.expert_correction import (
    CorrectedLinearExpert,
    stored_linear_expert,
)
from graph_motion_glow_ros.core.future_control import stored_future_control
from graph_motion_glow_ros.core.optimisation import learning_rate
from graph_motion_glow_ros.core.skeleton import Skeleton
from graph_motion_glow_ros.core.train_config import TrainConfig
from graph_motion_glow_ros.core.training import Trainer, compare_runs

REPO = Path(__file__).resolve().parents[1]
CLIPS = {  # clip -> split: both splits hold walking, running and turning
    "dataset-2_walk_active_001": "train",
    "dataset-2_run_normal_001": "train",
    "dataset-2_walk-turn-left_active_001": "train",
    "dataset-2_walk_normal_001": "train",
    "dataset-2_walk-turn-right_active_001": "val",
    "dataset-2_run_active_001": "val",
}
TINY_TRAINING = {
    "batch_size": 8,  # even: the two distributed ranks get equal halves
    "window_frames": 16,
    "window_stride": 8,
    # every run here stays in the warm-up: the rate does not depend on --steps
    "warmup_steps": 100,
    "validate_every": 2,
    "checkpoint_every": 2,
    "validation_windows": 16,
}
TINY_MODEL = {
    "num_steps": 2,
    "lstm_hidden": 16,
    "lstm_layers": 1,
    "gcn_hidden": 4,
    "history_hidden": 4,
    "history_layers": 1,
    "history_features": 8,
    "graph_scales": 1,
    "temporal_kernel": 3,
}
MODEL_ARGS = [
    arg for key, value in TINY_MODEL.items() for arg in ("--model-set", f"{key}={value}")
]


@pytest.fixture(scope="module")
def workdir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("training")


@pytest.fixture(scope="module")
def skeleton() -> Skeleton:
    return Skeleton.load()


@pytest.fixture(scope="module")
def data_file(workdir: Path, skeleton: Skeleton) -> Path:
    """Prepared npz of the six real clips with explicit splits."""
    paths = [bandai_clip_path(name) for name in CLIPS]
    missing = [p for p in paths if not p.is_file()]
    if missing:
        pytest.skip(f"shared mocap clips not found: {missing}")
    clips = [convert_bvh_file(p, skeleton) for p in paths]
    path = workdir / "data.npz"
    save_prepared(
        path,
        clips,
        skeleton,
        {"source": "bandai-namco-locomotion (CC BY-NC 4.0)"},
        splits=list(CLIPS.values()),
    )
    return path


@pytest.fixture(scope="module")
def other_data_file(workdir: Path, data_file: Path, skeleton: Skeleton) -> Path:
    """The same clips with the splits of the first and the last clip swapped: other data."""
    prepared = load_prepared(data_file)
    splits = list(prepared.splits)
    splits[0], splits[-1] = splits[-1], splits[0]
    path = workdir / "other.npz"
    save_prepared(path, prepared.clips, skeleton, prepared.source, splits=splits)
    return path


@pytest.fixture(scope="module")
def train_yaml(workdir: Path) -> Path:
    path = workdir / "train.yaml"
    path.write_text(yaml.safe_dump(TINY_TRAINING))
    return path


def tiny_stmg(data_file: Path, out: Path, config: TrainConfig) -> Trainer:
    """A trainer of the tiny STMG on ``data_file`` writing to ``out``."""
    return Trainer(data_file, out, "stmg", "realtime", config, model_overrides=dict(TINY_MODEL))


@pytest.fixture(autouse=True)
def keep_torch_threads():
    """``train --threads 1`` sets the process-wide thread count;
    give the rest of the session its own back."""
    threads = torch.get_num_threads()
    yield
    torch.set_num_threads(threads)


def train_args(data: Path, out: Path, config: Path, *extra: str) -> list[str]:
    return [
        "--data",
        str(data),
        "--out",
        str(out),
        "--config",
        str(config),
        "--threads",
        "1",
        "--quiet",
        *MODEL_ARGS,
        *extra,
    ]


def run_train(data: Path, out: Path, config: Path, *extra: str) -> int:
    return train.main(train_args(data, out, config, *extra))


def assert_same_tensors(first: dict[str, torch.Tensor], second: dict[str, torch.Tensor]) -> None:
    assert first.keys() == second.keys()
    for key in first:
        assert torch.equal(first[key], second[key]), key


def recorded_losses(payload: dict) -> dict[int, tuple[float, float]]:
    """step -> (train NLL, validation NLL) of every validation pass of a run."""
    return {entry["step"]: (entry["train_nll"], entry["val_nll"]) for entry in payload["history"]}


def optimiser_tensors(payload: dict) -> dict[str, torch.Tensor]:
    return {
        f"{index}.{name}": value
        for index, state in payload["optimiser"]["state"].items()
        for name, value in state.items()
    }


# --------------------------------------------------------------------------- CLI runs and
# checkpoints


@pytest.mark.parametrize("variant", ["stmg", "smg", "mg"])
def test_cli_run_writes_self_contained_checkpoints(
    variant, data_file, train_yaml, tmp_path
) -> None:
    out = tmp_path / variant
    assert run_train(data_file, out, train_yaml, "--variant", variant, "--steps", "4") == 0
    assert {"latest.pt", "best.pt", "summary.json"} <= {p.name for p in out.iterdir()}
    assert not list(out.glob(".*.tmp")), "temporary checkpoint files left behind"

    summary = json.loads((out / "summary.json").read_text())
    assert summary["step"] == 4 and summary["variant"] == variant
    assert math.isfinite(summary["train_nll"]) and math.isfinite(summary["val_nll"])
    assert summary["frames_per_s"] > 0
    assert summary["best_val_nll"] <= summary["val_nll"]

    data_hash = hashlib.sha256(data_file.read_bytes()).hexdigest()
    loaded = load_model(out / "latest.pt")
    payload = loaded.payload
    assert payload["variant"] == variant and payload["preset"] == "realtime"
    assert payload["data_hash"] == data_hash == summary["data_hash"]
    assert payload["code_version"] and payload["fps"] == 20.0 and payload["step"] == 4
    assert [entry["step"] for entry in payload["history"]] == [2, 4]
    assert (
        loaded.model.config.variant == variant
        and loaded.model.config.num_steps == TINY_MODEL["num_steps"]
    )
    assert loaded.model.config.lstm_hidden == TINY_MODEL["lstm_hidden"]
    assert loaded.skeleton.to_dict() == Skeleton.load().to_dict()
    # The standardiser is the one of the augmented train split (mirror + time reversal), nothing
    # else.
    prepared = load_prepared(data_file)
    expected = Standardiser.fit(augment(prepared.clips_of("train"), prepared.skeleton))
    np.testing.assert_allclose(loaded.standardiser.pose_mean, expected.pose_mean, atol=1e-6)
    np.testing.assert_allclose(loaded.standardiser.pose_std, expected.pose_std, atol=1e-6)
    np.testing.assert_allclose(loaded.standardiser.control_std, expected.control_std, atol=1e-6)
    # The file holds the trained model: resumed from it, the trainer's validation gives the
    # recorded NLL.
    resumed = Trainer(
        data_file, out, variant, "realtime", TrainConfig.load(train_yaml), resume=True
    )
    assert resumed.step == 4 and resumed.validate() == pytest.approx(
        payload["history"][-1]["val_nll"], rel=1e-6
    )
    best = read_payload(out / "best.pt")
    assert best["step"] in (2, 4) and best["data_hash"] == data_hash


@pytest.mark.parametrize("flag", ["--mask-aware", "--condition-on-current"])
def test_mask_aware_and_current_frame_runs(flag, data_file, train_yaml, tmp_path) -> None:
    assert run_train(data_file, tmp_path, train_yaml, flag, "--steps", "2") == 0
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert math.isfinite(summary["val_nll"]) and math.isfinite(summary["train_nll"])
    config = load_model(tmp_path / "latest.pt").model.config
    assert config.mask_aware  # --condition-on-current implies mask-aware histories
    assert config.condition_on_current == (flag == "--condition-on-current")
    assert summary["mask_aware"] and summary["condition_on_current"] == config.condition_on_current


def test_seed_sets_the_initial_weights(data_file, train_yaml, tmp_path) -> None:
    """--seed decides the initialisation: equal seeds give equal models in one process,
    another seed not."""
    states = []
    for name, seed in (("a", "0"), ("b", "0"), ("c", "1")):
        assert (
            run_train(data_file, tmp_path / name, train_yaml, "--steps", "0", "--seed", seed) == 0
        )
        states.append(read_payload(tmp_path / name / "latest.pt")["model_state"])
    assert_same_tensors(states[0], states[1])
    # random init only: no data-dependent part
    recurrent = "steps.0.coupling.network.lstm.weight_hh_l0"
    assert not torch.equal(states[0][recurrent], states[2][recurrent])


# --------------------------------------------------------------------------- resume


def test_resume_continues_exactly(data_file, train_yaml, tmp_path) -> None:
    """6 steps straight == 3 steps, then --resume to 6: parameters,
    Adam moments and recorded losses."""
    assert run_train(data_file, tmp_path / "a", train_yaml, "--steps", "6") == 0
    assert run_train(data_file, tmp_path / "b", train_yaml, "--steps", "3") == 0
    assert read_payload(tmp_path / "b" / "latest.pt")["step"] == 3
    assert run_train(data_file, tmp_path / "b", train_yaml, "--steps", "6", "--resume") == 0
    straight, resumed = (read_payload(tmp_path / name / "latest.pt") for name in ("a", "b"))
    assert straight["step"] == resumed["step"] == 6
    assert_same_tensors(straight["model_state"], resumed["model_state"])
    assert_same_tensors(optimiser_tensors(straight), optimiser_tensors(resumed))
    losses, resumed_losses = recorded_losses(straight), recorded_losses(resumed)
    # 3: the end of the first run
    assert sorted(losses) == [2, 4, 6] and sorted(resumed_losses) == [2, 3, 4, 6]
    assert all(losses[step] == resumed_losses[step] for step in (2, 4, 6))


class Killed(Exception):
    """Stands for the process being killed."""


def test_resume_after_a_kill_follows_the_cosine_schedule(
    data_file, workdir, tmp_path, monkeypatch
) -> None:
    """A run killed after its step-2 checkpoint and resumed with the same --steps equals the
    unbroken run, with the cosine decay active (the learning rate depends on --steps, which the
    resumed run repeats)."""
    config = workdir / "cosine.yaml"
    config.write_text(yaml.safe_dump({**TINY_TRAINING, "warmup_steps": 1, "learning_rate": 5e-3}))
    assert run_train(data_file, tmp_path / "a", config, "--steps", "6") == 0

    save = train.Trainer.save

    def save_until_step_2(self, name="latest.pt"):
        if self.step > 2:
            raise Killed
        return save(self, name)

    monkeypatch.setattr(train.Trainer, "save", save_until_step_2)
    with pytest.raises(Killed):
        run_train(data_file, tmp_path / "b", config, "--steps", "6")
    monkeypatch.setattr(train.Trainer, "save", save)
    assert read_payload(tmp_path / "b" / "latest.pt")["step"] == 2
    assert run_train(data_file, tmp_path / "b", config, "--steps", "6", "--resume") == 0
    straight, resumed = (read_payload(tmp_path / name / "latest.pt") for name in ("a", "b"))
    assert_same_tensors(straight["model_state"], resumed["model_state"])
    assert recorded_losses(straight) == recorded_losses(resumed)


# --------------------------------------------------------------------------- distributed


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def test_distributed_matches_single_process(data_file, train_yaml, tmp_path) -> None:
    """torchrun, 2 CPU ranks (gloo), 3 steps == one process with the same global batch of 8.

    Each rank's loss is the mean over its 4 windows and DDP averages the gradients, so the
    gradients are the single-process ones up to float32 summation order (~1e-6 relative after 3
    steps): Adam's moments must agree to 1e-3 relative, while other windows, noise or masks change
    them by O(1). The parameters need one more allowance: at step 0 the ActNorm biases and the
    zero-initialised coupling outputs have an analytically zero gradient (ActNorm was just
    initialised on that very batch), so their rounding noise decides the sign of Adam's first
    update, +-lr_0, in either run: parameters agree to 2 lr_0 (+1e-6) absolute, while a different
    initialisation moves them by O(0.1).
    """
    args = train_args(data_file, tmp_path / "ddp", train_yaml, "--steps", "3", "--device", "cpu")
    env = {
        **os.environ,
        "OMP_NUM_THREADS": "1",
        "PYTHONPATH": os.pathsep.join(filter(None, [str(REPO), os.environ.get("PYTHONPATH")])),
    }
    command = [
        sys.executable,
        "-m",
        "torch.distributed.run",
        "--nnodes",
        "1",
        "--nproc-per-node",
        "2",
        "--master-addr",
        "127.0.0.1",
        "--master-port",
        str(free_port()),
        "-m",
        "graph_motion_glow_ros.train",
        *args,
    ]
    result = subprocess.run(
        command, env=env, cwd=REPO, capture_output=True, text=True, timeout=180
    )
    assert result.returncode == 0, result.stderr[-3000:]
    assert (
        run_train(data_file, tmp_path / "single", train_yaml, "--steps", "3", "--device", "cpu")
        == 0
    )
    distributed, single = (
        read_payload(tmp_path / name / "latest.pt") for name in ("ddp", "single")
    )
    assert distributed["step"] == single["step"] == 3

    moments, single_moments = optimiser_tensors(distributed), optimiser_tensors(single)
    assert moments.keys() == single_moments.keys()
    for key, expected in single_moments.items():
        scale = float(expected.abs().max())
        torch.testing.assert_close(moments[key], expected, rtol=1e-3, atol=1e-3 * scale, msg=key)
    first_rate = learning_rate(TrainConfig(**TINY_TRAINING), 0, 3)
    for key, expected in single["model_state"].items():
        torch.testing.assert_close(
            distributed["model_state"][key],
            expected,
            rtol=1e-5,
            atol=2 * first_rate + 1e-6,
            msg=key,
        )
    summary = json.loads((tmp_path / "ddp" / "summary.json").read_text())
    assert summary["train_nll"] == pytest.approx(single["history"][-1]["train_nll"], rel=1e-5)
    assert summary["val_nll"] == pytest.approx(single["history"][-1]["val_nll"], rel=1e-5)


# --------------------------------------------------------------------------- bad input


def error_lines(capsys: pytest.CaptureFixture) -> list[str]:
    err = capsys.readouterr().err
    assert "Traceback" not in err
    return [line for line in err.splitlines() if line.strip()]


def test_missing_data_file_is_one_clear_error(train_yaml, tmp_path) -> None:
    """The real command line: exit code 2, one error line naming the file, no traceback."""
    missing = tmp_path / "nowhere.npz"
    result = subprocess.run(
        [
            sys.executable,
            "-m",
            "graph_motion_glow_ros.train",
            *train_args(missing, tmp_path / "run", train_yaml),
        ],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert result.returncode == 2
    assert "Traceback" not in result.stderr
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert (
        len(lines) == 1 and lines[0].startswith("train: error: ") and str(missing) in lines[0]
    ), lines
    assert "not found" in lines[0]


@pytest.mark.parametrize("damage", ["garbage", "truncated"])
def test_corrupt_data_file_is_one_clear_error(
    damage, data_file, train_yaml, tmp_path, capsys
) -> None:
    corrupt = tmp_path / "corrupt.npz"
    content = data_file.read_bytes()
    corrupt.write_bytes(
        b"not an npz file" * 10 if damage == "garbage" else content[: len(content) // 2]
    )
    assert run_train(corrupt, tmp_path / "run", train_yaml, "--steps", "1") == 2
    lines = error_lines(capsys)
    assert (
        len(lines) == 1 and lines[0].startswith("train: error: ") and str(corrupt) in lines[0]
    ), lines
    assert not (tmp_path / "run" / "latest.pt").exists()


@pytest.fixture(scope="module")
def stmg_run(data_file, train_yaml, workdir) -> Path:
    """Output folder of a finished 2-step STMG run (shared, read-only for the tests below)."""
    out = workdir / "stmg_run"
    assert run_train(data_file, out, train_yaml, "--steps", "2") == 0
    return out


@pytest.mark.parametrize("mismatch", ["data", "variant", "corrupt"])
def test_resume_against_an_incompatible_checkpoint(
    mismatch, stmg_run, data_file, other_data_file, train_yaml, tmp_path, capsys
) -> None:
    out = tmp_path / "run"
    shutil.copytree(stmg_run, out)
    before = (out / "latest.pt").read_bytes()
    data, extra = data_file, ["--variant", "stmg"]
    if mismatch == "data":
        data = other_data_file
    elif mismatch == "variant":
        extra = ["--variant", "mg"]
    else:
        (out / "latest.pt").write_bytes(before[: len(before) // 3])
        before = (out / "latest.pt").read_bytes()
    capsys.readouterr()
    assert run_train(data, out, train_yaml, "--steps", "4", "--resume", *extra) == 2
    lines = error_lines(capsys)
    assert (
        len(lines) == 1
        and lines[0].startswith("train: error: ")
        and str(out / "latest.pt") in lines[0]
    ), lines
    assert {"data": "other data", "variant": "stmg", "corrupt": "not a readable checkpoint"}[
        mismatch
    ] in lines[0]
    assert (out / "latest.pt").read_bytes() == before, (
        "a refused resume must not touch the checkpoint"
    )


def test_warm_start_takes_every_fitting_tensor(
    stmg_run, data_file, train_yaml, tmp_path, capsys
) -> None:
    """A model with one encoder layer fewer starts from a trained one: every tensor it shares is
    copied, the dropped layer is simply not there; a model that shares nothing is refused
    clearly."""
    assert (
        run_train(
            data_file,
            tmp_path / "two",
            train_yaml,
            "--model-set",
            "history_layers=2",
            "--steps",
            "1",
        )
        == 0
    )
    source = torch.load(tmp_path / "two" / "best.pt", weights_only=False)["model_state"]
    out = tmp_path / "warm"
    args = [
        "--init-from",
        str(tmp_path / "two" / "best.pt"),
        "--model-set",
        "history_layers=1",
        "--steps",
        "0",
    ]
    assert run_train(data_file, out, train_yaml, *args) == 0
    warm = torch.load(out / "latest.pt", weights_only=False)["model_state"]
    assert not any(name.startswith("encoder.layers.1.") for name in warm)
    assert any(name.startswith("encoder.layers.1.") for name in source)
    for name, value in warm.items():
        assert torch.equal(value, source[name]), name
    capsys.readouterr()
    assert (
        run_train(
            data_file,
            tmp_path / "mg",
            train_yaml,
            "--variant",
            "mg",
            "--init-from",
            str(stmg_run / "best.pt"),
            "--model-set",
            "lstm_hidden=5",
            "--model-set",
            "num_steps=1",
            "--steps",
            "0",
        )
        == 2
    )
    lines = error_lines(capsys)
    assert len(lines) == 1 and "no tensor of it fits this model" in lines[0], lines


# --------------------------------------------------------------------------- run comparison


def test_compare_runs_at_equal_steps_and_equal_wall_time() -> None:
    # 8 min
    fast = [{"step": s, "val_nll": -s / 100, "minutes": s / 100} for s in (200, 400, 600, 800)]
    slow = [{"step": s, "val_nll": -s / 50, "minutes": s / 40} for s in (200, 400)]  # 10 min
    result = compare_runs(
        {"MG": {"history": fast, "params": 10}, "STMG": {"history": slow, "params": 9}}
    )
    assert result["common_step"] == 400 and result["common_minutes"] == 8.0
    mg, stmg = result["runs"]["MG"], result["runs"]["STMG"]
    assert mg["val_nll_at_common_step"] == -4.0 and stmg["val_nll_at_common_step"] == -8.0
    assert mg["val_nll_at_common_minutes"] == -8.0  # step 800, at 8 min
    assert stmg["val_nll_at_common_minutes"] == -4.0  # step 200 (5 min); step 400 came at 10 min
    assert mg["best_val_nll"] == -8.0 and stmg["steps"] == 400 and stmg["params"] == 9
    with pytest.raises(ValueError, match="validation entry"):
        compare_runs({"empty": {"history": []}})


def test_evaluate_training_reads_run_folders(stmg_run: Path, tmp_path: Path) -> None:
    out, table = tmp_path / "nll.json", tmp_path / "nll.md"
    assert (
        evaluate.main(
            [
                "training",
                "--runs",
                str(stmg_run),
                "--labels",
                "STMG",
                "--json",
                str(out),
                "--markdown",
                str(table),
            ]
        )
        == 0
    )
    run = json.loads(out.read_text())["runs"]["STMG"]
    assert run["steps"] == 2 and run["variant"] == "stmg" and run["params"] > 0
    assert math.isfinite(run["best_val_nll"]) and run["run"] == str(stmg_run)
    assert table.read_text().startswith("| run | params |") and "| STMG |" in table.read_text()
    # no latest.pt
    assert evaluate.main(["training", "--runs", str(tmp_path), "--json", str(out)]) == 2


# --------------------------------------------------------------------------- atomic checkpoints


@pytest.mark.parametrize(
    "failure", [OSError("disk full"), KeyboardInterrupt()], ids=["oserror", "interrupt"]
)
def test_save_atomic_never_leaves_a_partial_file(failure, tmp_path, monkeypatch) -> None:
    target = tmp_path / "latest.pt"
    save_atomic({"step": 1, "weights": torch.arange(10.0)}, target)
    before = target.read_bytes()

    def failing_save(obj, handle, *args, **kwargs):
        handle.write(b"half a checkpoint")
        raise failure

    monkeypatch.setattr(checkpoint.torch, "save", failing_save)
    with pytest.raises(type(failure)):
        save_atomic({"step": 2, "weights": torch.zeros(10)}, target)
    assert target.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["latest.pt"]
    monkeypatch.undo()
    assert torch.load(target, weights_only=False)["step"] == 1
    save_atomic({"step": 3}, target)
    assert torch.load(target, weights_only=False)["step"] == 3
    assert sorted(p.name for p in tmp_path.iterdir()) == ["latest.pt"]


# --------------------------------------------------------------------------- export


def test_export_is_small_and_inference_only(stmg_run, data_file, tmp_path) -> None:
    exported_path = tmp_path / "exported.pt"
    assert (
        train.main(
            [
                "--data",
                str(data_file),
                "--export-from",
                str(stmg_run / "latest.pt"),
                "--export-to",
                str(exported_path),
            ]
        )
        == 0
    )
    source = read_payload(stmg_run / "latest.pt")
    exported = load_model(exported_path)
    payload = exported.payload
    assert "optimiser" not in payload and "history" not in payload
    # The linear baseline rides along, fitted on the train split only.
    ridge = RidgeCompletion.from_dict(payload["ridge"])
    train_joints = np.concatenate(
        [clip.joints for clip in load_prepared(data_file).clips_of("train")]
    )
    np.testing.assert_allclose(
        ridge.mean, train_joints.reshape(len(train_joints), -1).mean(axis=0), atol=1e-6
    )
    assert [e["step"] for e in payload["val_nll_history"]] == [
        e["step"] for e in source["history"]
    ]
    assert payload["data_hash"] == source["data_hash"] and payload["variant"] == "stmg"
    assert_same_tensors(payload["model_state"], source["model_state"])
    assert exported_path.stat().st_size < (stmg_run / "latest.pt").stat().st_size


def test_export_fits_and_stores_the_expert_correction(stmg_run, data_file, tmp_path) -> None:
    """--expert-correction FILE fits the linear expert's correction with FILE's settings."""
    settings = tmp_path / "correction.yaml"
    settings.write_text(yaml.safe_dump({"hidden": 16, "layers": 1, "steps": 5}))
    target = tmp_path / "exported.pt"
    argv = ["--data", str(data_file), "--export-from", str(stmg_run / "latest.pt")]
    argv += ["--export-to", str(target), "--expert-correction", str(settings)]
    assert train.main(argv) == 0
    stored = read_payload(target)["expert_correction"]
    assert stored["config"]["hidden"] == 16 and stored["config"]["steps"] == 5
    expert = stored_linear_expert(read_payload(target), linear=True, corrected=True)
    assert isinstance(expert, CorrectedLinearExpert)


def test_export_fits_and_stores_the_future_control(stmg_run, data_file, tmp_path) -> None:
    """--future-control FILE fits the futures' learned control with FILE's settings; a later
    export without the option keeps the source's."""
    settings = tmp_path / "future_control.yaml"
    settings.write_text(yaml.safe_dump({"horizon_frames": 10, "past_frames": 5}))
    target, again = tmp_path / "exported.pt", tmp_path / "again.pt"
    argv = ["--data", str(data_file), "--export-from", str(stmg_run / "latest.pt")]
    assert train.main([*argv, "--export-to", str(target), "--future-control", str(settings)]) == 0
    learned = stored_future_control(read_payload(target), wanted=True)
    assert learned is not None and (learned.horizon_frames, learned.past_frames) == (10, 5)
    assert stored_future_control(read_payload(target), wanted=False) is None
    argv = ["--data", str(data_file), "--export-from", str(target), "--export-to", str(again)]
    assert train.main(argv) == 0
    assert read_payload(again)["future_control"] == read_payload(target)["future_control"]
    settings.write_text(yaml.safe_dump({"horizon_frame": 10}))
    argv = ["--data", str(data_file), "--export-from", str(stmg_run / "latest.pt")]
    assert train.main([*argv, "--export-to", str(again), "--future-control", str(settings)]) != 0


def test_snapshots_exported_with_their_weights_averaged(data_file, train_yaml, tmp_path) -> None:
    """--snapshot-every keeps OUT/step<N>.pt; exporting several averages their weights (and
    refuses checkpoints of another model)."""
    out = tmp_path / "run"
    assert run_train(data_file, out, train_yaml, "--steps", "2", "--snapshot-every", "1") == 0
    first, second = out / "step1.pt", out / "step2.pt"
    assert first.is_file() and second.is_file()
    target = tmp_path / "averaged.pt"
    args = ["--data", str(data_file), "--export-to", str(target), "--export-from"]
    assert train.main([*args, str(first), str(second)]) == 0
    payload = load_model(target).payload
    states = [read_payload(path)["model_state"] for path in (first, second)]
    for name, value in payload["model_state"].items():
        if value.is_floating_point():
            torch.testing.assert_close(value, (states[0][name] + states[1][name]) / 2)
    assert [entry["step"] for entry in payload["averaged_from"]] == [1, 2]
    mg = tmp_path / "mg"
    assert run_train(data_file, mg, train_yaml, "--steps", "1", "--variant", "mg") == 0
    assert train.main([*args, str(first), str(mg / "latest.pt")]) == 2


def test_export_refuses_other_data(stmg_run, other_data_file, tmp_path, capsys) -> None:
    target = tmp_path / "exported.pt"
    assert (
        train.main(
            [
                "--data",
                str(other_data_file),
                "--export-from",
                str(stmg_run / "latest.pt"),
                "--export-to",
                str(target),
            ]
        )
        == 2
    )
    lines = error_lines(capsys)
    assert len(lines) == 1 and str(stmg_run / "latest.pt") in lines[0], lines
    assert not target.exists()


def test_random_bodies_change_training_bones_but_never_validation(
    data_file, train_yaml, tmp_path
) -> None:
    """body_fraction 1: every training window gets other bone lengths (within the configured scale
    and jitter) and proportionally scaled linear velocities; validation windows stay canonical."""
    from graph_motion_glow_ros.core.body import bone_lengths

    def trainer(fraction: float) -> Trainer:
        config = TrainConfig.load(train_yaml, body_fraction=fraction, target_noise_m=0.0)
        return tiny_stmg(data_file, tmp_path / f"bodies{fraction}", config)

    canonical, varied = trainer(0.0), trainer(1.0)
    plain, bodies = canonical.data.batch(3), varied.data.batch(3)

    def metres(trainer: Trainer, poses: torch.Tensor) -> np.ndarray:
        return trainer.data.standardiser.denormalise_poses(poses.double().numpy())

    ratio = (
        bone_lengths(metres(varied, bodies.clean_poses), varied.data.skeleton)[..., 1:]
        / bone_lengths(metres(canonical, plain.clean_poses), canonical.data.skeleton)[..., 1:]
    )
    assert ratio.min() > 0.8 * 0.9 - 1e-3 and ratio.max() < 1.25 * 1.1 + 1e-3
    assert np.ptp(ratio, axis=1).max() < 1e-4  # one body per window, constant over its frames
    assert ratio[:, 0].std(axis=0).min() > 0.03  # and bodies differ between windows
    speed = varied.data.standardiser.denormalise_controls(bodies.controls.double().numpy())
    plain_speed = canonical.data.standardiser.denormalise_controls(plain.controls.double().numpy())
    np.testing.assert_allclose(speed[..., 2], plain_speed[..., 2], atol=1e-5)  # yaw rate unchanged
    moving = np.abs(plain_speed[..., 0]) > 0.2
    assert not np.allclose(speed[..., 0][moving], plain_speed[..., 0][moving], rtol=1e-3)
    val_plain, val_bodies = (
        canonical.data.batch(0, "val"),
        varied.data.batch(0, "val"),
    )
    torch.testing.assert_close(val_plain.clean_poses, val_bodies.clean_poses)


def test_held_controls_hold_a_command_in_prediction_windows_only(
    data_file, train_yaml, tmp_path
) -> None:
    """``held_control_fraction`` 1: every training window whose current frame is unseen (the
    futures' case) holds its control from some frame on, as a future holds its tick's command;
    the other windows, the validation windows and a fraction of 0 keep the clip's controls;
    fractions outside [0, 1] are refused."""

    def trainer(fraction: float) -> Trainer:
        config = TrainConfig.load(
            train_yaml,
            condition_on_current=True,
            mask_aware=True,
            prediction_fraction=0.5,
            held_control_fraction=fraction,
        )
        return tiny_stmg(data_file, tmp_path / f"held{fraction}", config)

    plain, held = trainer(0.0), trainer(1.0)
    original, changed = plain.data.batch(2), held.data.batch(2)
    torch.testing.assert_close(original.poses, changed.poses)  # only the controls differ
    predicting = ~changed.current_mask.any(dim=(1, 2))
    assert 0 < predicting.sum() < len(predicting)
    same = (changed.controls == original.controls).all(dim=-1)  # (B, T)
    torch.testing.assert_close(changed.controls[~predicting], original.controls[~predicting])
    for window in torch.nonzero(predicting)[:, 0]:
        start = int(torch.nonzero(~same[window])[0]) if not same[window].all() else None
        if start is None:  # the clip's control happened to be constant from the start frame on
            continue
        assert same[window, :start].all()
        torch.testing.assert_close(
            changed.controls[window, start:],
            original.controls[window, start - 1].expand(len(same[window]) - start, 3),
        )
    assert not same[predicting].all()
    torch.testing.assert_close(
        plain.data.batch(0, "val").controls, held.data.batch(0, "val").controls
    )
    with pytest.raises(ValueError, match="held_control_fraction"):
        TrainConfig.load(train_yaml, held_control_fraction=1.5)


def test_observed_joint_weight_scales_only_the_seen_joints_terms(
    data_file, train_yaml, tmp_path
) -> None:
    """``observed_joint_weight`` w: a frame the condition sees wholly counts w times its
    log-likelihood, a frame it does not see counts fully; w = 1 is the exact likelihood; MG (no
    joints in its flow) and weights outside [0, 1] are refused."""
    from dataclasses import replace

    config = TrainConfig.load(
        train_yaml, condition_on_current=True, mask_aware=True, observed_joint_weight=0.25
    )
    trainer = tiny_stmg(data_file, tmp_path / "weighted", config)
    trainer.flow.eval()
    batch = trainer.data.batch(0)
    with torch.no_grad():
        for seen, factor in ((True, 0.25), (False, 1.0)):
            part = replace(batch, current_mask=torch.full_like(batch.current_mask, seen))
            weighted = part.log_prob(trainer.flow, 0.25)
            torch.testing.assert_close(weighted, factor * part.log_prob(trainer.flow))
        torch.testing.assert_close(
            trainer.objective(
                batch.poses, batch.controls, batch.mask, batch.current_mask, batch.clean_poses
            ),
            -batch.log_prob(trainer.flow, 0.25).mean(),
        )
    with pytest.raises(ValueError, match="graph variant"):
        Trainer(data_file, tmp_path / "mg", "mg", "realtime", config, model_overrides=TINY_MODEL)
    with pytest.raises(ValueError, match="observed_joint_weight"):
        TrainConfig.load(train_yaml, observed_joint_weight=1.5)


def test_export_with_stored_ridge_strengths_and_a_re_export_keeps_the_history(
    stmg_run, data_file, tmp_path
) -> None:
    alphas = tmp_path / "alphas.yaml"
    alphas.write_text("alphas: {RA: 0.001, LL: 0.01}\ndefault_alpha: 0.1\n")
    first, second = tmp_path / "first.pt", tmp_path / "second.pt"
    common = ["--data", str(data_file), "--ridge-alphas", str(alphas)]
    assert train.main([*common, "--export-from", str(stmg_run / "latest.pt"),
                       "--export-to", str(first)]) == 0  # fmt: skip
    assert train.main([*common, "--export-from", str(first), "--export-to", str(second)]) == 0
    exported, again = read_payload(first), read_payload(second)
    ridge = RidgeCompletion.from_dict(again["ridge"])
    assert ridge.alphas == {"RA": 0.001, "LL": 0.01} and ridge.default_alpha == 0.1
    assert again["val_nll_history"] == exported["val_nll_history"] != []
    assert_same_tensors(again["model_state"], exported["model_state"])
