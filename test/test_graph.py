"""Spatial-configuration partition graphs (core/graph.py) on the bandai21 skeleton."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from graph_motion_glow_ros.core.graph import (
    GraphConv,
    hop_distances,
    partition_adjacency,
    partition_subsets,
)
from graph_motion_glow_ros.core.skeleton import Skeleton


@pytest.fixture(scope="module")
def skeleton() -> Skeleton:
    return Skeleton.load("bandai21")


def members(subsets: np.ndarray, target: int) -> list[set[int]]:
    return [set(np.flatnonzero(subsets[k, target]).tolist()) for k in range(subsets.shape[0])]


def test_hop_distances_follow_the_tree(skeleton: Skeleton) -> None:
    hops = hop_distances(skeleton.parents)
    assert hops[0, 10] == 2  # hips - spine - chest
    assert hops[3, 10] == 5  # left foot: foot - lower leg - upper leg - hips - spine - chest
    assert hops[16, 20] == 8  # hand to hand through the chest
    assert (hops == hops.T).all() and (np.diag(hops) == 0).all()


def test_disconnected_parents_are_rejected() -> None:
    with pytest.raises(ValueError, match="connected"):
        hop_distances([-1, 0, -1])


def test_scale_one_partition_of_the_hips_matches_the_paper(skeleton: Skeleton) -> None:
    # Root {0}; same-or-farther from the chest {1, 5} (upper legs); nearer {9} (spine).
    subsets = partition_subsets(skeleton.parents, skeleton.centre, 1)
    assert members(subsets, 0) == [{0}, {1, 5}, {9}]


def test_partition_of_the_centre_and_of_a_chain_joint(skeleton: Skeleton) -> None:
    subsets = partition_subsets(skeleton.parents, skeleton.centre, 1)
    assert members(subsets, 10) == [{10}, {9, 11, 13, 17}, set()]
    assert members(subsets, 11) == [{11}, {12}, {10}]  # neck: head farther, chest nearer


def test_scale_two_adds_two_hop_subsets(skeleton: Skeleton) -> None:
    subsets = partition_subsets(skeleton.parents, skeleton.centre, 2)
    assert subsets.shape == (5, 21, 21)
    assert members(subsets, 0)[3:] == [{2, 6}, {10}]  # lower legs farther, chest nearer


@pytest.mark.parametrize("scale", [0, 1, 2, 3])
def test_subsets_partition_the_neighbourhood(skeleton: Skeleton, scale: int) -> None:
    subsets = partition_subsets(skeleton.parents, skeleton.centre, scale)
    assert subsets.shape[0] == 1 + 2 * scale
    within = hop_distances(skeleton.parents) <= scale
    np.testing.assert_array_equal(subsets.sum(axis=0), within.astype(int))


def test_subset_normalisation_averages_each_subset(skeleton: Skeleton) -> None:
    adjacency = partition_adjacency(skeleton.parents, skeleton.centre, 1, "subset")
    np.testing.assert_allclose(
        adjacency[:, 0, [0, 1, 5, 9]], [[1, 0, 0, 0], [0, 0.5, 0.5, 0], [0, 0, 0, 1]]
    )
    row_sums = adjacency.sum(axis=2)
    nonempty = partition_subsets(skeleton.parents, skeleton.centre, 1).any(axis=2)
    np.testing.assert_allclose(row_sums[nonempty], 1.0, rtol=1e-6)
    assert (row_sums[~nonempty] == 0).all()


def test_neighbourhood_normalisation_divides_by_degree(skeleton: Skeleton) -> None:
    adjacency = partition_adjacency(skeleton.parents, skeleton.centre, 1, "neighbourhood")
    # deg_1(hips) = 4
    np.testing.assert_allclose(adjacency[:, 0, [0, 1, 5, 9]].sum(axis=0), [0.25] * 4)
    np.testing.assert_allclose(adjacency.sum(axis=(0, 2)), 1.0, rtol=1e-6)


def test_unknown_normalisation_is_rejected(skeleton: Skeleton) -> None:
    with pytest.raises(ValueError, match="normalisation"):
        partition_adjacency(skeleton.parents, skeleton.centre, 1, "spectral")


def test_graph_conv_dense_form_equals_the_einsum(skeleton: Skeleton) -> None:
    torch.manual_seed(0)
    conv = GraphConv(partition_adjacency(skeleton.parents, skeleton.centre, 2), 3, 5)
    with torch.no_grad():
        conv.bias.normal_()
    x = torch.randn(4, 21, 3)
    weight, bias = conv.dense()
    torch.testing.assert_close(
        x.flatten(1) @ weight + bias, conv(x).flatten(1), atol=1e-5, rtol=1e-5
    )


def test_graph_conv_moves_a_joint_into_its_one_hop_neighbours(skeleton: Skeleton) -> None:
    """Scale 1, subset normalisation, weights (root, farther, nearer) = (1, 2), (3, 4), (5, 6) set
    by hand. The left hand (16) is a leaf: its one neighbour, the lower arm (15), is nearer the
    chest; for the lower arm the hand is its one farther neighbour (one-joint subsets: weight 1).
    An impulse at the hand gives the hand the root weight and the lower arm the farther weight; an
    impulse at the lower arm gives the hand the nearer weight. Every other joint keeps the bias."""
    conv = GraphConv(partition_adjacency(skeleton.parents, skeleton.centre, 1), 1, 2)
    with torch.no_grad():
        conv.weight.copy_(torch.tensor([[[1.0, 2.0]], [[3.0, 4.0]], [[5.0, 6.0]]]))
        conv.bias.copy_(torch.tensor([0.5, -0.5]))
    hand, lower_arm = torch.zeros(1, 21, 1), torch.zeros(1, 21, 1)
    hand[0, 16, 0] = lower_arm[0, 15, 0] = 1.0
    expected = torch.zeros(21, 2)
    expected[16], expected[15] = torch.tensor([1.0, 2.0]), torch.tensor([3.0, 4.0])
    torch.testing.assert_close(conv(hand)[0] - conv.bias, expected)
    moved = conv(lower_arm)[0] - conv.bias
    torch.testing.assert_close(moved[16], torch.tensor([5.0, 6.0]))  # hand: nearer neighbour
    torch.testing.assert_close(moved[15], torch.tensor([1.0, 2.0]))  # itself
    torch.testing.assert_close(moved[14], torch.tensor([3.0, 4.0]))  # upper arm: farther one
    assert set(torch.nonzero(moved.abs().sum(dim=-1)).flatten().tolist()) == {14, 15, 16}
