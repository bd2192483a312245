"""Fit and score recalibrated σ models on the dumps of ``dump.py``.

A model gives each filled joint ``σ'² = a_g² σ² + c d² + b_g²`` in the training body's proportions
(σ: the fused σ of the node, d²: the squared distance between the flow's and the linear expert's
estimates per axis, g: the joint's group — legs, arms, trunk), then the node's map back to the
performer's body. Fitted on one dump (Nelder–Mead on the squared distance of every scenario's
1σ / 2σ coverage from 68.3 / 95.4 %), scored on others. ``--c-per-group``: c per group as well.

Usage: python fit.py [--c-per-group] FIT.npz [SCORE.npz ...]
"""

import sys

import numpy as np
from scipy.optimize import minimize

GROUPS = {
    "legs": [1, 2, 3, 4, 5, 6, 7, 8],
    "arms": [13, 14, 15, 16, 17, 18, 19, 20],
    "trunk": [0, 9, 10, 11, 12],
}
TARGETS = (0.6827, 0.9545)


def load(path: str) -> dict:
    """A dump with the fused σ, the map back to the performer and each joint's group."""
    d = dict(np.load(path))
    flow_sigma, linear_variance, weight, squared = d["parts"].T
    fused = np.sqrt(weight**2 * flow_sigma**2 + (1 - weight) ** 2 * linear_variance)
    d["fused"] = fused
    d["to_performer"] = np.divide(d["sigma"], fused, out=np.ones_like(fused), where=fused > 0)
    d["squared"] = squared
    d["group"] = np.zeros(len(fused), int)
    for g, joints in enumerate(GROUPS.values()):
        d["group"][np.isin(d["joint"], joints)] = g
    return d


def sigma_of(d: dict, params: np.ndarray) -> np.ndarray:
    """σ' (m) of every filled joint of dump ``d`` for ``params`` (a, b, c)."""
    a, b = params[0:3], params[3:6]
    g = d["group"]
    c = params[6:9][g] if len(params) == 9 else params[6]
    canonical = np.sqrt((a[g] * d["fused"]) ** 2 + c**2 * d["squared"] + b[g] ** 2)
    return canonical * d["to_performer"]


def coverage(d: dict, sigma: np.ndarray) -> dict[str, tuple[float, float]]:
    """1σ / 2σ coverage of the axis errors per scenario and overall."""
    with np.errstate(divide="ignore"):
        z = np.abs(d["error"]) / sigma[:, None]
    out = {}
    for s, name in enumerate(d["scenarios"]):
        m = d["scenario"] == s
        out[str(name)] = ((z[m] <= 1).mean(), (z[m] <= 2).mean())
    out["all"] = ((z <= 1).mean(), (z <= 2).mean())
    return out


def loss(d: dict, params: np.ndarray) -> float:
    """Squared distance of every scenario's coverage from the Gaussian's."""
    cov = coverage(d, sigma_of(d, np.abs(params)))
    return sum(
        (c1 - TARGETS[0]) ** 2 + (c2 - TARGETS[1]) ** 2
        for k, (c1, c2) in cov.items()
        if k != "all"
    )


def show(name: str, cov: dict) -> None:
    """Print one line of coverages (%)."""
    print(
        f"{name:>28}: "
        + "  ".join(f"{k} {100 * a:.1f}/{100 * b:.1f}" for k, (a, b) in cov.items())
    )


def main(fit_path: str, score_paths: list[str], c_per_group: bool) -> None:
    """Fit on ``fit_path``, print the coverages of the node's σ and of σ' on every dump."""
    fit = load(fit_path)
    show("node σ, " + fit_path.split("/")[-1], coverage(fit, fit["sigma"]))
    start = np.array([1, 1, 1, 0.002, 0.002, 0.002, *([0.1] * 3 if c_per_group else [0.3])])
    best = minimize(
        lambda p: loss(fit, p),
        start,
        method="Nelder-Mead",
        options={"maxiter": 4000, "maxfev": 4000, "xatol": 1e-4, "fatol": 1e-7},
    )
    params = np.abs(best.x)
    print(
        "a (legs, arms, trunk)",
        params[:3].round(3),
        "b cm",
        (100 * params[3:6]).round(3),
        "c",
        params[6:].round(3),
    )
    show("fitted σ', " + fit_path.split("/")[-1], coverage(fit, sigma_of(fit, params)))
    for path in score_paths:
        d = load(path)
        show("node σ, " + path.split("/")[-1], coverage(d, d["sigma"]))
        show("fitted σ', " + path.split("/")[-1], coverage(d, sigma_of(d, params)))


if __name__ == "__main__":
    flag = "--c-per-group" in sys.argv
    paths = [a for a in sys.argv[1:] if a != "--c-per-group"]
    main(paths[0], paths[1:], flag)
