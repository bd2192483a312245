"""Val (and, for the record, test): a small network in place of the ridge regression.

The features and targets of ``core/future_control.py`` (train split, mirrored copies), a network
of two GELU layers of 256 units fitted to the mean absolute error (AdamW 2e-3 peak, one-cycle,
6000 steps of 512 frames, Gaussian noise of 0.03 on the standardised features, seed 0), against
the ridge regression of the model file; scored as ``probe.py`` does (the root dead-reckoned one
second with the held control, against the performer's).

Usage (from the repository root): O=docs/results/val_choices/learned_control;
PYTHONPATH=.:$O python $O/network_probe.py > $O/network_probe.txt   (~2 minutes on 2 cores)
"""

from dataclasses import replace

import numpy as np
import torch
from probe import roots_of, scored

from graph_motion_glow_ros.core.dataset import load_prepared
from graph_motion_glow_ros.core.future_control import (
    FutureControlConfig,
    fit_future_control,
    training_frames,
)


def fitted_network(
    standard: np.ndarray, targets: np.ndarray, steps: int = 6000
) -> torch.nn.Module:
    """The network from standardised features (N, F) to targets (N, 3)."""
    torch.manual_seed(0)
    network = torch.nn.Sequential(
        torch.nn.Linear(standard.shape[1], 256),
        torch.nn.GELU(),
        torch.nn.Linear(256, 256),
        torch.nn.GELU(),
        torch.nn.Linear(256, 3),
    )
    inputs = torch.as_tensor(standard, dtype=torch.float32)
    outputs = torch.as_tensor(targets, dtype=torch.float32)
    optimiser = torch.optim.AdamW(network.parameters(), 1e-3, weight_decay=1e-4)
    schedule = torch.optim.lr_scheduler.OneCycleLR(optimiser, 2e-3, total_steps=steps)
    for _ in range(steps):
        rows = torch.randint(0, len(inputs), (512,))
        noisy = inputs[rows] + 0.03 * torch.randn(len(rows), inputs.shape[1])
        loss = (network(noisy) - outputs[rows]).abs().mean()
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
        schedule.step()
    return network


def main() -> None:
    """Print the ridge's and the network's root errors on val and test."""
    torch.set_num_threads(2)
    data = load_prepared("data/bandai_all.npz")
    config = FutureControlConfig()
    features, targets = training_frames(data.clips_of("train"), data.skeleton, config)
    mean, scale = features.mean(axis=0), features.std(axis=0) + 1e-6
    network = fitted_network((features - mean) / scale, targets)
    ridge = fit_future_control(data.clips_of("train"), data.skeleton, config)
    print("root after 1 s: position error cm, heading error rad RMS")
    for split in ("val", "test"):
        clips = data.clips_of(split)
        scored_features, _ = training_frames(clips, data.skeleton, replace(config, mirrored=False))
        start, end = roots_of(clips, config)
        with torch.no_grad():
            standard = torch.as_tensor((scored_features - mean) / scale, dtype=torch.float32)
            predicted = network(standard).double().numpy()
        for name, held in (("ridge", ridge.predict(scored_features)), ("network", predicted)):
            position, heading = scored(held, start, end, config.horizon_frames, data.fps)
            print(f"  {split:4s} {name:8s} {position:6.2f} cm  {heading:.3f} rad")


if __name__ == "__main__":
    main()
