"""The linear expert's learned correction (core/expert_correction.py): an untrained correction is
the ridge itself, a fitted one improves on it on real clips, and the model file stores and restores
it (the export that writes it: test_training.py)."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml

from graph_motion_glow_ros.core.baselines import RidgeCompletion
from graph_motion_glow_ros.core.completion import (
    CompletionConfig,
    ModelLoadError,
    StreamingCompleter,
)
from graph_motion_glow_ros.core.expert_correction import (
    CorrectedLinearExpert,
    CorrectionConfig,
    ExpertCorrection,
    correction_from_dict,
    correction_to_dict,
    fit_correction,
    random_missing_set,
    stored_linear_expert,
)
from graph_motion_glow_ros.core.masking import joint_set_indices
from graph_motion_glow_ros.core.representation import Clip

REPO = Path(__file__).resolve().parents[1]
SMALL = CorrectionConfig(hidden=128, layers=2, steps=800, masks_per_batch=4, frames_per_mask=32)


@pytest.fixture(scope="module")
def frames(bandai_sample_clips) -> np.ndarray:
    """Root-local frames (N, 21, 3) of the real sample clips."""
    return np.concatenate([c.joints for c in bandai_sample_clips]).astype(np.float64)


@pytest.fixture(scope="module")
def ridge(frames: np.ndarray) -> RidgeCompletion:
    return RidgeCompletion.fit(frames, {}, alpha=1e-3)


def _errors_cm(expert, frames: np.ndarray, mask: np.ndarray) -> float:
    errors = [
        np.linalg.norm(expert.conditional(f, mask)[0][~mask] - f[~mask], axis=-1).mean()
        for f in frames
    ]
    return 100.0 * float(np.mean(errors))


def test_an_untrained_correction_is_the_ridge(ridge, frames, bandai21) -> None:
    expert = CorrectedLinearExpert(ridge, ExpertCorrection(bandai21.num_joints, 32, 1))
    mask = np.ones(bandai21.num_joints, dtype=bool)
    mask[joint_set_indices("RA+LL", bandai21)] = False
    for frame in frames[::97]:
        completed, variance = expert.conditional(frame, mask)
        expected, _ = ridge.conditional(frame, mask)
        np.testing.assert_allclose(completed, expected, atol=1e-5)
        np.testing.assert_array_equal(completed[mask], frame[mask])  # observed joints pass
        np.testing.assert_allclose(variance[~mask], 0.05**2, rtol=1e-5)
        assert (variance[mask] == 0.0).all()


def _without_every_tenth_frame(clip: Clip) -> Clip:
    kept = np.delete(np.arange(clip.num_frames), np.s_[1::10])
    return replace(
        clip, joints=clip.joints[kept], controls=clip.controls[kept], root=clip.root[kept]
    )


def test_a_fitted_correction_beats_the_ridge_on_real_frames(
    ridge, bandai_sample_clips, bandai21
) -> None:
    torch.set_num_threads(1)
    held_out = np.concatenate([c.joints[1::10] for c in bandai_sample_clips]).astype(np.float64)
    fitted = [_without_every_tenth_frame(c) for c in bandai_sample_clips]
    expert = CorrectedLinearExpert(ridge, fit_correction(ridge, fitted, bandai21, SMALL))
    for name in ("RA", "LL"):
        mask = np.ones(bandai21.num_joints, dtype=bool)
        mask[joint_set_indices(name, bandai21)] = False
        corrected, linear = _errors_cm(expert, held_out, mask), _errors_cm(ridge, held_out, mask)
        assert corrected < 0.9 * linear, (name, corrected, linear)
        # the predicted variance follows the error: its scale within a factor 3 of the truth
        variance = np.array([expert.conditional(f, mask)[1][~mask] for f in held_out])
        squared = np.array(
            [((expert.conditional(f, mask)[0] - f)[~mask] ** 2).mean(-1) for f in held_out]
        )
        assert 1 / 3 < variance.mean() / squared.mean() < 3


def test_missing_sets_are_limbs_or_random_joints(bandai21) -> None:
    rng = np.random.default_rng(0)
    limbs = [joint_set_indices(name, bandai21) for name in SMALL.limb_sets]
    limb_masks = {tuple(np.flatnonzero(~np.isin(np.arange(21), limb))) for limb in limbs}
    for config in (replace(SMALL, limb_fraction=1.0), replace(SMALL, limb_fraction=0.0)):
        for _ in range(50):
            mask = random_missing_set(bandai21.num_joints, limbs, config, rng)
            if config.limb_fraction == 1.0:
                assert tuple(np.flatnonzero(mask)) in limb_masks
            else:
                assert 1 <= (~mask).sum() <= config.max_random_joints


def test_the_model_file_stores_the_correction(ridge, bandai21) -> None:
    correction = ExpertCorrection(bandai21.num_joints, 16, 1)
    torch.nn.init.normal_(correction.correction.weight)
    payload = {
        "ridge": ridge.to_dict(),
        "expert_correction": correction_to_dict(correction, replace(SMALL, hidden=16, layers=1)),
    }
    expert = stored_linear_expert(payload, linear=True, corrected=True)
    assert isinstance(expert, CorrectedLinearExpert)
    restored = expert.correction.correction.weight
    torch.testing.assert_close(restored, correction.correction.weight)
    assert isinstance(stored_linear_expert(payload, linear=True, corrected=False), RidgeCompletion)
    assert stored_linear_expert(payload, linear=False, corrected=True) is None
    assert stored_linear_expert({}, linear=True, corrected=True) is None
    wrong = correction_to_dict(correction, replace(SMALL, hidden=8, layers=1))
    with pytest.raises(ValueError, match="expert_correction does not fit"):
        correction_from_dict(wrong, bandai21.num_joints)


def test_the_bundled_settings_load_and_unknown_keys_are_refused() -> None:
    values = yaml.safe_load((REPO / "config" / "expert_correction.yaml").read_text())
    config = CorrectionConfig.from_mapping(values)
    assert config.body_scale_range == (0.95, 1.05) and "RA" in config.limb_sets
    with pytest.raises(ValueError, match="unknown keys"):
        CorrectionConfig.from_mapping({"hiden": 3})


def test_a_model_file_with_a_broken_correction_is_refused_naming_the_file(
    tiny_checkpoint, ridge, tmp_path
) -> None:
    payload = torch.load(tiny_checkpoint, map_location="cpu", weights_only=False)
    payload["ridge"] = ridge.to_dict()
    payload["expert_correction"] = {"config": {"hidden": 8}, "state": {"nonsense": torch.zeros(2)}}
    broken = tmp_path / "broken_correction.pt"
    torch.save(payload, broken)
    with pytest.raises(ModelLoadError, match="broken_correction.pt: expert_correction"):
        StreamingCompleter.from_checkpoint(broken, CompletionConfig(traced=False), device="cpu")
