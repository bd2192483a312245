"""Val: the published σ's parts once the linear expert is adapted, per neighbour class.

``../sigma_parts/choose_classes.py`` chose one table of (k_f, k_l, k_d) per neighbour class for
every filled joint. Once the expert has learned the performer (``record_flags.py``), the fusion is
another one (the arms the adapted ridge's, the legs mostly the flow's, no outlier hypotheses:
``docs/model.md`` §15), so its filled joints get a table of their own here: per class, chosen on
the adapted entries alone as ``choose_classes.py`` chooses (the most (record, scenario) pairs
inside both bands, then the least distance outside), the other entries keeping the node's table.
Prints each class's best and the coverage per scenario with the chosen table and with the node's.

Usage: python choose_adapted.py CLIPS RECORD.npz FLAGS.npz [RECORD.npz FLAGS.npz ...]
(PYTHONPATH=.:docs/results/val_choices/sigma_parts)
"""

import sys

import numpy as np
from choose import coverage, outside, parts
from choose_classes import MIN_ENTRIES, neighbour_classes, ranked
from record import SCENARIOS

from graph_motion_glow_ros.core.completion_config import CompletionConfig

NODE = np.reshape(CompletionConfig().uncertainty_factors, (3, 3))


def sigma(factors: np.ndarray, flow: np.ndarray, linear: np.ndarray, d: np.ndarray) -> np.ndarray:
    """σ of entries with (k_f, k_l, k_d) ``factors`` (N, 3) or (3,) and the parts (N,)."""
    factors = np.broadcast_to(factors, (len(flow), 3))
    return np.sqrt(
        factors[:, 0] ** 2 * flow + factors[:, 1] ** 2 * linear + factors[:, 2] ** 2 * d
    )


def main(num_clips: int, paths: list[str]) -> None:
    """Print the adapted table's choice and the coverage per scenario with it."""
    classes = neighbour_classes(num_clips)
    data, adapted = {}, {}
    for path, flags in zip(paths[::2], paths[1::2]):
        for s in SCENARIOS:
            key = (path.split("/")[-1], s)
            data[key] = parts(path, s, "one")
            adapted[key] = np.load(flags)[f"{s}|adapted"]
            assert len(adapted[key]) == len(data[key][0]), key
    chosen = NODE.copy()
    for joint_class in (0, 1, 2):
        pairs = {}
        for key, values in data.items():
            selected = (classes[key[1]] == joint_class) & adapted[key]
            if selected.sum() >= MIN_ENTRIES:
                pairs[key] = [v[selected] for v in values]
        if not pairs:
            print(f"class {joint_class}: no pair with {MIN_ENTRIES} adapted entries, the node's")
            continue
        results = ranked(pairs.values())
        chosen[joint_class] = results[0][2]
        print(f"class {joint_class} ({len(pairs)} pairs): best (k_f, k_l, k_d), inside, distance")
        for neg, distance, k in results[:6]:
            print(f"  {k}  {-neg}/{len(pairs)}  {distance:.3f}")
        node = [
            coverage(e, sigma(NODE[joint_class], f, lin, d)) for e, f, lin, d in pairs.values()
        ]
        inside = sum(outside(s) == 0 for s in node)
        print(f"  the node's {NODE[joint_class].tolist()}: {inside} inside")
    print("\nper scenario, 1σ / 2σ (%) with the adapted table, and with the node's σ")
    for key, (e, f, lin, d) in data.items():
        joint_class = classes[key[1]]
        table = np.where(adapted[key][:, None], chosen[joint_class], NODE[joint_class])
        now, before = (
            coverage(e, sigma(table, f, lin, d)),
            coverage(e, sigma(NODE[joint_class], f, lin, d)),
        )
        mark = "" if outside(now) == 0 else "  outside"
        print(
            f"  {key[0]:<28} {key[1]:<14} {100 * now[0]:5.1f} / {100 * now[1]:5.1f}{mark:<9}"
            f"  ({100 * before[0]:.1f} / {100 * before[1]:.1f}; adapted {adapted[key].mean():.0%})"
        )
    print("adapted table:", [float(x) for x in chosen.reshape(-1)])


if __name__ == "__main__":
    main(int(sys.argv[1]), sys.argv[2:])
