"""Val: coverage of σ' = sqrt((a σ)² + (k σ_r)²) from the records of ``record.py``.

σ is the published σ, σ_r the RMS distance per axis between the estimate and the plain ridge's
(a, k = 1, 0: the node as it is). A setting is scored as ``../sigma_parts/choose.py`` scores one:
how many (record, scenario) pairs fall inside both bands (1σ 60–76 %, 2σ 90–98 %), then the sum
of their distances outside the bands.

Usage: python choose.py RECORD.npz [RECORD.npz ...]
"""

import itertools
import sys

import numpy as np

BANDS = ((0.60, 0.76), (0.90, 0.98))
SCALE_GRID = (0.6, 0.7, 0.8, 0.85, 0.9, 0.95, 1.0, 1.05, 1.1)
RIDGE_GRID = (0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.8, 1.0)


def coverage(error: np.ndarray, sigma: np.ndarray) -> tuple[float, float]:
    """error (N, 3), sigma (N,) -> shares within 1σ and 2σ."""
    return tuple(float((error <= k * sigma[:, None]).mean()) for k in (1, 2))


def outside(shares: tuple[float, float]) -> float:
    """How far (in shares) the two coverages lie outside their bands; 0 inside both."""
    return sum(max(lo - s, 0.0, s - hi) for s, (lo, hi) in zip(shares, BANDS))


def main(paths: list[str]) -> None:
    """Print the best settings and the coverage per scenario at the best and the bundled σ."""
    data = {}
    for path in paths:
        record = np.load(path)
        for scenario in sorted({k.split("|")[0] for k in record.files}):
            data[(path.split("/")[-1], scenario)] = tuple(
                record[f"{scenario}|{kind}"]
                for kind in ("base|error", "base|sigma", "ridge|sigma")
            )
    results = []
    for a, k in itertools.product(SCALE_GRID, RIDGE_GRID):
        shares = [coverage(e, np.hypot(a * s, k * r)) for e, s, r in data.values()]
        inside = sum(outside(x) == 0 for x in shares)
        results.append((-inside, sum(outside(x) for x in shares), (a, k)))
    results.sort()
    print(f"best (a, k) of {len(results)}: pairs inside both bands of {len(data)}, distance")
    for neg, distance, key in results[:8]:
        print(f"  {key}  {-neg}  {distance:.3f}")
    best = results[0][2]
    print("\nper scenario, 1σ / 2σ (%): chosen, bundled")
    for key, (e, s, r) in data.items():
        now, before = coverage(e, np.hypot(best[0] * s, best[1] * r)), coverage(e, s)
        mark = "" if outside(now) == 0 else "  outside"
        print(
            f"  {key[0]:<20} {key[1]:<14} {100 * now[0]:5.1f} / {100 * now[1]:5.1f}{mark:<9}"
            f"  ({100 * before[0]:.1f} / {100 * before[1]:.1f})"
        )


if __name__ == "__main__":
    main(sys.argv[1:])
