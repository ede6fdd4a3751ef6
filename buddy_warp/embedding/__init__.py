"""Interaction embedding: the motion VAE, hard-attention edge selection and the EIG it yields.

``build_eig(clip, edges=4, ...)`` is the entry for other parts (the transfer job): it trains the
edge selection on a clip with the library's pretrained MVAE decoder and returns an
``EmbeddedGraph``.
"""

from buddy_warp.embedding.embed import EmbedConfig, build_eig, train_embedding
from buddy_warp.embedding.mvae import MVAE, MVAEConfig, library_mvae, load_mvae, train_mvae
from buddy_warp.embedding.selector import ABLATION_VARIANTS, EdgeSelector, GraphVariant, InteractionPredictor

__all__ = [
    "ABLATION_VARIANTS",
    "EdgeSelector",
    "EmbedConfig",
    "GraphVariant",
    "InteractionPredictor",
    "MVAE",
    "MVAEConfig",
    "build_eig",
    "library_mvae",
    "load_mvae",
    "train_embedding",
    "train_mvae",
]
