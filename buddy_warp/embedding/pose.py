"""Single-person pose representation for the motion VAE and the embedding module.

A pose at frame t is the 69-vector ``[dx, dy, dyaw, L_t]``:

- ``L_t`` [66]: the 22 joint positions relative to the pelvis's ground projection (x, y relative, z
  absolute height) and rotated by minus the heading, so the vector is invariant to where the person
  stands and which way they face.
- ``(dx, dy)``: the pelvis displacement from frame t-1 to t, in the heading frame of frame t-1;
  ``dyaw``: the heading change from t-1 to t (radians, wrapped to [-pi, pi)). Frame 0 repeats
  frame 1's root deltas.

The heading is ``buddy_warp.quat.person_heading`` (hips plus shoulders; +X for the rest T-pose).
A predicted pose is turned back into world positions by integrating the root deltas from the
previous frame's root (``integrate``): this is how rollouts of both characters are placed in the
world to build their interaction graph.
"""

from __future__ import annotations

import math

import numpy as np
import torch

from buddy_warp.quat import person_heading, rotate_z
from buddy_warp.skeleton import NUM_JOINTS

POSE_DIM = 3 + 3 * NUM_JOINTS


def _rotate(xy: torch.Tensor, angle: torch.Tensor) -> torch.Tensor:
    """Rotate vectors [..., >=2] about +Z by ``angle`` (broadcast against [...])."""
    return rotate_z(xy, torch.cos(angle), torch.sin(angle))


def wrap_angle(angle: torch.Tensor) -> torch.Tensor:
    return torch.remainder(angle + math.pi, 2.0 * math.pi) - math.pi


def to_local(positions: torch.Tensor, root_xy: torch.Tensor, yaw: torch.Tensor) -> torch.Tensor:
    """World positions [..., n, 3] into the frame of a root (ground point root_xy [..., 2], yaw [...])."""
    offset = torch.cat([root_xy, torch.zeros_like(root_xy[..., :1])], dim=-1)[..., None, :]
    return _rotate(positions - offset, -yaw[..., None])


def encode_sequence(positions: torch.Tensor | np.ndarray) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """One person's motion [T, 22, 3] (T >= 2) -> (poses [T, 69], root_xy [T, 2], yaw [T]).

    ``root_xy`` and ``yaw`` are the world root states that ``integrate`` continues from.
    """
    pos = torch.as_tensor(np.asarray(positions), dtype=torch.float32)
    root_xy = pos[:, 0, :2]
    yaw = person_heading(pos)
    local = to_local(pos, root_xy, yaw).reshape(pos.shape[0], -1)
    delta = _rotate(root_xy[1:] - root_xy[:-1], -yaw[:-1])
    dyaw = wrap_angle(yaw[1:] - yaw[:-1])[:, None]
    root = torch.cat([delta, dyaw], dim=-1)
    root = torch.cat([root[:1], root], dim=0)
    return torch.cat([root, local], dim=-1), root_xy, yaw


def integrate(
    pose: torch.Tensor, root_xy: torch.Tensor, yaw: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Place the next pose in the world.

    pose [..., 69] (frame t+1), root_xy [..., 2] and yaw [...] of frame t ->
    (world positions [..., 22, 3], root_xy [..., 2], yaw [...]) of frame t+1.
    """
    next_root = root_xy + _rotate(pose[..., :2], yaw)
    next_yaw = yaw + pose[..., 2]
    local = pose[..., 3:].reshape(pose.shape[:-1] + (NUM_JOINTS, 3))
    world = _rotate(local, next_yaw[..., None])
    world = world + torch.cat([next_root, torch.zeros_like(next_root[..., :1])], dim=-1)[..., None, :]
    return world, next_root, next_yaw


def decode_local(pose: torch.Tensor, root_xy: torch.Tensor, yaw: torch.Tensor) -> torch.Tensor:
    """World positions [..., 22, 3] of a pose [..., 69] whose own root is at root_xy, yaw (no integration)."""
    local = pose[..., 3:].reshape(pose.shape[:-1] + (NUM_JOINTS, 3))
    world = _rotate(local, yaw[..., None])
    return world + torch.cat([root_xy, torch.zeros_like(root_xy[..., :1])], dim=-1)[..., None, :]
