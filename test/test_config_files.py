"""One resolver for every named configuration file, one device resolver (core/config_files.py)."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
import yaml

from graph_motion_glow_ros.core import config_files
from graph_motion_glow_ros.core.completer_parameters import (
    completion_config,
    parameter_defaults,
    read_completer_file,
)
from graph_motion_glow_ros.core.completion import CompletionConfig
from graph_motion_glow_ros.core.marker_mapping import MarkerMapping
from graph_motion_glow_ros.core.masking import MaskConfig, joint_set_indices, random_training_mask
from graph_motion_glow_ros.core.model import ModelConfig
from graph_motion_glow_ros.core.skeleton import Skeleton
from graph_motion_glow_ros.core.training import TrainConfig

REPO = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize(
    "kind, name",
    [
        ("models", "realtime"),
        ("skeletons", "bandai21"),
        ("markers", "markers39_mm_yup"),
        ("", "train"),
        ("", "completer"),
    ],
)
def test_named_files_resolve_to_the_running_code_config_first(kind: str, name: str) -> None:
    path = config_files.resolve_config(kind, name, "file")
    assert path == REPO / "config" / kind / f"{name}.yaml"  # a source checkout: its own config/


def test_the_installed_share_is_the_fallback_of_a_source_checkout(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    share = tmp_path / "share" / "config"
    (share / "markers").mkdir(parents=True)
    (share / "markers" / "only_installed.yaml").write_text("name: x\n")
    monkeypatch.setattr(config_files, "share_config", lambda: share)
    assert (
        config_files.resolve_config("markers", "only_installed", "mapping")
        == share / "markers" / "only_installed.yaml"
    )
    monkeypatch.setattr(config_files, "SOURCE_CONFIG", tmp_path / "no_checkout")  # installed code
    assert config_files.config_folders()[0] == share


@pytest.mark.parametrize(
    "load",
    [
        lambda path: TrainConfig.load(path),
        lambda path: Skeleton.load(path),
        lambda path: MarkerMapping.load(path),
        lambda path: ModelConfig.from_preset(path, "stmg"),
        lambda path: read_completer_file(path),
    ],
)
def test_an_explicit_path_that_does_not_exist_fails_loudly(load, tmp_path: Path) -> None:
    missing = tmp_path / "missing.yaml"
    with pytest.raises(FileNotFoundError, match="missing.yaml"):
        load(str(missing))


def test_an_unknown_name_lists_where_it_was_looked_for() -> None:
    with pytest.raises(FileNotFoundError, match="looked for .*config/markers/nope.yaml"):
        config_files.resolve_config("markers", "nope", "marker mapping")


def test_unknown_keys_are_rejected(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="num_candidatez"):
        CompletionConfig.from_mapping({"num_candidatez": 4})
    train = tmp_path / "train.yaml"
    train.write_text("batch_sise: 4\n")
    with pytest.raises(ValueError, match="batch_sise"):
        TrainConfig.load(train)
    completer = tmp_path / "completer.yaml"
    completer.write_text(yaml.safe_dump({"completer": {"ros__parameters": {"stalenes_s": 0.1}}}))
    with pytest.raises(ValueError, match="stalenes_s"):
        read_completer_file(completer)
    completer.write_text(
        yaml.safe_dump({"completer": {"ros__parameters": {"marker_type": "csv"}}})
    )
    with pytest.raises(ValueError, match="marker_type"):
        read_completer_file(completer)


def test_the_completer_file_gives_the_completion_config() -> None:
    parameters = read_completer_file()
    assert parameters == parameter_defaults()
    assert completion_config(parameters) == CompletionConfig()


def test_one_device_resolver() -> None:
    expected = "cuda" if torch.cuda.is_available() else "cpu"
    assert config_files.resolve_device("auto").type == expected
    assert config_files.resolve_device("cpu") == torch.device("cpu")
    assert config_files.resolve_device("cuda", local_rank=0) == torch.device("cuda", 0)
    assert config_files.resolve_device("cuda:1") == torch.device("cuda", 1)
    with pytest.raises(ValueError, match="gpu"):
        config_files.resolve_device("gpu")


def _arm_unseen_throughout(mask_config: MaskConfig, skeleton: Skeleton) -> float:
    """Share of 4000 seeded 40-frame training windows in which one arm is never observed."""
    generator = torch.Generator().manual_seed(0)
    observed = random_training_mask(4000, 40, skeleton, generator, mask_config)
    arms = [torch.from_numpy(joint_set_indices(a, skeleton)) for a in ("RA", "LA")]
    hidden = [~observed[:, :, arm].any(dim=2).any(dim=1) for arm in arms]
    return float((hidden[0] | hidden[1]).float().mean())


@pytest.mark.parametrize(
    "path", sorted((REPO / "config").glob("train*.yaml")), ids=lambda path: path.name
)
def test_every_training_config_loads_with_a_valid_occlusion_mixture(path: Path) -> None:
    config = TrainConfig.load(path)
    mask_config = MaskConfig.from_dict(config.mask)
    skeleton = Skeleton.load()
    for limb_set in mask_config.limb_sets:
        assert joint_set_indices(limb_set, skeleton).size > 0, limb_set
    # the fine-tuning configs: "every other key as config/train.yaml" (the held-controls one also
    # sets its prediction windows)
    own_keys = {
        "train_arm_focus.yaml": {"mask"},
        "train_arm_focus_strong.yaml": {"mask"},
        "train_held_controls.yaml": {"mask", "prediction_fraction", "held_control_fraction"},
    }.get(path.name)
    if own_keys is not None:
        reference = yaml.safe_load((REPO / "config" / "train.yaml").read_text())
        own = yaml.safe_load(path.read_text())
        assert {k: v for k, v in own.items() if k not in own_keys} == {
            k: v for k, v in reference.items() if k not in own_keys
        }
    if path.name == "train_held_controls.yaml":
        assert (
            yaml.safe_load((REPO / "config" / "train_arm_focus_strong.yaml").read_text())["mask"]
            == yaml.safe_load(path.read_text())["mask"]
        )


def test_the_arm_focus_configs_hide_an_arm_for_whole_windows_more_often() -> None:
    skeleton = Skeleton.load()
    shares = [
        _arm_unseen_throughout(MaskConfig.from_dict(TrainConfig.load(REPO / name).mask), skeleton)
        for name in (
            "config/train.yaml",
            "config/train_arm_focus.yaml",
            "config/train_arm_focus_strong.yaml",
        )
    ]
    # 12.9 %, 22.2 % and 33.0 % of the windows (docs/results/val_choices/arm_focus/): a limb or
    # every joint hidden for the whole window, or a long gap that covers it
    assert shares[0] < 0.18 < shares[1] < 0.28 < shares[2], shares
