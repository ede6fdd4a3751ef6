"""Loader for InterHuman two-person captures (downloaded by the user) and the canonical frame.

InterHuman stores each clip as ``DIR/person1/ID.npy`` and ``DIR/person2/ID.npy``: float32
[T, 492] at 30 fps, Z-up metres, whose columns 0:66 are the 22 SMPL joint positions, joint-major
(joint j at columns 3j:3j+3). Those columns are loaded exactly; ``canonical=True`` moves the pair
rigidly so the feet stand on the floor, person 1's first pelvis is at the xy origin and person 1
faces +X.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from buddy_warp.clip import InteractionClip
from buddy_warp.errors import BuddyError
from buddy_warp.skeleton import JOINT_INDEX, NUM_JOINTS

INTERHUMAN_FPS = 30.0
INTERHUMAN_COLUMNS = 492
#: Fraction of frames whose lowest foot may be below the floor of ``canonical_frame``.
FLOOR_QUANTILE = 0.1
_FOOT_JOINTS = [JOINT_INDEX[n] for n in ("l_ankle", "r_ankle", "l_foot", "r_foot")]


class InterHumanError(BuddyError):
    """An InterHuman clip that is missing or malformed."""


def _load_person(path: Path) -> np.ndarray:
    if not path.is_file():
        raise InterHumanError(f"{path}: no such file")
    try:
        data = np.load(path, allow_pickle=False)
    except (OSError, ValueError, EOFError) as exc:
        raise InterHumanError(f"{path}: not a readable .npy file ({exc})") from None
    if data.ndim != 2 or data.shape[1] != INTERHUMAN_COLUMNS:
        raise InterHumanError(f"{path}: expected an array of T x {INTERHUMAN_COLUMNS} columns, got shape {list(data.shape)}")
    if not np.issubdtype(data.dtype, np.number):
        raise InterHumanError(f"{path}: expected numbers, got dtype {data.dtype}")
    joints = data[:, : 3 * NUM_JOINTS]
    if not np.all(np.isfinite(joints)):
        frame = int(np.argwhere(~np.isfinite(joints))[0, 0])
        raise InterHumanError(f"{path}: joint positions hold NaN or inf (first at frame {frame})")
    if data.shape[0] < 2:
        raise InterHumanError(f"{path}: a clip needs at least 2 frames, got {data.shape[0]}")
    return joints.reshape(-1, NUM_JOINTS, 3).astype(np.float32)


def facing_angle(pose: np.ndarray) -> float:
    """Heading (rad about +Z) of one pose [22, 3]: forward is the left-pointing across-vector of
    hips and shoulders turned -90 degrees (the skeleton faces +X with its left at +Y)."""
    j = JOINT_INDEX
    across = (pose[j["l_hip"]] - pose[j["r_hip"]]) + (pose[j["l_shoulder"]] - pose[j["r_shoulder"]])
    return float(np.arctan2(-across[0], across[1]))


def canonical_frame(positions: np.ndarray) -> np.ndarray:
    """Move a pair [T, 2, 22, 3] rigidly: the floor onto z = 0, person 1's first pelvis to the xy
    origin, person 1's first heading to +X. Returns float32 [T, 2, 22, 3].

    The floor is the height the lowest foot joint of each frame keeps in all but ``FLOOR_QUANTILE``
    of the frames, so a few frames with a foot through the floor (capture errors) do not lift the pair."""
    pos = np.asarray(positions, dtype=np.float64)
    angle = facing_angle(pos[0, 0])
    c, s = np.cos(-angle), np.sin(-angle)
    turn = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    origin = np.array([pos[0, 0, 0, 0], pos[0, 0, 0, 1], np.quantile(pos[:, :, _FOOT_JOINTS, 2].min(axis=(1, 2)), FLOOR_QUANTILE)])
    return ((pos - origin) @ turn.T).astype(np.float32)


def load_interhuman(directory: str | os.PathLike, clip_id: str, canonical: bool = False) -> InteractionClip:
    """Load InterHuman clip ``clip_id`` from ``directory`` (``person1/ID.npy``, ``person2/ID.npy``).

    Returns a clip with positions [T, 2, 22, 3] equal to columns 0:66 of each file (or moved into
    the canonical frame). Raises ``InterHumanError`` naming the file on any problem.
    """
    directory = Path(directory)
    if not directory.is_dir():
        raise InterHumanError(f"{directory}: no such directory")
    clip_id = str(clip_id)
    paths = [directory / f"person{k}" / f"{clip_id}.npy" for k in (1, 2)]
    people = [_load_person(p) for p in paths]
    if people[0].shape[0] != people[1].shape[0]:
        raise InterHumanError(f"{paths[1]}: {people[1].shape[0]} frames, but {paths[0]} has {people[0].shape[0]}")
    positions = np.stack(people, axis=1)
    if canonical:
        positions = canonical_frame(positions)
    meta = {"source": "interhuman", "clip_id": clip_id, "canonical": bool(canonical), "files": [str(p) for p in paths]}
    return InteractionClip(positions=positions, fps=INTERHUMAN_FPS, scene=f"interhuman:{clip_id}", meta=meta, source=str(paths[0]))
