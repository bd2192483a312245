"""Val: which filled joints of ``../sigma_parts/record.py``'s records the adapted expert fused.

Streams the same val clips, scale and scenarios through the node's completer once more (the
``base`` pass) and notes, at every tick, whether the linear expert had been refitted to the
performer (``core.performer_expert``: after the first 10 ticks that observe every joint). Saves,
per scenario, one flag per filled joint entry in the records' order (``SCENARIO|adapted``).

Usage: python record_flags.py CLIPS SCALE OUT.npz
(PYTHONPATH=.:docs/results/val_choices/sigma_parts)
"""

import sys
from collections.abc import Callable

import numpy as np
import record

from graph_motion_glow_ros.core.dataset import load_prepared
from graph_motion_glow_ros.core.evaluation_inputs import sample_clips
from graph_motion_glow_ros.core.stream_eval import scenario_masks

FLAGS: list[bool] = []  # one per tick, in streaming order
RECORDING = record.recording


def flagged(kind: str) -> Callable:
    """``record.recording(kind)`` that notes, per tick, whether the expert was adapted."""
    fusion = RECORDING(kind)

    def logged(
        estimate: object, mask: np.ndarray, linear: object, *args: object, **kwargs: object
    ) -> object:
        FLAGS.append(getattr(linear, "adapted", None) is not None)
        return fusion(estimate, mask, linear, *args, **kwargs)

    return logged


def main(num_clips: int, scale: float, out: str) -> None:
    """Run the base pass and save the adapted flag of every filled joint entry in ``out``."""
    record.recording = flagged
    record.main(num_clips, scale, out.replace(".npz", "_base.npz"), ["base"])
    data = load_prepared("data/bandai_all.npz")
    clips = sample_clips(data.clips_of("val"), num_clips, 0, 0)
    flags, position = {}, 0
    for i, scenario in enumerate(record.SCENARIOS):
        per_clip = []
        for clip, mask in zip(clips, scenario_masks(scenario, i, clips, data.skeleton, 0)):
            ticks = np.array(FLAGS[position : position + clip.num_frames])
            position += clip.num_frames
            observed = mask[record.WARMUP :]
            adapted = np.broadcast_to(ticks[record.WARMUP :, None], observed.shape)
            per_clip.append(adapted[~observed])
        flags[f"{scenario}|adapted"] = np.concatenate(per_clip)
    assert position == len(FLAGS), (position, len(FLAGS))
    np.savez_compressed(out, **flags)


if __name__ == "__main__":
    main(int(sys.argv[1]), float(sys.argv[2]), sys.argv[3])
