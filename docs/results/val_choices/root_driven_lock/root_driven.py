"""Val lead: futures carried by their standing feet before the foot lock.

``completion.held_feet`` holds every standing heel where it stood and re-solves the legs with IK
from hips that stay on the commanded root path. This runs ``evaluate stream`` with it replaced:
first the whole pose of every future frame is shifted horizontally by FACTOR times the mean of the
corrections that would hold its standing heels (``foot_lock.heel_corrections``; a frame without a
standing heel keeps the previous frame's shift), so that the body goes where its stance foot
carries it; then, unless MODE is ``shift``, the lock runs on the shifted futures for what is left.

Usage: python root_driven.py MODE:FACTOR OUT.json [evaluate stream arguments]
       (MODE: ``shift`` or ``lock``)
"""

import sys

import numpy as np

from graph_motion_glow_ros import evaluate
from graph_motion_glow_ros.core import completion
from graph_motion_glow_ros.core.foot_lock import heel_corrections, legs_of, lock_feet, standing


def carried_by_the_feet(mode: str, factor: float):  # noqa: ANN201
    """``held_feet`` with the root-driven shift first."""

    def held_feet(futures, current, skeleton, fps, lock):  # noqa: ANN001, ANN202
        if lock is None or futures.size == 0:
            return futures
        legs = legs_of(skeleton)
        track = np.concatenate(
            [np.broadcast_to(current, (len(futures), 1, *current.shape)), futures], 1
        )
        heels = track[:, :, [leg.heel for leg in legs]]  # (K, T, L, 3)
        contact = standing(heels, fps, lock)
        corrections = heel_corrections(heels, contact, lock.release)  # (K, T, L, 2)
        weight = contact.astype(float)
        standing_count = weight.sum(axis=2)
        shift = (corrections * weight[..., None]).sum(axis=2)
        shift /= np.maximum(standing_count, 1e-9)[..., None]
        for t in range(1, shift.shape[1]):
            none = standing_count[:, t] == 0
            shift[none, t] = shift[none, t - 1]
        moved = futures.copy()
        moved[..., :2] += factor * shift[:, 1:, None, :]
        return moved if mode == "shift" else lock_feet(moved, current, legs, fps, lock)

    return held_feet


if __name__ == "__main__":
    mode, factor = sys.argv[1].split(":")
    completion.held_feet = carried_by_the_feet(mode, float(factor))
    sys.exit(evaluate.main(["stream", "--json", sys.argv[2], *sys.argv[3:]]))
