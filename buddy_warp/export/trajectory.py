"""Simulated bodies over time: the body trajectory that the USD and rerun exports draw.

An ``AgentTrajectory`` is one agent of a Newton world: its bodies (names), the primitive
collision shapes attached to them (type, scale, pose in the body frame, as in Newton's
``model.shape_*`` arrays) and the world transform of every body at every frame, ``body_q``
[T, bodies, 7] (px, py, pz, qx, qy, qz, qw; Newton's ``wp.transform`` layout). It knows no
simulator: ``agent_trajectories_from_model`` cuts it out of a finalized Newton model.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from buddy_warp.errors import BuddyError

# newton.GeoType values of the primitives the exports draw; meshes and height fields are skipped.
GEO_PLANE = 1
GEO_SPHERE = 3
GEO_CAPSULE = 4
GEO_ELLIPSOID = 5
GEO_CYLINDER = 6
GEO_BOX = 7
GEO_CONE = 9
PRIMITIVE_GEO_TYPES: frozenset[int] = frozenset(
    {GEO_PLANE, GEO_SPHERE, GEO_CAPSULE, GEO_ELLIPSOID, GEO_CYLINDER, GEO_BOX, GEO_CONE}
)
# newton.ShapeFlags.COLLIDE_SHAPES: the shape takes part in contacts.
COLLIDE_SHAPES_FLAG = 2


class TrajectoryError(BuddyError):
    """A body trajectory whose arrays disagree in shape or hold non-finite values."""


@dataclass(frozen=True)
class AgentTrajectory:
    """One agent's bodies, their collision shapes, and their world transforms per frame.

    name: prim/entity name of the agent (``agent0_stretch``); embodiment: its embodiment name.
    body_names: [bodies]; body_q: float32 [T, bodies, 7] world transforms (position, quaternion xyzw).
    shape_body: int32 [S] index into ``body_names``; shape_type: int32 [S] ``newton.GeoType``;
    shape_scale: float32 [S, 3] (Newton's meaning per type: box half extents, sphere radius,
    capsule/cylinder/cone radius and half height along local Z); shape_transform: float32 [S, 7]
    pose of the shape in its body's frame.
    """

    name: str
    embodiment: str
    body_names: tuple[str, ...]
    body_q: np.ndarray
    shape_body: np.ndarray
    shape_type: np.ndarray
    shape_scale: np.ndarray
    shape_transform: np.ndarray

    def __post_init__(self) -> None:
        nb = len(self.body_names)
        q = np.asarray(self.body_q, dtype=np.float32)
        where = f"agent {self.name!r}"
        if q.ndim != 3 or q.shape[1:] != (nb, 7):
            raise TrajectoryError(f"{where}: body_q must have shape [T, {nb}, 7], got {list(q.shape)}")
        if not np.all(np.isfinite(q)):
            bad = np.argwhere(~np.isfinite(q))[0]
            raise TrajectoryError(f"{where}: body_q holds a non-finite value (first at frame {bad[0]}, body {bad[1]})")
        sb = np.asarray(self.shape_body, dtype=np.int32).reshape(-1)
        n = sb.shape[0]
        st = np.asarray(self.shape_type, dtype=np.int32).reshape(-1)
        ss = np.asarray(self.shape_scale, dtype=np.float32).reshape(-1, 3)
        sx = np.asarray(self.shape_transform, dtype=np.float32).reshape(-1, 7)
        if not (st.shape[0] == ss.shape[0] == sx.shape[0] == n):
            lengths = (n, st.shape[0], ss.shape[0], sx.shape[0])
            raise TrajectoryError(f"{where}: shape_body, shape_type, shape_scale, shape_transform lengths differ {lengths}")
        if n and (sb.min() < 0 or sb.max() >= nb):
            raise TrajectoryError(f"{where}: shape_body must index its {nb} bodies")
        unknown = sorted(set(st.tolist()) - PRIMITIVE_GEO_TYPES)
        if unknown:
            raise TrajectoryError(f"{where}: shape types {unknown} are not primitives the export draws")
        norms = np.linalg.norm(q[..., 3:], axis=-1)
        if np.any(np.abs(norms - 1.0) > 1e-3):
            raise TrajectoryError(f"{where}: body_q quaternions must be unit length")
        object.__setattr__(self, "body_q", np.ascontiguousarray(q))
        object.__setattr__(self, "shape_body", sb)
        object.__setattr__(self, "shape_type", st)
        object.__setattr__(self, "shape_scale", ss)
        object.__setattr__(self, "shape_transform", sx)
        object.__setattr__(self, "body_names", tuple(str(b) for b in self.body_names))

    @property
    def num_frames(self) -> int:
        return int(self.body_q.shape[0])

    @property
    def num_bodies(self) -> int:
        return len(self.body_names)


def agent_trajectory_from_model(
    model, body_q: np.ndarray, bodies: Sequence[int], name: str, embodiment: str
) -> AgentTrajectory:
    """Cut one agent out of a finalized ``newton.Model``.

    body_q: [T, model.body_count, 7] world transforms of every body of the model per frame (a stack
    of ``state.body_q.numpy()``). bodies: global indices of the agent's bodies. Its shapes are the
    primitive collision shapes attached to those bodies (sites, visual-only shapes and meshes skipped).
    """
    bodies = np.asarray(bodies, dtype=np.int64)
    body_q = np.asarray(body_q)
    if body_q.ndim != 3 or body_q.shape[1:] != (model.body_count, 7):
        raise TrajectoryError(f"agent {name!r}: body_q must have shape [T, {model.body_count}, 7], got {list(body_q.shape)}")
    shape_body = model.shape_body.numpy()
    shape_type = model.shape_type.numpy()
    shape_flags = model.shape_flags.numpy()
    local = {int(b): i for i, b in enumerate(bodies)}
    keep = [
        s
        for s in range(model.shape_count)
        if int(shape_body[s]) in local
        and int(shape_type[s]) in PRIMITIVE_GEO_TYPES
        and shape_flags[s] & COLLIDE_SHAPES_FLAG
    ]
    labels = list(model.body_label)
    return AgentTrajectory(
        name=name,
        embodiment=embodiment,
        body_names=tuple(labels[b].rsplit("/", 1)[-1] for b in bodies),
        body_q=body_q[:, bodies],
        shape_body=np.array([local[int(shape_body[s])] for s in keep], dtype=np.int32),
        shape_type=shape_type[keep].astype(np.int32),
        shape_scale=model.shape_scale.numpy()[keep],
        shape_transform=model.shape_transform.numpy()[keep],
    )


def articulation_bodies(model) -> list[np.ndarray]:
    """Global body indices of each articulation of a ``newton.Model``: list of [bodies] int64,
    in articulation order (the child body of each of its joints)."""
    starts = model.articulation_start.numpy()
    child = model.joint_child.numpy()
    return [np.asarray(child[starts[a] : starts[a + 1]], dtype=np.int64) for a in range(model.articulation_count)]
