"""Does a graph hold the interaction? Contact coverage of an embedded graph on its demonstration.

Two joints of the demonstrators touch at frame t when they are within ``radius`` of each other.
A graph covers a touching pair (a of character 1, b of character 2) at frame t when it holds an
edge (i, j) with i = a or a skeleton neighbour of a (its parent or a child), and j likewise for b.
``contact_coverage`` is the fraction of the frames with at least one touching pair in which the
graph covers at least one of them. ``reach_coverage`` asks of named joints (the wrists): of the
times (frame, character, joint) such a joint comes within ``radius`` of any joint of the partner,
the fraction in which an edge of the graph has that joint as its end on that character.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from buddy_warp.errors import BuddyError
from buddy_warp.skeleton import JOINT_INDEX, NUM_JOINTS, PARENTS


@dataclass(frozen=True)
class Coverage:
    """``asked``: the cases that ask for an edge (frames, or frame and joint); ``covered``: those the
    graph answers."""

    asked: int
    covered: int

    @property
    def fraction(self) -> float:
        """covered / asked (nan when nothing asks)."""
        return self.covered / self.asked if self.asked else float("nan")


def neighbourhood(neighbours: bool = True) -> np.ndarray:
    """[22, 22] bool: entry (a, i) when joint i is a itself or, with ``neighbours``, its parent or a child."""
    near = np.eye(NUM_JOINTS, dtype=bool)
    if neighbours:
        for child, parent in enumerate(PARENTS):
            if parent >= 0:
                near[child, parent] = near[parent, child] = True
    return near


def _indices(joints: Sequence[str] | None) -> np.ndarray:
    if joints is None:
        return np.arange(NUM_JOINTS)
    unknown = [j for j in joints if j not in JOINT_INDEX]
    if unknown:
        raise BuddyError(f"unknown joint name(s) {', '.join(unknown)} (SMPL joints: {', '.join(JOINT_INDEX)})")
    return np.array([JOINT_INDEX[j] for j in joints], dtype=np.int64)


def _check(positions: np.ndarray, edge_index: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    positions, edge_index = np.asarray(positions, dtype=np.float64), np.asarray(edge_index)
    if positions.ndim != 4 or positions.shape[1:] != (2, NUM_JOINTS, 3):
        raise BuddyError(f"positions must have shape [T, 2, {NUM_JOINTS}, 3], got {list(positions.shape)}")
    if edge_index.ndim != 3 or edge_index.shape[0] != positions.shape[0] or edge_index.shape[2] != 2:
        raise BuddyError(f"edge_index must have shape [{positions.shape[0]}, k, 2], got {list(edge_index.shape)}")
    return positions, edge_index


def contact_coverage(
    positions: np.ndarray, edge_index: np.ndarray, radius: float = 0.10, joints: Sequence[str] | None = None,
    neighbours: bool = True,
) -> Coverage:
    """positions [T, 2, 22, 3], edge_index [T, k, 2] (vertex of character 1, vertex of character 2).

    The frames where a joint pair touches (within ``radius``; with ``joints``, only pairs of those
    joints on both sides), and among them those with an edge between the pair's joints or, with
    ``neighbours``, their immediate skeleton neighbours (see the module doc).
    """
    positions, edge_index = _check(positions, edge_index)
    pick = _indices(joints)
    distance = np.linalg.norm(positions[:, 0, :, None] - positions[:, 1, None, :], axis=-1)  # [T, 22, 22]
    touching = np.zeros_like(distance, dtype=bool)
    touching[:, pick[:, None], pick[None, :]] = distance[:, pick[:, None], pick[None, :]] < radius
    near = neighbourhood(neighbours)
    # held[t, a, b]: some edge (i, j) of frame t has i near a and j near b
    held = np.einsum("tki,tkj->tij", near[:, edge_index[..., 0]].transpose(1, 2, 0).astype(np.int64),
                     near[:, edge_index[..., 1]].transpose(1, 2, 0).astype(np.int64)) > 0
    asks = touching.any((1, 2))
    answered = (touching & held).any((1, 2))
    return Coverage(int(asks.sum()), int(answered.sum()))


def reach_coverage(
    positions: np.ndarray, edge_index: np.ndarray, joints: Sequence[str] = ("l_wrist", "r_wrist"), radius: float = 0.25
) -> Coverage:
    """positions [T, 2, 22, 3], edge_index [T, k, 2]: the times (frame, character, joint) one of
    ``joints`` is within ``radius`` of any partner joint, and among them those where an edge ends on
    that joint on that character's side."""
    positions, edge_index = _check(positions, edge_index)
    pick = _indices(joints)
    distance = np.linalg.norm(positions[:, 0, :, None] - positions[:, 1, None, :], axis=-1)  # [T, 22, 22]
    asked = covered = 0
    for character in (0, 1):
        # near[t, n]: joint pick[n] of this character is within radius of the partner
        reach = distance.min(2) if character == 0 else distance.min(1)
        near = reach[:, pick] < radius
        on_edge = (edge_index[..., character][:, :, None] == pick[None, None, :]).any(1)
        asked += int(near.sum())
        covered += int((near & on_edge).sum())
    return Coverage(asked, covered)
