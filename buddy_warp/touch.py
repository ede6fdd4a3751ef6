"""Whether two agents' end effectors touch, from their collision shapes.

A point-to-point threshold cannot say whether two robot grippers touch: the point that stands for a
go2ar's hand sits inside the end cap of a capsule 5 cm across, so two of them side by side are 5 cm
apart when their surfaces meet, and a Stretch's grasp centre lies between its fingers. An agent's
end effector is therefore its body's collision shape nearest to the end-effector vertex (the
gripper's capsule or box, a hand's capsule, a foot's sphere), taken from the body's own MJCF, and
two end effectors touch where MuJoCo's signed distance between those shapes (``mj_geomDistance``,
the collision library's own) is below ``semantics.SemanticConfig.touch_gap``: the surfaces meet,
within what a frame sampled from a soft contact shows.

``EndEffectorSurfaces(embodiments, vertex_body)`` builds one small MuJoCo model with a mocap body
per end-effector shape of both agents; ``gaps(body_q)`` places those bodies where the recorded
bodies are and returns the surface distance between every end effector of one agent and every one
of the other, frame by frame.
"""

from __future__ import annotations

from collections.abc import Sequence

import mujoco
import numpy as np

from buddy_warp.embodiments.correspondence import correspond
from buddy_warp.skeleton import END_EFFECTOR_JOINTS, END_EFFECTORS

#: the farthest surface distance measured exactly (m); farther pairs read this value
MAX_GAP = 2.0


def _collision_geoms(model: mujoco.MjModel, body: int) -> list[int]:
    return [g for g in range(model.ngeom) if model.geom_bodyid[g] == body and (model.geom_contype[g] or model.geom_conaffinity[g])]


def _add_geom_copy(body, model: mujoco.MjModel, g: int):
    return body.add_geom(
        type=mujoco.mjtGeom(int(model.geom_type[g])),
        size=model.geom_size[g].copy(),
        pos=model.geom_pos[g].copy(),
        quat=model.geom_quat[g].copy(),
    )


def nearest_shape(model: mujoco.MjModel, body_name: str, point: Sequence[float]) -> int:
    """The collision geom of ``body_name`` in ``model`` whose surface is nearest to ``point`` (in
    the body's frame); its index in ``model``."""
    body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, body_name)
    geoms = _collision_geoms(model, body)
    if not geoms:
        raise ValueError(f"body {body_name!r} has no collision shape to touch with")
    spec = mujoco.MjSpec()
    holder = spec.worldbody.add_body(name="holder", mocap=True)
    for g in geoms:
        _add_geom_copy(holder, model, g)
    holder.add_geom(type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[1e-6, 0, 0], pos=np.asarray(point, dtype=np.float64))
    probe_model = spec.compile()
    data = mujoco.MjData(probe_model)
    mujoco.mj_kinematics(probe_model, data)
    point_geom = len(geoms)
    distance = [mujoco.mj_geomDistance(probe_model, data, k, point_geom, MAX_GAP, None) for k in range(len(geoms))]
    return geoms[int(np.argmin(distance))]


class EndEffectorSurfaces:
    """The end-effector shapes of a pair of agents and their distances (module docstring).

    ``embodiments``: the two agents' embodiments; ``vertex_body``: [2, 22] the body (index in the
    recorded ``body_q``) of each agent's graph vertex (``export.playback.vertex_table``).
    """

    def __init__(self, embodiments: Sequence, vertex_body: np.ndarray) -> None:
        vertex_body = np.asarray(vertex_body, dtype=np.int64)
        spec = mujoco.MjSpec()
        self._bodies: list[int] = []  # the recorded body each mocap body follows
        slot_geom = np.empty((2, len(END_EFFECTORS)), dtype=np.int64)  # geom of this model per end effector
        shapes: dict[tuple[int, str, int], int] = {}
        for a, embodiment in enumerate(embodiments):
            corr, model = correspond(embodiment), embodiment._compiled
            for k, joint in enumerate(END_EFFECTOR_JOINTS):
                body_name = corr.body[joint]
                g = nearest_shape(model, body_name, corr.offset[joint])
                key = (a, body_name, g)
                if key not in shapes:
                    holder = spec.worldbody.add_body(name=f"agent{a}_{body_name}_{g}", mocap=True)
                    _add_geom_copy(holder, model, g)
                    shapes[key] = len(self._bodies)
                    self._bodies.append(int(vertex_body[a, joint]))
                slot_geom[a, k] = shapes[key]
        self.model = spec.compile()
        self.data = mujoco.MjData(self.model)
        # the distinct shape pairs, and where each end-effector pair reads its distance
        n = len(END_EFFECTORS)
        slot_pairs = [[(int(slot_geom[0, i]), int(slot_geom[1, j])) for j in range(n)] for i in range(n)]
        self._pairs = sorted({p for row in slot_pairs for p in row})
        index = {p: k for k, p in enumerate(self._pairs)}
        self._slot_pair = np.array([[index[p] for p in row] for row in slot_pairs])

    def gaps(self, body_q: np.ndarray) -> np.ndarray:
        """body_q [T, bodies, 7] (position, quaternion xyzw) -> [T, 5, 5] signed surface distance (m,
        negative: interpenetrating, at most ``MAX_GAP``) from end effector i of agent 0 to end
        effector j of agent 1, in ``skeleton.END_EFFECTORS`` order."""
        q = np.asarray(body_q, dtype=np.float64)[:, self._bodies]  # [T, shapes, 7]
        m, d = self.model, self.data
        out = np.empty((q.shape[0], len(self._pairs)))
        for t in range(q.shape[0]):
            d.mocap_pos[:] = q[t, :, :3]
            d.mocap_quat[:] = q[t][:, [6, 3, 4, 5]]
            mujoco.mj_kinematics(m, d)
            for n, (g0, g1) in enumerate(self._pairs):
                out[t, n] = mujoco.mj_geomDistance(m, d, g0, g1, MAX_GAP, None)
        return out[:, self._slot_pair]
