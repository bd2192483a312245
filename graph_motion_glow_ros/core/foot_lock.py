"""Foot contact of sampled futures: a heel that stands stays where it stood.

A sampled future is a sequence of poses placed on the root path of the held control, so a foot
that the flow plants while the root moves on slides over the floor. :func:`lock_feet` holds the
horizontal position of every heel that is in contact (low and not too fast, judged on the sample
itself) at the place where the contact began, lets it go smoothly when the contact ends, and
re-solves each leg with two-bone inverse kinematics so that every bone keeps its length: the hip
stays, the knee turns in the plane of the sample's own knee, the foot (heel and toes) moves
rigidly. The current pose (the completed frame the futures start from) is never changed; a heel
standing in it anchors its contact into the future.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from graph_motion_glow_ros.core.metrics import horizontal_speeds
from graph_motion_glow_ros.core.skeleton import Skeleton

_EPS = 1e-9


@dataclass(frozen=True)
class Leg:
    """The joints of one leg: ``hip`` → ``knee`` → ``heel`` → ``toes`` (the heel's descendants;
    model indices)."""

    hip: int
    knee: int
    heel: int
    toes: tuple[int, ...]


@dataclass(frozen=True)
class FootLockConfig:
    """When a heel counts as standing and how fast a released heel returns to the sample."""

    height_margin_m: float = 0.03  # a heel this close to the sample's lowest heel is low
    max_speed_m_s: float = 2.0  # a low heel moving faster is not standing (a sweep, a slide-in)
    release: float = 0.5  # share of the correction kept per frame after a contact ends


def legs_of(skeleton: Skeleton) -> tuple[Leg, ...]:
    """One leg per heel of ``skeleton``: its parent is the knee, the knee's parent the hip
    (derived once per skeleton: the completer asks on every tick)."""
    return _legs(skeleton.name, skeleton.parents, skeleton.heels)


@functools.lru_cache(maxsize=8)
def _legs(name: str, parents: tuple[int, ...], heels: tuple[int, ...]) -> tuple[Leg, ...]:
    legs = []
    for heel in heels:
        knee = parents[heel]
        hip = parents[knee] if knee >= 0 else -1
        if knee < 0 or hip < 0:
            raise ValueError(f"skeleton {name!r}: heel {heel} has no knee and hip")
        toes = tuple(j for j in range(heel + 1, len(parents)) if _descends(parents, j, heel))
        legs.append(Leg(hip=hip, knee=knee, heel=heel, toes=toes))
    return tuple(legs)


def _descends(parents: tuple[int, ...], joint: int, ancestor: int) -> bool:
    while joint > ancestor:
        joint = parents[joint]
    return joint == ancestor


def standing(heels: np.ndarray, fps: float, config: FootLockConfig) -> np.ndarray:
    """Contact of heel tracks ``(K, T, L, 3)`` (world, z up; frame 0 the current pose) → ``(K, T,
    L)`` bool: low against the lowest heel of the same sample and slower than
    ``max_speed_m_s`` (the speed into the frame; frame 0 takes frame 1's)."""
    floor = heels[..., 2].min(axis=(1, 2), keepdims=True)
    low = heels[..., 2] < floor + config.height_margin_m
    # the horizontal speed as the skating measure takes it (m/s here), time first
    speed = np.moveaxis(horizontal_speeds(np.moveaxis(heels, 1, 0), fps, scale_to_cm=1.0), 0, 1)
    speed = np.concatenate([speed[:, :1], speed], axis=1)
    return low & (speed < config.max_speed_m_s)


def heel_corrections(heels: np.ndarray, contact: np.ndarray, release: float) -> np.ndarray:
    """Horizontal corrections ``(K, T, L, 2)`` that hold each standing heel at its contact's first
    corrected position; after a contact the correction decays by ``release`` per frame.

    heels (K, T, L, 3), contact (K, T, L); frame 0 gets no correction.
    """
    xy = heels[..., :2]
    corrections = np.zeros_like(xy)
    anchor = xy[:, 0].copy()
    for t in range(1, xy.shape[1]):
        held = corrections[:, t - 1] * release
        starts = contact[:, t] & ~contact[:, t - 1]
        anchor = np.where(starts[..., None], xy[:, t] + held, anchor)
        corrections[:, t] = np.where(contact[:, t, :, None], anchor - xy[:, t], held)
    return corrections


def _orthogonal(vectors: np.ndarray, unit: np.ndarray) -> np.ndarray:
    return vectors - (vectors * unit).sum(axis=-1, keepdims=True) * unit


def _bend_direction(
    thigh: np.ndarray, leg: np.ndarray, along: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Unit direction ``(N, 3)`` (and its norm before normalising, ``(N,)``) in which the knee
    bends away from the new hip→heel line ``along``: the input knee's offset from the input line
    ``leg`` (hip→heel), or for a straight input leg its offset from the new line."""
    bend = _orthogonal(thigh, leg / np.maximum(np.linalg.norm(leg, axis=-1), _EPS)[:, None])
    straight = np.linalg.norm(bend, axis=-1) < 1e-6
    side = _orthogonal(np.where(straight[:, None], thigh, bend), along)
    norm = np.linalg.norm(side, axis=-1)
    return side / np.maximum(norm, _EPS)[:, None], norm


def place_leg(
    hip: np.ndarray, knee: np.ndarray, heel: np.ndarray, target: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Two-bone IK of legs ``(N, 3)`` each: the knee and heel that put the heel at ``target`` (or
    as near as the leg reaches) with the thigh and shin lengths of the input, the knee in the
    direction in which the input knee bends. Returns (knee, heel) ``(N, 3)``."""
    thigh = np.linalg.norm(knee - hip, axis=-1)
    shin = np.linalg.norm(heel - knee, axis=-1)
    reach = target - hip
    distance = np.linalg.norm(reach, axis=-1)
    clamped = np.clip(distance, np.abs(thigh - shin) + 1e-6, thigh + shin - 1e-6)
    along = reach / np.maximum(distance, _EPS)[:, None]
    heel_new = hip + along * clamped[:, None]
    side, side_norm = _bend_direction(knee - hip, heel - hip, along)
    a = (thigh**2 - shin**2 + clamped**2) / (2.0 * clamped)
    r = np.sqrt(np.maximum(thigh**2 - a**2, 0.0))
    knee_new = hip + along * a[:, None] + side * r[:, None]
    degenerate = (side_norm < 1e-6) | (distance < 1e-6)
    return (
        np.where(degenerate[:, None], knee, knee_new),
        np.where(degenerate[:, None], heel, heel_new),
    )


def lock_feet(
    futures: np.ndarray,
    current: np.ndarray,
    legs: Sequence[Leg],
    fps: float,
    config: FootLockConfig = FootLockConfig(),
) -> np.ndarray:
    """Futures ``(K, H, V, 3)`` (world, z up) following the pose ``current (V, 3)`` → the same
    futures with standing heels held in place; every bone keeps its length."""
    if futures.size == 0 or not legs:
        return futures
    count = futures.shape[0]
    track = np.concatenate([np.broadcast_to(current, (count, 1, *current.shape)), futures], 1)
    heel_index = [leg.heel for leg in legs]
    heels = track[:, :, heel_index]  # (K, T, L, 3)
    corrections = heel_corrections(heels, standing(heels, fps, config), config.release)
    locked = futures.copy()
    for index, leg in enumerate(legs):
        shift = corrections[:, 1:, index]  # (K, H, 2)
        moved = np.abs(shift).sum(axis=-1) > 0.0
        if not moved.any():
            continue
        pose = locked[moved]  # (N, V, 3)
        target = pose[:, leg.heel].copy()
        target[:, :2] += shift[moved]
        knee, heel = place_leg(pose[:, leg.hip], pose[:, leg.knee], pose[:, leg.heel], target)
        foot_shift = heel - pose[:, leg.heel]
        pose[:, leg.knee] = knee
        pose[:, leg.heel] = heel
        for toe in leg.toes:
            pose[:, toe] += foot_shift
        locked[moved] = pose
    return locked
