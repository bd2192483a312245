"""Val: the published σ's parts weighted per filled joint's number of observed neighbours.

A filled joint whose skeleton neighbours (parent and children) are all missing (class 0: an elbow
or hand of an occluded arm) is far less constrained than one with one observed neighbour (class 1:
an occluded chain's first joint, a hand whose elbow is seen) or two or more (class 2: a joint
between seen ones, mostly four random markers). For each class on its own, σ² = (k_f σ_flow)² +
(k_l σ_lin)² + k_d² σ_d² (``choose.py``'s parts), with the (k_f, k_l, k_d) that puts the class's
coverage inside both bands (1σ 60–76 %, 2σ 90–98 %) in the most (record, scenario) pairs, then
nearest to them; a scenario's coverage is a mixture of its classes', so it is inside wherever
theirs are.

The masks are drawn again as ``record.py`` drew them (same clips, seeds and scenario order).

Usage: python choose_classes.py CLIPS RECORD.npz [RECORD.npz ...]
"""

import itertools
import sys
from collections.abc import Iterable

import numpy as np
from choose import BANDS, coverage, outside, parts
from record import SCENARIOS, WARMUP

from graph_motion_glow_ros.core.dataset import load_prepared
from graph_motion_glow_ros.core.evaluation_inputs import sample_clips
from graph_motion_glow_ros.core.stream_eval import scenario_masks

FLOW_GRID = (0.1, 0.2, 0.4, 0.6, 0.8, 1.0, 1.2, 1.4, 1.6, 2.0, 2.5, 3.0)
LINEAR_GRID = (0.1, 0.2, 0.4, 0.6, 0.8, 1.0, 1.2, 1.4, 1.6, 2.0, 2.5, 3.0)
DISAGREEMENT_GRID = (0.0, 0.25, 0.5, 0.75, 1.0, 1.25, 1.5, 2.0, 2.5, 3.0)
MIN_ENTRIES = 500  # a (record, scenario) pair with fewer filled joints of a class is not scored


def neighbour_classes(num_clips: int) -> dict[str, np.ndarray]:
    """Per scenario, the class (0, 1, 2) of every filled joint, in ``record.py``'s order."""
    data = load_prepared("data/bandai_all.npz")
    clips = sample_clips(data.clips_of("val"), num_clips, 0, 0)
    adjacency = np.zeros((data.skeleton.num_joints,) * 2, dtype=int)
    for joint, parent in data.skeleton.bones:
        adjacency[joint, parent] = adjacency[parent, joint] = 1
    classes = {}
    for i, scenario in enumerate(SCENARIOS):
        per_clip = []
        for mask in scenario_masks(scenario, i, clips, data.skeleton, 0):
            mask = mask[WARMUP:]
            per_clip.append(np.minimum(mask.astype(int) @ adjacency, 2)[~mask])
        classes[scenario] = np.concatenate(per_clip)
    return classes


def ranked(pairs: Iterable[list[np.ndarray]]) -> list[tuple[int, float, tuple[float, ...]]]:
    """Every (k_f, k_l, k_d) of the grids for the pairs' (error, σ_flow², σ_lin², σ_d²), best
    first: (-pairs inside both bands, summed distance outside them, k)."""
    pairs = list(pairs)
    results = []
    for k in itertools.product(FLOW_GRID, LINEAR_GRID, DISAGREEMENT_GRID):
        shares = [
            coverage(e, np.sqrt(k[0] ** 2 * f + k[1] ** 2 * lin + k[2] ** 2 * d))
            for e, f, lin, d in pairs
        ]
        inside = sum(outside(s) == 0 for s in shares)
        results.append((-inside, sum(outside(s) for s in shares), k))
    return sorted(results)


def main(num_clips: int, paths: list[str]) -> None:
    """Print each class's best factors and the coverage per scenario with them."""
    classes = neighbour_classes(num_clips)
    data = {(p.split("/")[-1], s): parts(p, s, "one") for p in paths for s in SCENARIOS}
    chosen = {}
    for joint_class in (0, 1, 2):
        pairs = {}
        for key, values in data.items():
            selected = classes[key[1]] == joint_class
            if selected.sum() >= MIN_ENTRIES:
                pairs[key] = [v[selected] for v in values]
        results = ranked(pairs.values())
        chosen[joint_class] = results[0][2]
        print(f"class {joint_class} ({len(pairs)} pairs): best (k_f, k_l, k_d), inside, distance")
        for neg, distance, k in results[:6]:
            print(f"  {k}  {-neg}/{len(pairs)}  {distance:.3f}")
        best = results[0][2]
        for key, (e, f, lin, d) in pairs.items():
            share = coverage(e, np.sqrt(best[0] ** 2 * f + best[1] ** 2 * lin + best[2] ** 2 * d))
            print(f"    {key[0]:<24} {key[1]:<14} {100 * share[0]:5.1f} / {100 * share[1]:5.1f}")
    print("\nper scenario with the chosen factors, 1σ / 2σ (%), and with the bundled σ")
    for key, (e, f, lin, d) in data.items():
        factors = np.array([chosen[c] for c in classes[key[1]]])
        sigma = np.sqrt(factors[:, 0] ** 2 * f + factors[:, 1] ** 2 * lin + factors[:, 2] ** 2 * d)
        now, before = coverage(e, sigma), coverage(e, np.sqrt(f + lin))
        mark = "" if outside(now) == 0 else "  outside"
        print(
            f"  {key[0]:<24} {key[1]:<14} {100 * now[0]:5.1f} / {100 * now[1]:5.1f}{mark:<9}"
            f"  ({100 * before[0]:.1f} / {100 * before[1]:.1f})"
        )
    print("bands:", BANDS)


if __name__ == "__main__":
    main(int(sys.argv[1]), sys.argv[2:])
