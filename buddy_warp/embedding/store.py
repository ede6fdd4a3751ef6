"""Where the embedding's models and graphs are kept: shipped with the package, or in the user cache.

Lookups go shipped first (``buddy_warp/assets``: the library MVAE and the built-in scenes' graphs,
made by ``python -m train.mvae --ship`` and ``python -m train.embed ship``), then the user cache
(``$BUDDY_WARP_CACHE`` or ``~/.cache/buddy_warp``), then a build that is written to the cache.
"""

from __future__ import annotations

import os
from pathlib import Path

ASSET_DIR = Path(__file__).resolve().parents[1] / "assets"
SHIPPED_MVAE = ASSET_DIR / "mvae.pt"
SHIPPED_GRAPHS = ASSET_DIR / "graphs"


def cache_dir() -> Path:
    """The user cache of built models and graphs: ``$BUDDY_WARP_CACHE`` or ``~/.cache/buddy_warp``."""
    return Path(os.environ.get("BUDDY_WARP_CACHE", Path.home() / ".cache" / "buddy_warp"))
