"""Picture of docs/model.md §13: the right hand's height in two val two-hand waves with the right
arm unseen throughout — the truth, the seen left hand, every particle's draw and the published
completion.  Usage (from the repository root): python hands_plot.py OUT.png"""

import sys
import types
from dataclasses import replace

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402

from graph_motion_glow_ros.core.completion import StreamingCompleter  # noqa: E402
from graph_motion_glow_ros.core.dataset import load_prepared  # noqa: E402
from graph_motion_glow_ros.core.representation import to_world  # noqa: E402
from graph_motion_glow_ros.evaluate import completion_config  # noqa: E402

CLIPS = ("dataset-2_wave-both-hands_normal_001", "dataset-2_wave-both-hands_normal_005")
HAND_L, HAND_R, RIGHT_ARM = 16, 20, [18, 19, 20]


def main(out: str) -> None:
    torch.set_num_threads(1)
    data = load_prepared("data/bandai_all.npz")
    clips = {c.name: c for c in data.clips_of("val")}
    completer = StreamingCompleter.from_checkpoint(
        None, replace(completion_config(None), num_futures=0), device="cpu"
    )
    drawn = []
    estimate = completer.filler._estimate

    def recorded(self, candidates, observed, mask):  # noqa: ANN001, ANN202
        drawn.append(candidates[:, HAND_R, 2].copy())  # root-local z: height above the floor
        return estimate(candidates, observed, mask)

    completer.filler._estimate = types.MethodType(recorded, completer.filler)
    figure, axes = plt.subplots(1, len(CLIPS), figsize=(11, 3.6), sharey=True)
    for axis, name in zip(axes, CLIPS):
        clip, drawn[:] = clips[name], []
        world, mask = to_world(clip), np.ones(21, dtype=bool)
        mask[RIGHT_ARM] = False
        completer.reset()
        published = [
            completer.tick(np.where(mask[:, None], w, np.nan), mask, c, num_futures=0).completed
            for w, c in zip(world, clip.controls)
        ]
        t = np.arange(len(world)) / clip.fps
        draws = np.array(drawn)
        axis.plot(np.repeat(t[:, None], draws.shape[1], 1), draws, ".", color="tab:orange",
                  ms=1.5, alpha=0.4)
        axis.plot([], [], ".", color="tab:orange", label="the 16 particles' draws")
        axis.plot(t, world[:, HAND_L, 2], color="tab:blue", lw=1, label="left hand (seen)")
        axis.plot(t, world[:, HAND_R, 2], color="black", lw=1.5, label="right hand (truth)")
        axis.plot(t, np.array(published)[:, HAND_R, 2], color="tab:red", lw=1.5,
                  label="right hand (published)")
        axis.set_title(name.replace("dataset-2_", ""), fontsize=9)
        axis.set_xlabel("time (s)")
    axes[0].set_ylabel("height (m)")
    axes[0].legend(fontsize=7, loc="lower left")
    figure.suptitle("Right arm unseen throughout: what the particles keep (val, bundled model)",
                    fontsize=10)
    figure.text(0.99, 0.01, "Bandai Namco Research Motion Dataset, CC BY-NC 4.0, modified",
                ha="right", fontsize=6)
    figure.tight_layout()
    figure.savefig(out, dpi=110)


if __name__ == "__main__":
    main(sys.argv[1])
