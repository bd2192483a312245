"""Val: coverage of the published σ with its parts weighted, from the records of ``record.py``.

σ² = (k_f σ_flow)² + (k_l σ_lin)² + k_d² g(w) σ_d²: the flow's share of the fused σ, the linear
expert's share, the two experts' disagreement (k = 1, 1, 0: the σ of independent errors), its
weight g of the flow's weight w in the mean one of ``FORMS`` (with a record of w: ``record.py …
weight``). Coverage is that of ``evaluate``: the share of the filled joints' axis errors within
1σ and 2σ. A setting is scored by how many (record, scenario) pairs fall inside both bands (1σ
60–76 %, 2σ 90–98 %), then by the sum of their distances outside the bands.

Usage: python choose.py FORM RECORD.npz [RECORD.npz ...]
(FORM other than ``one``: a record of w, RECORD_w.npz, beside each)
"""

import itertools
import sys

import numpy as np

FLOW_GRID = (0.2, 0.4, 0.6, 0.7, 0.8, 0.9, 1.0, 1.1, 1.2, 1.4, 1.6, 2.0)
LINEAR_GRID = (0.2, 0.4, 0.6, 0.7, 0.8, 0.9, 1.0, 1.1, 1.2, 1.4, 1.6, 2.0)
DISAGREEMENT_GRID = (0.0, 0.25, 0.5, 0.75, 1.0, 1.25, 1.5, 2.0, 2.5)
BANDS = ((0.60, 0.76), (0.90, 0.98))
FORMS = {
    "one": lambda w: np.ones_like(w),  # the disagreement alone
    "mixture": lambda w: 4.0 * w * (1.0 - w),  # a two-component mixture's variance, 1 at w = 1/2
    "flow_weight": lambda w: w**2,  # the error of the mean if the expert is right
}


def coverage(error: np.ndarray, sigma: np.ndarray) -> tuple[float, float]:
    """error (N, 3), sigma (N,) -> shares within 1σ and 2σ."""
    return tuple(float((error <= k * sigma[:, None]).mean()) for k in (1, 2))


def outside(shares: tuple[float, float]) -> float:
    """How far (in shares) the two coverages lie outside their bands; 0 inside both."""
    return sum(max(lo - s, 0.0, s - hi) for s, (lo, hi) in zip(shares, BANDS))


def parts(path: str, scenario: str, form: str) -> tuple[np.ndarray, ...]:
    """error (N, 3) and σ_flow², σ_lin², g(w) σ_d² (N,) of a scenario."""
    record = np.load(path)
    base = record[f"{scenario}|base|sigma"]
    flow = record[f"{scenario}|flow|sigma"] ** 2
    disagreement = record[f"{scenario}|disagreement|sigma"] ** 2
    if form != "one":
        weighted = np.load(path.replace(".npz", "_w.npz"))[f"{scenario}|weight|sigma"]
        weight = np.divide(weighted, base, out=np.ones_like(base), where=base > 0)
        disagreement = disagreement * FORMS[form](weight)
    return record[f"{scenario}|base|error"], flow, np.maximum(base**2 - flow, 0.0), disagreement


def main(form: str, paths: list[str]) -> None:
    """Print the best settings and the coverage per scenario at the best and the bundled σ."""
    scenarios = sorted({k.split("|")[0] for k in np.load(paths[0]).files})
    data = {(p.split("/")[-1], s): parts(p, s, form) for p in paths for s in scenarios}
    results = []
    for k in itertools.product(FLOW_GRID, LINEAR_GRID, DISAGREEMENT_GRID):
        per = {}
        for key, (error, flow, linear, disagreement) in data.items():
            sigma = np.sqrt(k[0] ** 2 * flow + k[1] ** 2 * linear + k[2] ** 2 * disagreement)
            per[key] = coverage(error, sigma)
        inside = sum(outside(v) == 0 for v in per.values())
        results.append((-inside, sum(outside(v) for v in per.values()), k, per))
    results.sort(key=lambda r: r[:2])
    print("k_flow k_lin k_dis  inside  distance outside the bands")
    for neg, distance, k, _ in results[:15]:
        print(f"{k[0]:<6} {k[1]:<5} {k[2]:<5} {-neg:>3}/{len(data)}  {distance:.3f}")
    bundled = next(r for r in results if r[2] == (1.0, 1.0, 0.0))
    for _, _, k, per in (results[0], bundled):
        print(f"\nk = {k}: 1σ / 2σ coverage (%)")
        for (name, s), v in per.items():
            mark = "" if outside(v) == 0 else "  outside"
            print(f"  {name:<24} {s:<14} {100 * v[0]:5.1f} / {100 * v[1]:5.1f}{mark}")


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2:])
