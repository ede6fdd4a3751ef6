"""Quaternions (x, y, z, w, Newton's order), yaw rotations and a person's heading: one set of helpers
for the whole library, each taking NumPy arrays or torch tensors and returning the same kind.

Shapes broadcast over leading dimensions: quaternions [..., 4], vectors [..., 3], angles [...].
"""

from __future__ import annotations

import numpy as np
import torch

from buddy_warp.skeleton import JOINT_INDEX

Array = np.ndarray | torch.Tensor

_L_HIP, _R_HIP = JOINT_INDEX["l_hip"], JOINT_INDEX["r_hip"]
_L_SHOULDER, _R_SHOULDER = JOINT_INDEX["l_shoulder"], JOINT_INDEX["r_shoulder"]


def _is_torch(x: Array) -> bool:
    return isinstance(x, torch.Tensor)


def _stack(parts: list, like: Array) -> Array:
    return torch.stack(parts, dim=-1) if _is_torch(like) else np.stack(parts, axis=-1)


def _cross(a: Array, b: Array) -> Array:
    return torch.linalg.cross(a, b, dim=-1) if _is_torch(a) else np.cross(a, b)


def _atan2(y: Array, x: Array) -> Array:
    return torch.atan2(y, x) if _is_torch(y) else np.arctan2(y, x)


def _sin_cos(angle: Array) -> tuple[Array, Array]:
    if _is_torch(angle):
        return torch.sin(angle), torch.cos(angle)
    angle = np.asarray(angle, dtype=np.float64)
    return np.sin(angle), np.cos(angle)


def quat_mul(a: Array, b: Array) -> Array:
    """Hamilton product a * b of quaternions [..., 4]."""
    ax, ay, az, aw = a[..., 0], a[..., 1], a[..., 2], a[..., 3]
    bx, by, bz, bw = b[..., 0], b[..., 1], b[..., 2], b[..., 3]
    return _stack(
        [
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ],
        a,
    )


def quat_conjugate(q: Array) -> Array:
    """The inverse of unit quaternions [..., 4]."""
    return _stack([-q[..., 0], -q[..., 1], -q[..., 2], q[..., 3]], q)


def quat_rotate(q: Array, v: Array) -> Array:
    """Rotate vectors v [..., 3] by unit quaternions q [..., 4]."""
    u, w = q[..., :3], q[..., 3:4]
    t = 2.0 * _cross(u, v)
    return v + w * t + _cross(u, t)


def yaw_quat(yaw: Array) -> Array:
    """Rotations about +Z by ``yaw`` [...] -> quaternions [..., 4]."""
    s, c = _sin_cos(0.5 * yaw)
    zero = s * 0.0
    return _stack([zero, zero, s, c], s)


def yaw_rotate(q: Array, yaw: Array) -> Array:
    """``quat_mul(yaw_quat(yaw), q)``: unit quaternions q [..., 4] turned about +Z by ``yaw`` [...].

    The product with a pure yaw in closed form, c q + s (-y, x, w, -z) for the half angle's cos and
    sin, in a third of the element-wise operations of the general product: the environment's
    resets run it every step.
    """
    s, c = _sin_cos(0.5 * yaw)
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return c[..., None] * q + s[..., None] * _stack([-y, x, w, -z], q)


def yaw_of(q: Array) -> Array:
    """Heading angle [...] of the body x axis of rotations q [..., 4] (0 faces +X)."""
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    # the world x and y of the rotated unit x axis
    return _atan2(2.0 * (x * y + w * z), 1.0 - 2.0 * (y * y + z * z))


def rotate_z(v: Array, cos: Array, sin: Array) -> Array:
    """Rotate vectors v [..., n >= 2] about +Z by the angle whose cos/sin broadcast against v[..., 0];
    components past the first two are kept."""
    x, y = v[..., 0], v[..., 1]
    rotated = _stack([cos * x - sin * y, sin * x + cos * y], v)
    if v.shape[-1] == 2:
        return rotated
    return torch.cat((rotated, v[..., 2:]), dim=-1) if _is_torch(v) else np.concatenate((rotated, v[..., 2:]), axis=-1)


def axis_angle_quat(v: np.ndarray) -> np.ndarray:
    """Rotation vector [..., 3] (axis times angle) -> quaternion [..., 4]."""
    v = np.asarray(v, dtype=np.float64)
    angle = np.linalg.norm(v, axis=-1, keepdims=True)
    safe = np.where(angle < 1e-12, 1.0, angle)
    axis = np.where(angle < 1e-12, 0.0, v / safe)
    return np.concatenate([np.sin(angle / 2) * axis, np.cos(angle / 2)], axis=-1)


def rotation_vector(q: np.ndarray) -> np.ndarray:
    """Quaternion [..., 4] -> the shortest rotation vector [..., 3] (axis times angle in [0, pi])."""
    q = np.asarray(q, dtype=np.float64)
    q = np.where(q[..., 3:4] < 0, -q, q)
    s = np.linalg.norm(q[..., :3], axis=-1, keepdims=True)
    angle = 2.0 * np.arctan2(s, q[..., 3:4])
    return np.where(s < 1e-12, 2.0 * q[..., :3], q[..., :3] * angle / np.where(s < 1e-12, 1.0, s))


def matrix_to_quat(m: np.ndarray) -> np.ndarray:
    """Rotation matrix [3, 3] -> unit quaternion [4]."""
    m = np.asarray(m, dtype=np.float64)
    t = np.trace(m)
    if t > 0:
        s = np.sqrt(t + 1.0) * 2
        q = np.array([(m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, 0.25 * s])
    else:
        i = int(np.argmax(np.diag(m)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = np.sqrt(1.0 + m[i, i] - m[j, j] - m[k, k]) * 2
        q = np.zeros(4)
        q[3] = (m[k, j] - m[j, k]) / s
        q[i] = 0.25 * s
        q[j] = (m[j, i] + m[i, j]) / s
        q[k] = (m[k, i] + m[i, k]) / s
    return q / np.linalg.norm(q)


def person_heading(positions: Array) -> Array:
    """Heading angle [...] about +Z of SMPL poses [..., 22, 3] (0 faces +X): forward is the
    across-body direction of hips and shoulders together, crossed with up."""
    across = (positions[..., _L_HIP, :2] - positions[..., _R_HIP, :2]) + (
        positions[..., _L_SHOULDER, :2] - positions[..., _R_SHOULDER, :2]
    )
    # forward = across x up = (across_y, -across_x)
    return _atan2(-across[..., 0], across[..., 1])
