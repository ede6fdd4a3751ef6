"""Which point of an embodiment stands for each of the 22 SMPL joints: the public name of
:mod:`buddy_warp.embodiments.correspondence`, where the vertex assignment lives beside the bodies."""

from buddy_warp.embodiments.correspondence import (
    HUMAN_END_EFFECTOR_ROLES,
    ROLES,
    VertexCorrespondence,
    correspond,
    match_end_effectors,
)

__all__ = ["HUMAN_END_EFFECTOR_ROLES", "ROLES", "VertexCorrespondence", "correspond", "match_end_effectors"]
