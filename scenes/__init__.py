"""Two-person interaction scenes: built-in procedural demonstrations and loaders for real data.

``generate(scene, seed)`` builds a seeded, deterministic clip of one of ``SCENE_NAMES`` (no
download needed); ``library()`` lists the (scene, seed) variants used as the default set;
``default_agents(scene)`` names the pair of embodiments each scene is transferred to. Real
captures load through ``scenes.interhuman.load_interhuman`` and ``scenes.bvh.load_bvh_pair``.
"""

from __future__ import annotations

import numpy as np

from buddy_warp.clip import InteractionClip
from buddy_warp.errors import BuddyError
from scenes.library import SCENES
from scenes.motion import FPS

SCENE_NAMES: tuple[str, ...] = tuple(SCENES)
#: Seeds of each scene in ``library()``: 5 scenes x 6 variants.
LIBRARY_SEEDS: tuple[int, ...] = (0, 1, 2, 3, 4, 5)

_DEFAULT_AGENTS: dict[str, tuple[str, str]] = {
    "circling": ("stretch", "stretch"),
    "handshake": ("stretch", "stretch"),
    "sparring": ("humanoid", "humanoid"),
    "dancing": ("humanoid", "child"),
    "rock_paper_scissors": ("go2ar", "go2ar"),
}


class UnknownSceneError(BuddyError):
    """A scene name that is not one of ``SCENE_NAMES``."""

    def __init__(self, name: object) -> None:
        super().__init__(f"unknown scene {name!r}; known scenes: {', '.join(SCENE_NAMES)}")


def _check(scene: str) -> None:
    if scene not in SCENES:
        raise UnknownSceneError(scene)


def generate(scene: str, seed: int = 0) -> InteractionClip:
    """The procedural clip of ``scene`` for ``seed`` (30 fps, 10-20 s; same seed, same clip)."""
    _check(scene)
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise BuddyError(f"seed must be a non-negative integer, got {seed!r}")
    rng = np.random.default_rng([SCENE_NAMES.index(scene), int(seed)])
    positions, meta = SCENES[scene](rng)
    meta = meta | {"seed": int(seed), "generator": "scenes.library"}
    return InteractionClip(positions=positions.astype(np.float32), fps=FPS, scene=scene, meta=meta, source=f"scenes.generate({scene!r}, seed={seed})")


def library() -> list[tuple[str, int]]:
    """The built-in demonstration set: (scene, seed) pairs, every scene with several seeds."""
    return [(scene, seed) for scene in SCENE_NAMES for seed in LIBRARY_SEEDS]


def default_agents(scene: str) -> tuple[str, str]:
    """The pair of embodiment names ``scene`` is transferred to by default."""
    _check(scene)
    return _DEFAULT_AGENTS[scene]


__all__ = ["SCENE_NAMES", "UnknownSceneError", "generate", "library", "default_agents", "LIBRARY_SEEDS"]
