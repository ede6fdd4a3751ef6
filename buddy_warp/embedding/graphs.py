"""A scene's embedded interaction graph, the same for every entry point: ``graph_for_clip``.

Every caller (the transfer job, the exports, ``train.embed``) gets a clip's graph through
``graph_for_clip`` with the same defaults, so one clip gives one graph. A graph is addressed by its
content: the key hashes the clip (positions, fps, scene name), the number of edges, the embedding's
configuration (seed included) and the MVAE's weights, so the library needs no scene names. Lookup
order: shipped with the package (``store.SHIPPED_GRAPHS``), the user cache (``store.cache_dir()``),
else a build (``embed.build_eig``, reproducible on any thread count) written to the cache.
"""

from __future__ import annotations

import hashlib
import json
import re
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np

from buddy_warp.clip import InteractionClip
from buddy_warp.eig import EmbeddedGraph, load_eig
from buddy_warp.embedding import store
from buddy_warp.embedding.embed import EmbedConfig, build_eig
from buddy_warp.embedding.mvae import MVAE, MVAEConfig, library_mvae, model_digest, model_key, mvae_key
from buddy_warp.errors import BuddyError

#: edges of a scene's graph, the root edge included: the default of every entry point
DEFAULT_EDGES = 4


def graph_key(clip: InteractionClip, edges: int, config: EmbedConfig, mvae: MVAE) -> str:
    """What a built graph is a function of (16 hex digits): the clip, the edges, the embedding's
    configuration and the MVAE's weights."""
    settings = {"scene": clip.scene, "fps": float(clip.fps), "edges": int(edges), "embed": asdict(config),
                "mvae": model_digest(mvae)}
    digest = hashlib.sha1(np.ascontiguousarray(clip.positions, dtype=np.float32).tobytes())
    digest.update(json.dumps(settings, sort_keys=True).encode())
    return digest.hexdigest()[:16]


def graph_file_name(clip: InteractionClip, key: str) -> str:
    """``eig-<scene>-<key>.npz`` (the scene name only for a reader; the key addresses the graph)."""
    return f"eig-{re.sub(r'[^A-Za-z0-9_.-]', '_', clip.scene)}-{key}.npz"


def _settings(
    clip: InteractionClip, edges: int, seed: int, mvae: MVAE | None, training_clips: list[InteractionClip] | None,
    config: EmbedConfig | None, device: str, progress: bool,
) -> tuple[EmbedConfig, MVAE, str]:
    config = replace(EmbedConfig() if config is None else config, seed=seed)
    if mvae is None:
        mvae = library_mvae(training_clips, device=device, progress=progress)
    return config, mvae, graph_file_name(clip, graph_key(clip, edges, config, mvae))


def graph_for_clip(
    clip: InteractionClip,
    edges: int = DEFAULT_EDGES,
    seed: int = 0,
    rebuild: bool = False,
    progress: bool = True,
    mvae: MVAE | None = None,
    training_clips: list[InteractionClip] | None = None,
    config: EmbedConfig | None = None,
    device: str = "cpu",
) -> tuple[EmbeddedGraph, str]:
    """The embedded interaction graph of ``clip`` and where it came from: ``"shipped"``,
    ``"cache <path>"`` or ``"built, cached in <path>"``.

    ``mvae``: the decoder; default the library MVAE (``mvae.library_mvae(training_clips)``: the
    shipped one when it was trained on ``training_clips``, or, without them, the shipped one).
    ``config``: the embedding's training (default ``EmbedConfig()``; its seed is ``seed``).
    ``rebuild`` builds anew (and replaces the cached file) even where a graph is shipped or cached.
    """
    config, mvae, name = _settings(clip, edges, seed, mvae, training_clips, config, device, progress)
    shipped = store.SHIPPED_GRAPHS / name
    cached = store.cache_dir() / name
    if not rebuild:
        if shipped.is_file():
            return load_eig(shipped), "shipped"
        if cached.is_file():
            return load_eig(cached), f"cache {cached}"
    graph = build_eig(clip, edges, config, mvae, device, progress)
    graph.save(cached)
    return graph, f"built, cached in {cached}"


def ship_graphs(
    clips: list[InteractionClip], training_clips: list[InteractionClip], rebuild: bool = False,
    progress: bool = True,
) -> list[tuple[Path, str]]:
    """Write the default graph (``graph_for_clip``'s defaults, seed 0) of each of ``clips`` into
    ``store.SHIPPED_GRAPHS`` and remove the shipped graphs that are not among them.

    The library MVAE must be the shipped one of ``training_clips`` (else the shipped graphs would
    be built on another decoder than the one users look them up with). Returns (path, source) per
    clip, source as ``graph_for_clip`` says it.
    """
    if not store.SHIPPED_MVAE.is_file() or model_key(store.SHIPPED_MVAE) != mvae_key(MVAEConfig(), training_clips):
        raise BuddyError(f"{store.SHIPPED_MVAE} is missing or was not trained on these clips: "
                         "ship the MVAE first (python -m train.mvae --ship)")
    mvae = library_mvae(training_clips, progress=progress)
    written = []
    for clip in clips:
        _, _, name = _settings(clip, DEFAULT_EDGES, 0, mvae, None, None, "cpu", progress)
        graph, source = graph_for_clip(clip, rebuild=rebuild, progress=progress, mvae=mvae)
        path = graph.save(store.SHIPPED_GRAPHS / name) if source != "shipped" else store.SHIPPED_GRAPHS / name
        written.append((path, source))
    keep = {path.name for path, _ in written}
    for stale in store.SHIPPED_GRAPHS.glob("eig-*.npz"):
        if stale.name not in keep:
            stale.unlink()
    return written
