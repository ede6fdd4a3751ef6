"""The SMPL 22-joint skeleton: joint table, rest offsets, forward kinematics, bone lengths.

The one source of truth for the skeleton. World frame Z-up, metres. The rest pose is a T-pose
facing +X (left is +Y): every local rotation is the identity and each joint sits at its parent
plus ``REST_OFFSETS[j]``. Offsets are those of a typical adult of about 1.70 m.
"""

from __future__ import annotations

import numpy as np

JOINT_NAMES: tuple[str, ...] = (
    "pelvis", "l_hip", "r_hip", "spine1", "l_knee", "r_knee", "spine2", "l_ankle", "r_ankle",
    "spine3", "l_foot", "r_foot", "neck", "l_collar", "r_collar", "head", "l_shoulder",
    "r_shoulder", "l_elbow", "r_elbow", "l_wrist", "r_wrist",
)  # fmt: skip
PARENTS: tuple[int, ...] = (-1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19)
NUM_JOINTS = 22
JOINT_INDEX: dict[str, int] = {name: i for i, name in enumerate(JOINT_NAMES)}

#: Bones as (parent, child) pairs, one per non-root joint: [21, 2].
BONES: np.ndarray = np.array([(PARENTS[j], j) for j in range(1, NUM_JOINTS)], dtype=np.int64)

#: Joints that end a chain (the paper's end effectors of the demonstrator).
END_EFFECTORS: tuple[str, ...] = ("head", "l_wrist", "r_wrist", "l_foot", "r_foot")
#: Their joint indices, in that order.
END_EFFECTOR_JOINTS: np.ndarray = np.array([JOINT_INDEX[e] for e in END_EFFECTORS], dtype=np.int64)

# Local offset of each joint from its parent in the rest pose (x forward, y left, z up), metres.
REST_OFFSETS: np.ndarray = np.array(
    [
        [0.000, 0.000, 0.950],  # pelvis: height of the root above the floor in the rest pose
        [-0.005, 0.090, -0.090],  # l_hip
        [-0.005, -0.090, -0.090],  # r_hip
        [-0.015, 0.000, 0.110],  # spine1
        [0.005, 0.010, -0.385],  # l_knee
        [0.005, -0.010, -0.385],  # r_knee
        [0.010, 0.000, 0.140],  # spine2
        [-0.030, 0.000, -0.400],  # l_ankle
        [-0.030, 0.000, -0.400],  # r_ankle
        [0.000, 0.000, 0.055],  # spine3
        [0.130, 0.010, -0.055],  # l_foot (toe)
        [0.130, -0.010, -0.055],  # r_foot
        [-0.020, 0.000, 0.215],  # neck
        [-0.010, 0.075, 0.115],  # l_collar
        [-0.010, -0.075, 0.115],  # r_collar
        [0.040, 0.000, 0.090],  # head
        [-0.010, 0.120, 0.035],  # l_shoulder
        [-0.010, -0.120, 0.035],  # r_shoulder
        [0.000, 0.260, 0.000],  # l_elbow
        [0.000, -0.260, 0.000],  # r_elbow
        [0.000, 0.250, 0.000],  # l_wrist
        [0.000, -0.250, 0.000],  # r_wrist
    ],
    dtype=np.float64,
)


def joint_index(name: str) -> int:
    """Index of a joint by name; raises KeyError with the known names."""
    try:
        return JOINT_INDEX[name]
    except KeyError:
        raise KeyError(f"unknown joint {name!r}; known: {', '.join(JOINT_NAMES)}") from None


def rest_positions(scale: float = 1.0) -> np.ndarray:
    """World positions [22, 3] of the rest T-pose, scaled uniformly (the pelvis height too)."""
    return forward_kinematics(np.broadcast_to(np.eye(3), (NUM_JOINTS, 3, 3)), offsets=REST_OFFSETS * scale)


def forward_kinematics(
    local_rot: np.ndarray, root_pos: np.ndarray | None = None, offsets: np.ndarray = REST_OFFSETS
) -> np.ndarray:
    """Joint world positions from local rotations.

    local_rot: [..., 22, 3, 3] rotation of each joint relative to its parent (joint 0: the root's
    world rotation). root_pos: [..., 3] root position (defaults to ``offsets[0]``).
    offsets: [22, 3] or [..., 22, 3] rest offsets. Returns [..., 22, 3].
    """
    local_rot = np.asarray(local_rot, dtype=np.float64)
    batch = local_rot.shape[:-3]
    offsets = np.broadcast_to(np.asarray(offsets, dtype=np.float64), batch + (NUM_JOINTS, 3))
    if root_pos is None:
        root_pos = offsets[..., 0, :]
    pos = np.empty(batch + (NUM_JOINTS, 3))
    rot = np.empty(batch + (NUM_JOINTS, 3, 3))
    pos[..., 0, :] = root_pos
    rot[..., 0, :, :] = local_rot[..., 0, :, :]
    for j in range(1, NUM_JOINTS):
        p = PARENTS[j]
        pos[..., j, :] = pos[..., p, :] + np.einsum("...ij,...j->...i", rot[..., p, :, :], offsets[..., j, :])
        rot[..., j, :, :] = rot[..., p, :, :] @ local_rot[..., j, :, :]
    return pos


def bone_lengths(positions: np.ndarray) -> np.ndarray:
    """Length of each bone: positions [..., 22, 3] -> [..., 21] (order of ``BONES``)."""
    positions = np.asarray(positions)
    return np.linalg.norm(positions[..., BONES[:, 1], :] - positions[..., BONES[:, 0], :], axis=-1)


def rest_bone_lengths(scale: float = 1.0) -> np.ndarray:
    """Bone lengths [21] of the rest skeleton at ``scale``."""
    return np.linalg.norm(REST_OFFSETS[1:], axis=-1) * scale


def axis_angle_to_matrix(axis_angle: np.ndarray) -> np.ndarray:
    """Rodrigues' formula: [..., 3] rotation vectors -> [..., 3, 3] matrices."""
    v = np.asarray(axis_angle, dtype=np.float64)
    theta = np.linalg.norm(v, axis=-1, keepdims=True)
    k = np.where(theta > 1e-12, v / np.maximum(theta, 1e-12), 0.0)
    kx, ky, kz = k[..., 0], k[..., 1], k[..., 2]
    zero = np.zeros_like(kx)
    K = np.stack([zero, -kz, ky, kz, zero, -kx, -ky, kx, zero], axis=-1).reshape(v.shape[:-1] + (3, 3))
    s = np.sin(theta)[..., None]
    c = np.cos(theta)[..., None]
    eye = np.broadcast_to(np.eye(3), K.shape)
    return eye + s * K + (1.0 - c) * (K @ K)


def height(positions: np.ndarray) -> float:
    """Standing height estimate of one pose [22, 3]: head joint height above the lowest foot joint."""
    positions = np.asarray(positions)
    feet = positions[[JOINT_INDEX["l_foot"], JOINT_INDEX["r_foot"], JOINT_INDEX["l_ankle"], JOINT_INDEX["r_ankle"]], 2]
    return float(positions[JOINT_INDEX["head"], 2] - feet.min())
