"""Spatial-configuration partition graphs over the skeleton and the graph convolution that uses
them.

ST-GCN's spatial-configuration partition around a centre joint with kernel scale ``D``: for a
target joint ``i`` the sources ``j`` within ``D`` hops form ``1 + 2D`` subsets,

- subset 0: ``j = i`` (hop 0, the root);
- for every hop ``h = 1..D``: subset ``2h - 1`` holds the sources at least as far from the centre
  as ``i`` ("same or farther"), subset ``2h`` the sources nearer to the centre than ``i``.

Adjacency tensors are ``(K, V, V)`` indexed ``[subset, target, source]``, so a convolution computes
``out[i] = sum_k sum_j A[k, i, j] * W_k x[j]``. Two normalisations:

- ``"subset"``: every non-empty subset of a target is averaged (weight ``1 / |subset|``), as the
  paper writes;
- ``"neighbourhood"``: every source within ``D`` hops gets ``1 / deg_D(i)`` (ST-GCN's reference
  code), where ``deg_D(i)`` counts the joints within ``D`` hops of ``i`` including ``i``.
"""

from __future__ import annotations

from collections import deque
from typing import Sequence

import numpy as np
import torch
from torch import nn

NORMALISATIONS = ("subset", "neighbourhood")


def hop_distances(parents: Sequence[int]) -> np.ndarray:
    """Shortest-path hop counts ``(V, V)`` over the tree given by ``parents`` (-1 marks the
    root)."""
    num_joints = len(parents)
    neighbours: list[list[int]] = [[] for _ in range(num_joints)]
    for child, parent in enumerate(parents):
        if parent >= 0:
            neighbours[child].append(parent)
            neighbours[parent].append(child)
    distances = np.full((num_joints, num_joints), -1, dtype=np.int64)
    for start in range(num_joints):
        distances[start, start] = 0
        queue = deque([start])
        while queue:
            node = queue.popleft()
            for other in neighbours[node]:
                if distances[start, other] < 0:
                    distances[start, other] = distances[start, node] + 1
                    queue.append(other)
    if (distances < 0).any():
        raise ValueError("skeleton parents do not form one connected tree")
    return distances


def partition_subsets(parents: Sequence[int], centre: int, scale: int) -> np.ndarray:
    """Subset membership ``(1 + 2 * scale, V, V)`` bool, indexed ``[subset, target, source]``."""
    if scale < 0:
        raise ValueError(f"graph kernel scale must be >= 0, got {scale}")
    hops = hop_distances(parents)
    to_centre = hops[:, centre]
    num_joints = len(parents)
    members = np.zeros((1 + 2 * scale, num_joints, num_joints), dtype=bool)
    members[0] = np.eye(num_joints, dtype=bool)
    source_not_nearer = to_centre[None, :] >= to_centre[:, None]  # [target, source]
    for hop in range(1, scale + 1):
        at_hop = hops == hop
        members[2 * hop - 1] = at_hop & source_not_nearer
        members[2 * hop] = at_hop & ~source_not_nearer
    return members


def partition_adjacency(
    parents: Sequence[int], centre: int, scale: int, normalisation: str = "subset"
) -> np.ndarray:
    """Normalised adjacency ``(1 + 2 * scale, V, V)`` float32, indexed
    ``[subset, target, source]``."""
    members = partition_subsets(parents, centre, scale).astype(np.float32)
    if normalisation == "subset":
        sizes = members.sum(axis=2, keepdims=True)
        return np.divide(members, sizes, out=np.zeros_like(members), where=sizes > 0)
    if normalisation == "neighbourhood":
        # joints within `scale` hops of each target, itself included
        degree = members.sum(axis=(0, 2))
        return members / degree[None, :, None]
    raise ValueError(
        f"unknown graph normalisation {normalisation!r}; expected one of {NORMALISATIONS}"
    )


class GraphConv(nn.Module):
    """Spatial graph convolution ``(N, V, C_in) -> (N, V, C_out)`` with one weight matrix per
    subset."""

    def __init__(self, adjacency: np.ndarray, in_channels: int, out_channels: int) -> None:
        super().__init__()
        num_subsets = adjacency.shape[0]
        self.register_buffer(
            "adjacency", torch.as_tensor(adjacency, dtype=torch.float32), persistent=False
        )
        bound = 1.0 / (in_channels * num_subsets) ** 0.5
        self.weight = nn.Parameter(
            torch.empty(num_subsets, in_channels, out_channels).uniform_(-bound, bound)
        )
        self.bias = nn.Parameter(torch.zeros(out_channels))

    @property
    def num_joints(self) -> int:
        return self.adjacency.shape[1]

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """x (N, V, C_in) -> (N, V, C_out), per subset then aggregated over the graph."""
        per_subset = torch.einsum("nvc,kcd->nkvd", x, self.weight)
        return torch.einsum("kwv,nkvd->nwd", self.adjacency, per_subset) + self.bias

    def dense(self) -> tuple[torch.Tensor, torch.Tensor]:
        """The same map as one matmul on flattened joints: weight ``(V*C_in, V*C_out)``, bias
        ``(V*C_out,)``.

        ``forward(x).flatten(1) == x.flatten(1) @ weight + bias``.
        """
        weight = torch.einsum("kwv,kcd->vcwd", self.adjacency, self.weight)
        v, c_in, _, c_out = weight.shape
        return weight.reshape(v * c_in, v * c_out), self.bias.repeat(self.num_joints)
