"""Which point of an embodiment stands for each of the 22 SMPL joints: the automated vertex assignment.

The paper's rule, made deterministic. In both neutral poses (the SMPL rest T-pose and the
embodiment's neutral pose), each end effector has a vector from its root. End effectors are matched
by role (head, hand, foot; a body that lacks a role offers all its end effectors instead): among the
pairs of one role, the pair with the largest inner product of root-to-end-effector vectors is assigned
first, then the next among the unassigned, so each embodiment end effector is taken once while enough
exist; human end effectors left over (two hands, one arm) share their best one. The remaining joints
follow their order along the chain from the end effector: the k-th joint up the human chain takes the
k-th vertex up the embodiment chain, and a human chain longer than the embodiment's maps its extra
inner joints to the innermost vertex of that chain. The pelvis maps to the embodiment's root.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from buddy_warp import skeleton
from buddy_warp.embodiments.catalog import get_embodiment
from buddy_warp.embodiments.embodiment import Embodiment
from buddy_warp.embodiments.humanoid import HUMAN_END_EFFECTOR_ROLES

ROLES: tuple[str, ...] = ("head", "hand", "foot")


@dataclass(frozen=True)
class VertexCorrespondence:
    """For each SMPL joint, the embodiment vertex that stands for it.

    ``vertex``: [22] vertex names; ``body``: [22] body names; ``body_index`` [22] int32 body index
    within one agent (add the agent's first body index in the world); ``offset`` [22, 3] float32 point
    in that body's frame (m); ``end_effectors``: SMPL end effector -> embodiment end-effector vertex.
    """

    embodiment: str
    vertex: tuple[str, ...]
    body: tuple[str, ...]
    body_index: np.ndarray
    offset: np.ndarray
    end_effectors: dict[str, str]

    def table(self) -> str:
        """The assignment as a text table, one SMPL joint a line."""
        lines = [f"{'SMPL joint':<12} {'vertex':<14} {'body':<14} offset (m)"]
        for j, name in enumerate(skeleton.JOINT_NAMES):
            off = " ".join(f"{v:+.3f}" for v in self.offset[j])
            lines.append(f"{name:<12} {self.vertex[j]:<14} {self.body[j]:<14} {off}")
        return "\n".join(lines)


def _human_chains() -> dict[str, list[str]]:
    """Each SMPL end effector's chain up to (not including) the pelvis.

    A joint belongs to the first chain reaching it, in the order of ``skeleton.END_EFFECTORS`` (the
    head's chain takes the spine).
    """
    claimed: set[str] = set()
    chains = {}
    for ee in skeleton.END_EFFECTORS:
        chain = []
        j = skeleton.JOINT_INDEX[ee]
        while skeleton.PARENTS[j] >= 0 and skeleton.JOINT_NAMES[j] not in claimed:
            chain.append(skeleton.JOINT_NAMES[j])
            claimed.add(skeleton.JOINT_NAMES[j])
            j = skeleton.PARENTS[j]
        chains[ee] = chain
    return chains


def _embodiment_chain(embodiment: Embodiment, vertex: str) -> list[str]:
    """Vertices from ``vertex`` up to (not including) the root vertex."""
    chain = []
    v = embodiment.vertex(vertex)
    while v.parent is not None:
        chain.append(v.name)
        v = embodiment.vertex(v.parent)
    return chain


def match_end_effectors(embodiment: Embodiment) -> dict[str, str]:
    """SMPL end effector -> embodiment end-effector vertex, by role and root-vector inner product."""
    human = skeleton.rest_positions()
    human_vec = {e: human[skeleton.JOINT_INDEX[e]] - human[0] for e in skeleton.END_EFFECTORS}
    positions = embodiment.neutral.vertex_positions
    root = embodiment.root_vertex
    emb_vec = {e.vertex: positions[e.vertex] - positions[root] for e in embodiment.end_effectors}
    assignment: dict[str, str] = {}
    for role in ROLES:
        humans = [e for e in skeleton.END_EFFECTORS if HUMAN_END_EFFECTOR_ROLES[e] == role]
        candidates = [e.vertex for e in embodiment.end_effectors if e.role == role]
        if not candidates:
            candidates = [e.vertex for e in embodiment.end_effectors]
        free = list(candidates)
        pending = list(humans)
        while pending and free:
            # The globally best remaining pair first; ties go to the earlier name in declaration order.
            h, e = max(
                ((h, e) for h in pending for e in free),
                key=lambda p: (float(human_vec[p[0]] @ emb_vec[p[1]]), -pending.index(p[0]), -free.index(p[1])),
            )
            assignment[h] = e
            pending.remove(h)
            free.remove(e)
        for h in pending:
            assignment[h] = max(candidates, key=lambda e: (float(human_vec[h] @ emb_vec[e]), -candidates.index(e)))
    return {e: assignment[e] for e in skeleton.END_EFFECTORS}


def correspond(embodiment: Embodiment | str) -> VertexCorrespondence:
    """The vertex correspondence of the SMPL demonstrator to ``embodiment`` (deterministic)."""
    if isinstance(embodiment, str):
        embodiment = get_embodiment(embodiment)
    root = embodiment.root_vertex
    end_effectors = match_end_effectors(embodiment)
    vertex = {"pelvis": root}
    for ee, human_chain in _human_chains().items():
        emb_chain = _embodiment_chain(embodiment, end_effectors[ee]) or [root]
        for k, joint in enumerate(human_chain):
            vertex[joint] = emb_chain[min(k, len(emb_chain) - 1)]
    names = tuple(vertex[j] for j in skeleton.JOINT_NAMES)
    bodies = tuple(embodiment.vertex(v).body for v in names)
    return VertexCorrespondence(
        embodiment=embodiment.name,
        vertex=names,
        body=bodies,
        body_index=np.array([embodiment.body_index(b) for b in bodies], dtype=np.int32),
        offset=np.array([embodiment.vertex(v).offset for v in names], dtype=np.float32),
        end_effectors=end_effectors,
    )
