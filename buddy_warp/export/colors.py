"""Colours shared by the USD and rerun exports: one per person, one per agent, one per graph edge.

An edge keeps its colour over time and across files: it is a function of the edge's identity
``e = i * 22 + j`` (vertex i of person a, vertex j of person b), not of its slot in the graph.
"""

from __future__ import annotations

import colorsys

import numpy as np

from buddy_warp.skeleton import NUM_JOINTS

PERSON_COLORS: tuple[tuple[float, float, float], ...] = ((0.20, 0.50, 0.90), (0.90, 0.35, 0.25))
AGENT_COLORS: tuple[tuple[float, float, float], ...] = ((0.30, 0.60, 0.85), (0.90, 0.55, 0.25))
ROOT_EDGE_COLOR = (0.95, 0.95, 0.95)
GOLDEN_RATIO_CONJUGATE = 0.618033988749895  # spreads consecutive hues far apart


def edge_colors(edge_index: np.ndarray) -> np.ndarray:
    """RGB in [0, 1] for edges [..., 2] (vertex of person a, vertex of person b) -> float32 [..., 3].

    The root edge (pelvis-pelvis) is near-white; every other edge gets a hue from its identity.
    """
    edge_index = np.asarray(edge_index)
    ident = edge_index[..., 0].astype(np.int64) * NUM_JOINTS + edge_index[..., 1]
    flat = ident.reshape(-1)
    out = np.empty((flat.shape[0], 3), dtype=np.float32)
    for n, e in enumerate(flat):
        if e == 0:
            out[n] = ROOT_EDGE_COLOR
        else:
            out[n] = colorsys.hsv_to_rgb((e * GOLDEN_RATIO_CONJUGATE) % 1.0, 0.85, 0.95)
    return out.reshape(edge_index.shape[:-1] + (3,))
