"""A body's hands as the low-level pretraining tasks see them: which body points stand for the
demonstrator's wrists, where the retargeted demonstration puts them, and where the body has them.

A hand point is given as its planar offset from the root in the root's heading frame and its height
above the floor: what a body must match to put a hand where the partner's is, whatever way it faces.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from buddy_warp.env import InteractionEnv
from buddy_warp.quat import quat_rotate, rotate_z, yaw_of
from buddy_warp.retarget import RetargetTargets

WRISTS = ("l_wrist", "r_wrist")


@dataclass(frozen=True)
class HandTargets:
    """A body's hands: the points ``bodies`` [H] (body index within one agent) + ``offsets`` [H, 3]
    (body frame), and ``wrists`` [H] tuples of the demonstrator's wrists each stands for."""

    bodies: tuple[int, ...]
    offsets: np.ndarray
    wrists: tuple[tuple[str, ...], ...]


def hand_targets(targets: RetargetTargets) -> HandTargets:
    """Group the wrists of ``targets`` by the body point they are placed on: one hand per distinct
    point, in the order the wrists first appear."""
    groups: dict[tuple, tuple[int, np.ndarray, list[str]]] = {}  # point -> (body, offset, wrists)
    for name in WRISTS:
        k = targets.names.index(name)
        body, offset = int(targets.bodies[k]), np.asarray(targets.offsets[k], dtype=np.float64)
        groups.setdefault((body, *np.round(offset, 6)), (body, offset, []))[2].append(name)
    return HandTargets(
        bodies=tuple(body for body, _, _ in groups.values()),
        offsets=np.stack([offset for _, offset, _ in groups.values()]),
        wrists=tuple(tuple(wrists) for _, _, wrists in groups.values()),
    )


def reference_hand_points(targets: RetargetTargets, hands: HandTargets) -> np.ndarray:
    """Where the retargeted demonstration puts each hand, per frame: ``[T, H, 3]`` float64 of planar
    offset from the root target in its heading frame, then height (the mean of the wrists a hand
    stands for)."""
    root = targets.points[:, 0]  # [T, 3]
    yaw = yaw_of(targets.root_rotation)  # [T]
    cos, sin = np.cos(-yaw), np.sin(-yaw)
    points = []
    for wrists in hands.wrists:
        point = np.mean([targets.points[:, targets.names.index(w)] for w in wrists], axis=0)  # [T, 3]
        planar = rotate_z(point[:, :2] - root[:, :2], cos, sin)
        points.append(np.concatenate((planar, point[:, 2:3]), axis=1))
    return np.stack(points, axis=1)


class HandPoints:
    """Where each character of ``env`` has the hands of ``hands``, read from the env's body state."""

    def __init__(self, env: InteractionEnv, hands: HandTargets) -> None:
        self.env = env
        self._offsets = torch.as_tensor(hands.offsets, dtype=torch.float32, device=env.device)  # [H, 3]
        # world-local body index of each character's hands [H], for the per-step gather
        self._bodies = [torch.tensor([slot.body_offset + b for b in hands.bodies], device=env.device) for slot in env.slots]

    def __call__(self, a: int) -> torch.Tensor:
        """Character a's hand points [W, H, 3]: planar offset from its root in its heading frame, height."""
        root = self.env.body_q[:, self.env.slots[a].root_body]
        yaw = yaw_of(root[:, 3:7])
        hands = self.env.body_q[:, self._bodies[a]]  # [W, H, 7]
        point = hands[..., :3] + quat_rotate(hands[..., 3:7], self._offsets.expand_as(hands[..., :3]))
        cos, sin = torch.cos(-yaw)[:, None], torch.sin(-yaw)[:, None]
        planar = rotate_z(point[..., :2] - root[:, None, :2], cos, sin)
        return torch.cat((planar, point[..., 2:3]), dim=-1)
