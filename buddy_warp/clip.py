"""Two-person interaction clips: the demonstration data model and its ``.npz`` file format.

A clip holds ``positions`` float32 [T, 2, 22, 3] (Z-up, metres, SMPL joint order of
``buddy_warp.skeleton``), ``fps`` and the ``scene`` name, plus free-form metadata. It is validated
on construction; a violation raises ``ClipError`` naming the source and the problem.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from buddy_warp.atomic import atomic_path
from buddy_warp.errors import BuddyError
from buddy_warp.skeleton import NUM_JOINTS


class ClipError(BuddyError):
    """A clip or clip file that violates the data model."""


@dataclass(frozen=True)
class InteractionClip:
    """A two-person demonstration. positions: float32 [T, 2, 22, 3]."""

    positions: np.ndarray
    fps: float
    scene: str
    meta: dict[str, Any] = field(default_factory=dict)
    source: str = "<memory>"

    def __post_init__(self) -> None:
        pos = np.asarray(self.positions)
        where = self.source
        if pos.ndim != 4 or pos.shape[1:] != (2, NUM_JOINTS, 3):
            raise ClipError(f"{where}: positions must have shape [T, 2, {NUM_JOINTS}, 3], got {list(pos.shape)}")
        if not np.issubdtype(pos.dtype, np.floating):
            raise ClipError(f"{where}: positions must be floating point, got {pos.dtype}")
        if pos.shape[0] < 2:
            raise ClipError(f"{where}: a clip needs at least 2 frames, got {pos.shape[0]}")
        if not np.all(np.isfinite(pos)):
            bad = np.argwhere(~np.isfinite(pos))[0]
            raise ClipError(f"{where}: positions hold a non-finite value (first at frame {bad[0]}, person {bad[1]}, joint {bad[2]})")
        try:
            fps = float(self.fps)
        except (TypeError, ValueError):
            raise ClipError(f"{where}: fps must be a number, got {self.fps!r}") from None
        if not np.isfinite(fps) or fps <= 0:
            raise ClipError(f"{where}: fps must be positive and finite, got {self.fps!r}")
        if not isinstance(self.scene, str) or not self.scene:
            raise ClipError(f"{where}: scene must be a non-empty string, got {self.scene!r}")
        object.__setattr__(self, "positions", np.ascontiguousarray(pos, dtype=np.float32))
        object.__setattr__(self, "fps", fps)

    @property
    def num_frames(self) -> int:
        return int(self.positions.shape[0])

    @property
    def duration(self) -> float:
        """Seconds from the first to the last frame."""
        return (self.num_frames - 1) / self.fps

    def save(self, path: str | os.PathLike) -> Path:
        """Write the clip as ``.npz`` (atomically). Returns the path."""
        path = Path(path)
        with atomic_path(path, suffix=".npz") as tmp:
            np.savez(
                tmp,
                positions=self.positions,
                fps=np.float64(self.fps),
                scene=np.str_(self.scene),
                meta=np.str_(json.dumps(self.meta, sort_keys=True, default=str)),
            )
        return path


def load_clip(path: str | os.PathLike) -> InteractionClip:
    """Read a clip ``.npz`` (``positions``, ``fps``, ``scene``, optional ``meta``)."""
    path = Path(path)
    if not path.is_file():
        raise ClipError(f"{path}: no such file")
    try:
        with np.load(path, allow_pickle=False) as data:
            missing = [k for k in ("positions", "fps", "scene") if k not in data.files]
            if missing:
                raise ClipError(f"{path}: not a clip file, missing {', '.join(missing)}")
            positions = data["positions"]
            fps = data["fps"]
            scene = str(data["scene"])
            meta = json.loads(str(data["meta"])) if "meta" in data.files else {}
    except ClipError:
        raise
    except (OSError, ValueError, EOFError) as exc:
        raise ClipError(f"{path}: not a readable .npz file ({exc})") from None
    if np.ndim(fps) != 0:
        raise ClipError(f"{path}: fps must be a scalar, got shape {list(np.shape(fps))}")
    return InteractionClip(positions=positions, fps=float(fps), scene=scene, meta=meta, source=str(path))
