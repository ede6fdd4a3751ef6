"""What a scene's embedded graph holds: the edges it picks and how often, by body region, and how
much of the demonstration's contact it covers (``contact``).

``graph_report`` summarises one graph; ``report_markdown`` turns the summaries of several scenes
into the tables of ``docs/embedding.md``.
"""

from __future__ import annotations

from collections import Counter

import numpy as np

from buddy_warp.eig import EmbeddedGraph
from buddy_warp.embedding.ablation import BODY_REGIONS, edge_region_counts
from buddy_warp.embedding.contact import contact_coverage, reach_coverage
from buddy_warp.skeleton import JOINT_NAMES

WRISTS = ("l_wrist", "r_wrist")


def region_pairs(counts: np.ndarray) -> list[tuple[str, float]]:
    """[4, 4] counts (character 1's region, character 2's) -> (``"a-b"``, frequency) of each
    unordered region pair, most frequent first."""
    names = list(BODY_REGIONS)
    total = counts.sum()
    pairs = {}
    for r in range(len(names)):
        for c in range(r, len(names)):
            value = counts[r, c] + (counts[c, r] if c != r else 0.0)
            pairs[f"{names[r]}-{names[c]}"] = float(value / total) if total > 0 else 0.0
    return sorted(pairs.items(), key=lambda item: -item[1])


def graph_report(graph: EmbeddedGraph, top: int = 6) -> dict:
    """The summary of one graph on its own demonstration.

    ``edges``: the ``top`` most frequent learned edges (edge 0, the root edge, left out) as
    [``"i-j"`` (joint of character 1 - joint of character 2), frames]; ``frames``; ``regions``: [4][4]
    counts of every edge, the root edge included, by (character 1's region, character 2's);
    ``contact``: coverage of touching joints (10 cm, with skeleton neighbours); ``hand_contact``:
    of the frames where a wrist touches a wrist, those with a wrist-wrist edge; ``wrist_reach``:
    of the times a wrist is within 25 cm of the partner, those with an edge on that wrist. Each
    coverage as [covered, asked].
    """
    positions, ei = graph.clip.positions, graph.edge_index
    learned = Counter(f"{JOINT_NAMES[i]}-{JOINT_NAMES[j]}" for i, j in ei[:, 1:].reshape(-1, 2))
    cover = {
        "contact": contact_coverage(positions, ei),
        "hand_contact": contact_coverage(positions, ei, joints=WRISTS, neighbours=False),
        "wrist_reach": reach_coverage(positions, ei, WRISTS, radius=0.25),
    }
    return {
        "scene": graph.scene,
        "frames": graph.num_frames,
        "edges": [[name, n] for name, n in learned.most_common(top)],
        "regions": edge_region_counts(ei).tolist(),
        **{key: [c.covered, c.asked] for key, c in cover.items()},
    }


def _share(pair: list[int]) -> str:
    covered, asked = pair
    return f"{covered}/{asked} ({100.0 * covered / asked:.0f}%)" if asked else "no such frame"


def report_markdown(reports: list[dict]) -> str:
    """The per-scene table (edges, coverage) and the region pairs over all scenes, as markdown."""
    lines = ["| scene | frames | learned edges (character 1 - character 2: frames) | hand contact: wrist-wrist edge "
             "| contact within 10 cm: edge there | wrist within 25 cm: edge on it |",
             "| --- | --- | --- | --- | --- | --- |"]
    for r in reports:
        edges = ", ".join(f"`{name}` {n}" for name, n in r["edges"])
        lines.append(f"| {r['scene']} | {r['frames']} | {edges} | {_share(r['hand_contact'])} | "
                     f"{_share(r['contact'])} | {_share(r['wrist_reach'])} |")
    total = sum(np.asarray(r["regions"]) for r in reports)
    root = np.zeros_like(total)
    root[0, 0] = sum(r["frames"] for r in reports)
    lines += ["", "| region pair | all edges | learned edges (root edge left out) |", "| --- | --- | --- |"]
    learned = dict(region_pairs(total - root))
    for name, value in region_pairs(total):
        lines.append(f"| {name} | {value:.3f} | {learned[name]:.3f} |")
    return "\n".join(lines) + "\n"
