"""The Embedded Interaction Graph (EIG) file: the sparse graph learned from a demonstration.

``eig.npz`` holds ``edge_index`` int32 [T, k, 2] (vertex i of character 1, vertex j of character 2;
edge 0 is the root edge (0, 0) at every frame), ``features`` float32 [T, k, 6]
(``p2_j - p1_i``, then ``(p1_i + p2_j) / 2``), the demonstration ``positions`` [T, 2, 22, 3],
``fps`` and ``scene``. See DESIGN.md.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from buddy_warp.atomic import atomic_path
from buddy_warp.clip import ClipError, InteractionClip
from buddy_warp.skeleton import NUM_JOINTS


@dataclass(frozen=True)
class EmbeddedGraph:
    """A time-varying sparse interaction graph and its reference features."""

    edge_index: np.ndarray  # int32 [T, k, 2]
    features: np.ndarray  # float32 [T, k, 6]
    clip: InteractionClip

    def __post_init__(self) -> None:
        ei = np.asarray(self.edge_index)
        ft = np.asarray(self.features)
        T = self.clip.num_frames
        src = self.clip.source
        if ei.ndim != 3 or ei.shape[0] != T or ei.shape[2] != 2:
            raise ClipError(f"{src}: edge_index must have shape [{T}, k, 2], got {list(ei.shape)}")
        if ft.shape != ei.shape[:2] + (6,):
            raise ClipError(f"{src}: features must have shape {list(ei.shape[:2]) + [6]}, got {list(ft.shape)}")
        if ei.min() < 0 or ei.max() >= NUM_JOINTS:
            raise ClipError(f"{src}: edge_index must lie in [0, {NUM_JOINTS - 1}]")
        if not np.all(ei[:, 0] == 0):
            raise ClipError(f"{src}: edge 0 must be the root edge (0, 0) at every frame")
        if not np.all(np.isfinite(ft)):
            raise ClipError(f"{src}: features hold a non-finite value")
        object.__setattr__(self, "edge_index", np.ascontiguousarray(ei, dtype=np.int32))
        object.__setattr__(self, "features", np.ascontiguousarray(ft, dtype=np.float32))

    @property
    def num_edges(self) -> int:
        return int(self.edge_index.shape[1])

    @property
    def num_frames(self) -> int:
        return int(self.edge_index.shape[0])

    @property
    def fps(self) -> float:
        return self.clip.fps

    @property
    def scene(self) -> str:
        return self.clip.scene

    @staticmethod
    def features_at(positions: np.ndarray, edge_index: np.ndarray) -> np.ndarray:
        """Reference edge features from positions [T, 2, 22, 3] and edge_index [T, k, 2] -> [T, k, 6]
        (NumPy; the batched path on simulation state is ``kernels.interaction_graph``)."""
        t = np.arange(positions.shape[0])[:, None]
        p1 = positions[t, 0, edge_index[..., 0]]
        p2 = positions[t, 1, edge_index[..., 1]]
        return np.concatenate([p2 - p1, 0.5 * (p1 + p2)], axis=-1).astype(np.float32)

    @classmethod
    def from_edges(cls, clip: InteractionClip, edge_index: np.ndarray) -> "EmbeddedGraph":
        """Build the graph whose features are the full graph's at ``edge_index``."""
        edge_index = np.asarray(edge_index, dtype=np.int32)
        return cls(edge_index, cls.features_at(clip.positions.astype(np.float64), edge_index), clip)

    def save(self, path: str | os.PathLike) -> Path:
        path = Path(path)
        with atomic_path(path, suffix=".npz") as tmp:
            np.savez(
                tmp,
                edge_index=self.edge_index,
                features=self.features,
                positions=self.clip.positions,
                fps=np.float64(self.clip.fps),
                scene=np.str_(self.clip.scene),
            )
        return path


def load_eig(path: str | os.PathLike) -> EmbeddedGraph:
    """Read an ``eig.npz``; a malformed file raises ``ClipError`` naming it."""
    path = Path(path)
    if not path.is_file():
        raise ClipError(f"{path}: no such file")
    try:
        with np.load(path, allow_pickle=False) as data:
            missing = [k for k in ("edge_index", "features", "positions", "fps", "scene") if k not in data.files]
            if missing:
                raise ClipError(f"{path}: not an EIG file, missing {', '.join(missing)}")
            clip = InteractionClip(data["positions"], float(data["fps"]), str(data["scene"]), source=str(path))
            return EmbeddedGraph(data["edge_index"], data["features"], clip)
    except ClipError:
        raise
    except (OSError, ValueError, EOFError) as exc:
        raise ClipError(f"{path}: not a readable .npz file ({exc})") from None
