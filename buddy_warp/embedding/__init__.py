"""Interaction embedding: the motion VAE, hard-attention edge selection and the EIG it yields.

``graph_for_clip(clip, edges=4, seed=0, ...)`` is the entry for other parts (the transfer job,
the exports, ``train.embed``): a clip's graph, shipped, cached or built with the library MVAE, the
same for every caller. ``cache_dir()`` is where built models and graphs are kept.
"""

from buddy_warp.embedding.embed import EmbedConfig, build_eig, train_embedding
from buddy_warp.embedding.graphs import DEFAULT_EDGES, graph_for_clip, graph_key, ship_graphs
from buddy_warp.embedding.mvae import MVAE, MVAEConfig, library_mvae, load_mvae, mvae_key, train_mvae
from buddy_warp.embedding.reproducible import reproducible_torch
from buddy_warp.embedding.selector import ABLATION_VARIANTS, EdgeSelector, GraphVariant, InteractionPredictor
from buddy_warp.embedding.store import cache_dir

__all__ = [
    "ABLATION_VARIANTS",
    "DEFAULT_EDGES",
    "EdgeSelector",
    "EmbedConfig",
    "GraphVariant",
    "InteractionPredictor",
    "MVAE",
    "MVAEConfig",
    "build_eig",
    "cache_dir",
    "graph_for_clip",
    "graph_key",
    "library_mvae",
    "load_mvae",
    "mvae_key",
    "reproducible_torch",
    "ship_graphs",
    "train_embedding",
    "train_mvae",
]
