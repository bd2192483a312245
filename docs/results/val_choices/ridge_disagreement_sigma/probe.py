"""Val: does the distance between the ridge and its learned correction tell where the corrected
expert's error is large? Per frame of every val clip, one limb set missing, the corrected expert's
own σ (its variance head) widened by that distance: σ² = a² (σ_c² + k² d²), d the RMS distance per
axis between the ridge's and the corrected completion, a chosen so that 72 % of the axis errors lie
within 1σ; the share within 2σ at each k says how much d adds to the tails' coverage.

Usage: PYTHONPATH=. python probe.py > probe.txt
"""

import numpy as np
import torch

from graph_motion_glow_ros.core.checkpoint import read_payload
from graph_motion_glow_ros.core.completion import BUNDLED_MODEL
from graph_motion_glow_ros.core.dataset import load_prepared
from graph_motion_glow_ros.core.expert_correction import (
    CorrectedLinearExpert,
    stored_linear_expert,
)
from graph_motion_glow_ros.core.masking import joint_set_indices

FACTORS = (0.0, 0.25, 0.5, 1.0, 2.0, 4.0)
ONE_SIGMA = 0.72


def completions(
    expert: CorrectedLinearExpert, frames: np.ndarray, mask: np.ndarray
) -> tuple[np.ndarray, ...]:
    """The ridge's and the corrected completion (N, V, 3), the correction's σ per axis (N, V)."""
    masks = np.repeat(mask[None], len(frames), axis=0)
    ridge = expert.ridge.predict(frames, masks)
    flat = torch.as_tensor(ridge.reshape(len(ridge), -1), dtype=torch.float32)
    with torch.inference_mode():
        corrected, log_variance = expert.correction(
            (flat - expert._mean) / expert._scale, torch.as_tensor(masks, dtype=torch.float32)
        )
    corrected = (corrected * expert._scale + expert._mean).double().numpy().reshape(ridge.shape)
    return ridge, corrected, np.sqrt(np.exp(log_variance.double().numpy()))


def two_sigma_at(errors: np.ndarray, sigma: np.ndarray, distance: np.ndarray, k: float) -> float:
    """Share of ``errors (N, m, 3)`` within 2σ once σ is scaled to put ONE_SIGMA within 1σ."""
    low, high = 0.01, 20.0
    for _ in range(40):
        a = (low + high) / 2
        widened = (a * np.sqrt(sigma**2 + (k * distance) ** 2))[..., None]
        low, high = (a, high) if (errors < widened).mean() < ONE_SIGMA else (low, a)
    return float((errors < 2 * widened).mean())


def main() -> None:
    """Print, per limb set, the share within 2σ at each k."""
    torch.set_num_threads(1)
    data = load_prepared("data/bandai_all.npz")
    expert = stored_linear_expert(read_payload(BUNDLED_MODEL), True, True)
    frames = np.concatenate([c.joints for c in data.clips_of("val")]).astype(np.float64)
    for name in ("RA", "LL", "RA+LL"):
        missing = joint_set_indices(name, data.skeleton)
        mask = np.ones(data.skeleton.num_joints, dtype=bool)
        mask[missing] = False
        ridge, corrected, sigma = completions(expert, frames, mask)
        errors = np.abs(corrected[:, missing] - frames[:, missing])
        distance = np.sqrt(((ridge[:, missing] - corrected[:, missing]) ** 2).mean(axis=-1))
        shares = [two_sigma_at(errors, sigma[:, missing], distance, k) for k in FACTORS]
        row = " | ".join(f"k {k}: {100 * s:.1f} %" for k, s in zip(FACTORS, shares))
        print(f"{name:6s} within 2σ at {100 * ONE_SIGMA:.0f} % within 1σ: {row}", flush=True)


if __name__ == "__main__":
    main()
