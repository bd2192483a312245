"""How far per-frame regressors get on a limb missing throughout, on val and on test.

Every frame of every clip of a split, one limb set missing (no stream, no flow, no body change):
the mean filled-joint error (cm) of the stored ridge, of the ridge with its learned correction (the
completer's linear expert, docs/model.md §14), and of a network fitted here for that one set on the
train split (two hidden layers of 512, L1 loss, fixed steps and seed), reading the current frame's
observed joints or those of the current and 1, 2, 5 and 10 frames before.

Usage: PYTHONPATH=. python per_frame.py SET STEPS > SET.txt   (e.g. RA 10000)
"""

import sys
from collections.abc import Callable

import numpy as np
import torch
from torch import nn

from graph_motion_glow_ros.core.checkpoint import read_payload
from graph_motion_glow_ros.core.completion import BUNDLED_MODEL
from graph_motion_glow_ros.core.dataset import load_prepared
from graph_motion_glow_ros.core.expert_correction import stored_linear_expert
from graph_motion_glow_ros.core.masking import joint_set_indices

LAGS = {"current frame": (0,), "current and 1, 2, 5, 10 before": (0, 1, 2, 5, 10)}


def windows(
    clips: list, observed: np.ndarray, missing: np.ndarray, lags: tuple[int, ...]
) -> tuple[np.ndarray, np.ndarray]:
    """Inputs (N, |lags|·|O|·3) and targets (N, |M|·3) of every frame with ``max(lags)`` before."""
    inputs, targets = [], []
    for clip in clips:
        joints = clip.joints.astype(np.float64)
        frames = np.arange(max(lags), len(joints))
        if not len(frames):
            continue
        inputs.append(
            np.concatenate(
                [joints[frames - k][:, observed].reshape(len(frames), -1) for k in lags], axis=1
            )
        )
        targets.append(joints[frames][:, missing].reshape(len(frames), -1))
    return np.concatenate(inputs), np.concatenate(targets)


def error_cm(predicted: np.ndarray, truth: np.ndarray) -> float:
    """Mean Euclidean error (cm) of (N, |M|·3) predictions."""
    return float(
        100 * np.linalg.norm((predicted - truth).reshape(len(truth), -1, 3), axis=2).mean()
    )


def fitted_network(
    inputs: np.ndarray, targets: np.ndarray, steps: int
) -> Callable[[np.ndarray], np.ndarray]:
    """A network for one missing set, fitted on standardised train ``inputs`` and ``targets``."""
    torch.manual_seed(0)
    mean_x, std_x = inputs.mean(0), inputs.std(0) + 1e-3
    mean_y, std_y = targets.mean(0), targets.std(0) + 1e-3
    x = torch.tensor((inputs - mean_x) / std_x, dtype=torch.float32)
    y = torch.tensor((targets - mean_y) / std_y, dtype=torch.float32)
    network = nn.Sequential(
        nn.Linear(x.shape[1], 512),
        nn.GELU(),
        nn.Dropout(0.1),
        nn.Linear(512, 512),
        nn.GELU(),
        nn.Dropout(0.1),
        nn.Linear(512, y.shape[1]),
    )
    optimiser = torch.optim.AdamW(network.parameters(), 1e-3, weight_decay=1e-4)
    generator = torch.Generator().manual_seed(0)
    for _ in range(steps):
        rows = torch.randint(0, len(x), (512,), generator=generator)
        noisy = x[rows] + 0.05 * torch.randn(512, x.shape[1], generator=generator)
        loss = (network(noisy) - y[rows]).abs().mean()
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
    network.eval()

    def predict(new: np.ndarray) -> np.ndarray:
        with torch.inference_mode():
            out = network(torch.tensor((new - mean_x) / std_x, dtype=torch.float32)).numpy()
        return out * std_y + mean_y

    return predict


def main(name: str, steps: int) -> None:
    """Print the errors of every regressor on val and test."""
    torch.set_num_threads(1)
    data = load_prepared("data/bandai_all.npz")
    expert = stored_linear_expert(read_payload(BUNDLED_MODEL), True, True)
    missing = joint_set_indices(name, data.skeleton)
    mask = np.ones(data.skeleton.num_joints, dtype=bool)
    mask[missing] = False
    observed = np.flatnonzero(mask)
    print(f"{name} missing in every frame; mean filled-joint error (cm), model-free regressors")
    for split in ("val", "test"):
        frames = np.concatenate([c.joints for c in data.clips_of(split)]).astype(np.float64)
        masks = np.repeat(mask[None], len(frames), axis=0)
        ridge = expert.ridge.predict(frames, masks)
        corrected = np.stack([expert.conditional(f, mask)[0] for f in frames])
        truth = frames[:, missing].reshape(len(frames), -1)
        ridge_cm = error_cm(ridge[:, missing].reshape(truth.shape), truth)
        corrected_cm = error_cm(corrected[:, missing].reshape(truth.shape), truth)
        print(
            f"  {split}: ridge {ridge_cm:.2f}, ridge + correction {corrected_cm:.2f}", flush=True
        )
    for label, lags in LAGS.items():
        predict = fitted_network(*windows(data.clips_of("train"), observed, missing, lags), steps)
        for split in ("val", "test"):
            inputs, truth = windows(data.clips_of(split), observed, missing, lags)
            print(
                f"  {split}: a network for {name} alone, {label}: "
                f"{error_cm(predict(inputs), truth):.2f} ({len(truth)} frames)",
                flush=True,
            )


if __name__ == "__main__":
    main(sys.argv[1], int(sys.argv[2]))
