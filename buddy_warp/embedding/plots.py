"""Figures of the embedding: selected edges over time, the ablation bars and curves, the region heat map."""

from __future__ import annotations

import os

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from buddy_warp.atomic import atomic_path  # noqa: E402
from buddy_warp.eig import EmbeddedGraph  # noqa: E402
from buddy_warp.skeleton import JOINT_NAMES  # noqa: E402


def _save(fig: plt.Figure, path: str | os.PathLike) -> None:
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, bbox_inches="tight")
    plt.close(fig)


def plot_selected_edges(eig: EmbeddedGraph, path: str | os.PathLike) -> None:
    """One row per distinct edge ever selected; a mark at each frame a head selects it, coloured by head."""
    ei = eig.edge_index  # [T, k, 2]
    pairs = sorted({(int(i), int(j)) for i, j in ei.reshape(-1, 2)})
    row = {p: r for r, p in enumerate(pairs)}
    seconds = np.arange(eig.num_frames) / eig.fps
    fig, ax = plt.subplots(figsize=(10, min(1.5 + 0.28 * len(pairs), 30.0)))
    for h in range(eig.num_edges):
        rows = [row[(int(i), int(j))] for i, j in ei[:, h]]
        ax.scatter(seconds, rows, s=6, marker="s", label=f"head {h}" + (" (root)" if h == 0 else ""))
    ax.set_yticks(range(len(pairs)), [f"{JOINT_NAMES[i]} - {JOINT_NAMES[j]}" for i, j in pairs], fontsize=8)
    ax.set_xlabel("time (s)")
    ax.set_title(f"{eig.scene}: selected edges (character 1 vertex - character 2 vertex)")
    ax.legend(loc="upper right", fontsize=7, ncol=min(eig.num_edges, 4))
    _save(fig, path)


def plot_ablation(result: dict, names: list[str], path: str | os.PathLike) -> None:
    """Bar chart of the mean rollout MSE per variant and the per-frame curves."""
    fig, (bars, curves) = plt.subplots(1, 2, figsize=(11, 4))
    values = [result[n] for n in names]
    std = [result.get("std", {}).get(n, 0.0) for n in names]
    bars.bar(names, values, yerr=std, capsize=3, color=["#888" if n in ("E0", "ER") else "#3b75af" for n in names])
    bars.set_ylabel("rollout MSE of world joint positions (m$^2$)")
    seeds = len(result.get("seeds", [])) or 1
    bars.set_title(f"ablation: mean over rollout frames and {seeds} seed(s) (bars: std over seeds)")
    for n in names:
        curves.plot(np.arange(1, len(result["curves"][n]) + 1), result["curves"][n], label=n)
    curves.set_xlabel("rollout frame")
    curves.set_ylabel("MSE (m$^2$)")
    curves.set_yscale("log")
    curves.legend()
    curves.set_title("per-frame error")
    _save(fig, path)


def plot_region_heatmap(
    regions: dict[str, list], region_names: list[str], path: str | os.PathLike, columns: int = 6,
    own: str = "own region", partner: str = "partner's region",
) -> None:
    """Heat maps of edge selection frequency by body region, one per entry of ``regions`` (a variant
    with learned heads, or a scene), ``columns`` to a row; counts are normalised to frequencies."""
    names = list(regions)
    cols = max(min(len(names), columns), 1)
    rows = max(-(-len(names) // cols), 1)
    fig, axes = plt.subplots(rows, cols, figsize=(4.8 * cols, 3.8 * rows), squeeze=False, layout="constrained")
    for ax in axes.flat[len(names):]:
        ax.axis("off")
    for ax, name in zip(axes.flat, names):
        freq = np.asarray(regions[name], dtype=float)
        freq = freq / freq.sum() if freq.sum() > 0 else freq
        im = ax.imshow(freq, cmap="viridis", vmin=0.0)
        ax.set_xticks(range(len(region_names)), region_names)
        ax.set_yticks(range(len(region_names)), region_names)
        ax.set_xlabel(partner)
        ax.set_ylabel(own)
        for (r, c), v in np.ndenumerate(freq):
            ax.text(c, r, f"{v:.2f}", ha="center", va="center", color="w" if v < freq.max() / 2 else "k", fontsize=8)
        ax.set_title(f"{name}: edge frequency")
        fig.colorbar(im, ax=ax, fraction=0.046)
    _save(fig, path)
