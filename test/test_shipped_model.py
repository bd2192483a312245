"""Regression test of the SHIPPED model (graph_motion_glow_ros/models/stmg_realtime.pt).

The five bundled sample clips (test split of the group split, ``graph_motion_glow_ros/samples/``)
stream through ``StreamingCompleter`` with the node's completion settings
(``config/completer.yaml``) and, beside it, the linear baseline stored in the checkpoint (per-frame
ridge regression fitted on the training split), under the RA and LL occlusions: the
``evaluate stream`` protocol, without futures (they do not change the completion's error, and they
are what makes a tick slow). About 5-25 s on one core.

The bounds below belong to one model file: a new bundled model changes its hash, the measured
figures and the bounds in the same commit (``python test/test_shipped_model.py`` prints them).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest
import torch

import graph_motion_glow_ros
from graph_motion_glow_ros.core.baseline_fillers import LinearFiller
from graph_motion_glow_ros.core.baselines import RidgeCompletion
from graph_motion_glow_ros.core.checkpoint import file_sha256, read_payload
from graph_motion_glow_ros.core.completion import BUNDLED_MODEL, StreamingCompleter
from graph_motion_glow_ros.core.dataset import load_prepared
from graph_motion_glow_ros.core.stream_eval import evaluate_streams
from graph_motion_glow_ros.evaluate import completion_config

SAMPLES = Path(graph_motion_glow_ros.__file__).resolve().parent / "samples" / "bandai_samples.npz"
SCENARIOS = ("RA", "LL")

# Measured on 2026-12-24 with the model of this hash (the held-controls fine-tune with the
# linear expert's learned correction, docs/model.md §14) and config/completer.yaml (bone_fit,
# linear_expert and expert_correction on, one recurrent state per candidate at temperature 1;
# since the fusion's outlier hypotheses, expert_outlier_probability, LL 3.63 -> 3.62 cm),
# seed 0, one torch thread, 10 warm-up frames per clip, 1773 filled joint-frames per scenario:
#   RA  model 8.16 cm, linear 8.76 cm (0.93x), bone RMSE 0.0001 cm (linear 0.0001)
#   LL  model 3.62 cm, linear 7.07 cm (0.51x), bone RMSE 0.0000 cm (linear 0.0000)
#   (the same flow without the correction, 1a7e18ad...: RA 9.10, LL 4.17 cm)
#   uncertainty coverage of the filled joints' axis errors (RA and LL, uncertainty_scale 2.25,
#   fused with the corrected expert's predicted variance, the σ's parts of uncertainty_factors):
#   71.2 % within 1σ, 86.2 % within 2σ (63.7 / 81.2 % with the σ of independent errors; nominal
#   68.3 / 95.4 %; the two-hand wave's arm has heavier tails than the test split's)
# The bounds leave about 5-10 % for numerical differences between machines and library versions.
# The sample clips are test-split performances (docs/data.md); one is a two-hand wave, whose right
# arm the ridge predicts better than the model (18.9 against 13.4 cm): on RA the model beats the
# ridge on these five clips only by the walks (docs/results.md §2 has the 100-clip test figures).
SHIPPED_MODEL_SHA256 = "9bb1bfa288f1a4e8c6dc7b8990bf3549094be6962038b9b8f6acc74d99dd16cf"
BOUNDS: dict[str, dict[str, Any]] = {
    "RA": {
        "filled_error_cm": 8.8,
        "ratio_to_linear": 1.0,
        "bone_rmse_cm": 0.05,
        "linear_filled_error_cm": (8.4, 9.3),
    },
    "LL": {
        "filled_error_cm": 3.9,
        "ratio_to_linear": 0.55,
        "bone_rmse_cm": 0.05,
        "linear_filled_error_cm": (6.7, 7.5),
    },
    "coverage": {"within_1sigma": (0.66, 0.77), "within_2sigma": (0.81, 0.91)},
}


def measure() -> dict[str, Any]:
    """``evaluate_streams`` of the bundled model and its stored ridge on the sample clips."""
    data = load_prepared(SAMPLES)
    config = completion_config(None)
    model = StreamingCompleter.from_checkpoint(None, config, device="cpu")
    ridge = RidgeCompletion.from_dict(read_payload(BUNDLED_MODEL)["ridge"])
    linear_filler = LinearFiller(ridge, ridge.mean.reshape(data.skeleton.num_joints, 3))
    body = model.body.reference if model.body is not None else None  # the same body handling
    linear = StreamingCompleter(
        data.skeleton, data.fps, linear_filler, config, body_reference=body
    )
    methods = {"model": model, "linear": linear}
    return evaluate_streams(
        methods, data.clips, SCENARIOS, data.skeleton, futures_every=0, calibrate=["model"]
    )


@pytest.fixture(scope="module")
def shipped() -> dict[str, Any]:
    previous = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        return measure()
    finally:
        torch.set_num_threads(previous)


def test_the_bounds_were_measured_on_the_bundled_model() -> None:
    assert file_sha256(BUNDLED_MODEL) == SHIPPED_MODEL_SHA256, (
        "the bundled model changed: measure it (python test/test_shipped_model.py) and update "
        "SHIPPED_MODEL_SHA256, the figures and BOUNDS in test/test_shipped_model.py"
    )


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_filled_error_below_its_bound_and_below_the_linear_baseline(
    shipped: dict[str, Any], scenario: str
) -> None:
    scores, bounds = shipped["scenarios"][scenario], BOUNDS[scenario]
    model = scores["model"]["filled_error_cm_mean"]
    linear = scores["linear"]["filled_error_cm_mean"]
    assert scores["model"]["filled_joints"] == scores["linear"]["filled_joints"] > 1500
    assert model < bounds["filled_error_cm"], scores
    assert model < bounds["ratio_to_linear"] * linear, scores


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_the_linear_baseline_reproduces_its_recorded_error(
    shipped: dict[str, Any], scenario: str
) -> None:
    """The yardstick itself: a ridge that broke would make any model look good."""
    low, high = BOUNDS[scenario]["linear_filled_error_cm"]
    assert low < shipped["scenarios"][scenario]["linear"]["filled_error_cm_mean"] < high


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_bone_length_rmse_below_its_bound(shipped: dict[str, Any], scenario: str) -> None:
    bone_rmse = shipped["scenarios"][scenario]["model"]["bone_rmse_cm"]
    assert bone_rmse < BOUNDS[scenario]["bone_rmse_cm"]


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_observed_joints_pass_through_exactly(shipped: dict[str, Any], scenario: str) -> None:
    assert shipped["scenarios"][scenario]["model"]["passthrough_cm_max"] < 1e-9


def test_uncertainty_coverage_within_its_band(shipped: dict[str, Any]) -> None:
    """Coverage of the published 1σ over every filled joint-frame of both scenarios: the band is
    narrow enough that twice the spread, or half of it (no 1/T correction), falls outside it."""
    coverage = shipped["calibration"]["model"]["all"]
    assert coverage["count"] > 3000
    for key, (low, high) in BOUNDS["coverage"].items():
        assert low < coverage[key] < high, (key, coverage)


if __name__ == "__main__":
    torch.set_num_threads(1)
    figures = measure()
    print(
        json.dumps(
            {
                "sha256": file_sha256(BUNDLED_MODEL),
                "scenarios": figures["scenarios"],
                "calibration": figures["calibration"],
            },
            indent=2,
        )
    )
