"""End-effector surfaces: the shape each end effector touches with, and the surface distances
MuJoCo gives for it, against an independent float64 reference on random poses."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from buddy_warp.embodiments import get_embodiment
from buddy_warp.embodiments.correspondence import correspond
from buddy_warp.skeleton import END_EFFECTORS, JOINT_INDEX
from buddy_warp.touch import MAX_GAP, EndEffectorSurfaces, nearest_shape


def _geom_name(model, g) -> str | None:
    return mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, g)


def test_each_end_effector_touches_with_the_shape_nearest_its_vertex():
    stretch = get_embodiment("stretch")
    corr = correspond(stretch)
    joint = JOINT_INDEX["r_wrist"]
    assert corr.body[joint] == "arm_3"  # the body also carries the arm's last section and the wrist
    g = nearest_shape(stretch._compiled, "arm_3", corr.offset[joint])
    assert _geom_name(stretch._compiled, g) == "gripper"
    go2ar = get_embodiment("go2ar")
    m = go2ar._compiled
    g = nearest_shape(m, "arm_link6", correspond(go2ar).offset[joint])
    assert m.geom_type[g] == mujoco.mjtGeom.mjGEOM_CAPSULE and m.geom_size[g][0] == pytest.approx(0.025)
    with pytest.raises(ValueError, match="no collision shape"):
        nearest_shape(m, "world", (0.0, 0.0, 0.0))


def _quat_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrix of a unit quaternion (x, y, z, w)."""
    x, y, z, w = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])  # fmt: skip


def _swept_sphere(model, g, pose: np.ndarray) -> tuple[np.ndarray, float]:
    """A sphere or capsule geom as (its axis segment's end points [2, 3] in the world, radius)."""
    gq = model.geom_quat[g]  # w, x, y, z
    local = _quat_matrix(np.array([gq[1], gq[2], gq[3], gq[0]]))
    half = model.geom_size[g][1] if model.geom_type[g] == mujoco.mjtGeom.mjGEOM_CAPSULE else 0.0
    ends = np.array([model.geom_pos[g] + local @ [0, 0, s * half] for s in (-1.0, 1.0)])
    rot = _quat_matrix(pose[3:7])
    return pose[:3] + ends @ rot.T, float(model.geom_size[g][0])


def _segment_distance(a: np.ndarray, b: np.ndarray, samples: int = 301) -> float:
    """Distance between segments a [2, 3] and b [2, 3], by dense sampling and a local refinement."""
    s = np.linspace(0.0, 1.0, samples)
    pa = a[0] + s[:, None] * (a[1] - a[0])
    pb = b[0] + s[:, None] * (b[1] - b[0])
    d = np.linalg.norm(pa[:, None] - pb[None], axis=-1)
    i, j = np.unravel_index(np.argmin(d), d.shape)
    fine = np.linspace(-1.0 / samples, 1.0 / samples, 201)
    sa, sb = np.clip(s[i] + fine, 0, 1), np.clip(s[j] + fine, 0, 1)
    pa = a[0] + sa[:, None] * (a[1] - a[0])
    pb = b[0] + sb[:, None] * (b[1] - b[0])
    return float(np.linalg.norm(pa[:, None] - pb[None], axis=-1).min())


def test_gaps_are_the_surface_distances_of_the_end_effector_shapes_on_random_poses():
    go2ar = get_embodiment("go2ar")  # its end effectors are spheres and capsules: a reference in closed form
    corr = correspond(go2ar)
    bodies = len(go2ar.body_names)
    vertex_body = np.stack([corr.body_index, corr.body_index + bodies])
    surfaces = EndEffectorSurfaces([go2ar, go2ar], vertex_body)
    rng = np.random.default_rng(11)
    T = 16
    body_q = np.zeros((T, 2 * bodies, 7))
    body_q[..., :3] = rng.uniform(-0.25, 0.25, (T, 2 * bodies, 3))
    quat = rng.normal(size=(T, 2 * bodies, 4))
    body_q[..., 3:7] = quat / np.linalg.norm(quat, axis=-1, keepdims=True)
    gaps = surfaces.gaps(body_q)
    assert gaps.shape == (T, 5, 5)
    m = go2ar._compiled
    shape = [nearest_shape(m, corr.body[JOINT_INDEX[e]], corr.offset[JOINT_INDEX[e]]) for e in END_EFFECTORS]
    reference = np.empty((T, 5, 5))
    for t in range(T):
        for i, ei in enumerate(END_EFFECTORS):
            for j, ej in enumerate(END_EFFECTORS):
                a, ra = _swept_sphere(m, shape[i], body_q[t, vertex_body[0, JOINT_INDEX[ei]]])
                b, rb = _swept_sphere(m, shape[j], body_q[t, vertex_body[1, JOINT_INDEX[ej]]])
                reference[t, i, j] = min(_segment_distance(a, b) - ra - rb, MAX_GAP)
    np.testing.assert_allclose(gaps, reference, atol=2e-4)
    assert (gaps < 0).any() and (gaps > 0.1).any()  # the poses cover overlapping and distant shapes
    # the two hands of a one-armed body are its one gripper
    np.testing.assert_array_equal(gaps[:, 1], gaps[:, 2])


@pytest.mark.parametrize("name", ["go2ar", "stretch", "humanoid", "child"])
def test_newton_body_frames_are_the_mjcf_frames_the_shapes_are_given_in(name):
    """The shapes are placed by Newton's body transforms, their offsets taken from MuJoCo's compile
    of the same MJCF: both must put every body at the same pose for random joint angles."""
    import newton

    embodiment = get_embodiment(name)
    builder = newton.ModelBuilder()
    embodiment.add_to_builder(builder)
    model = builder.finalize(device="cpu")
    rng = np.random.default_rng(7)
    q = model.joint_q.numpy()
    for i, joint in enumerate(embodiment.actuated_joints):
        lo, hi = (joint.lower, joint.upper) if np.isfinite(joint.lower) else (-1.0, 1.0)
        q[7 + i] = rng.uniform(lo, hi)
    model.joint_q.assign(q)
    state = model.state()
    newton.eval_fk(model, model.joint_q, model.joint_qd, state)
    body_q = state.body_q.numpy()
    m = embodiment._compiled
    d = mujoco.MjData(m)
    d.qpos[:] = np.concatenate([q[:3], q[[6, 3, 4, 5]], q[7:]])
    mujoco.mj_kinematics(m, d)
    for k, body in enumerate(embodiment.body_names):
        b = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, body)
        np.testing.assert_allclose(body_q[k, :3], d.xpos[b], atol=1e-5, err_msg=body)
        np.testing.assert_allclose(_quat_matrix(body_q[k, 3:7]), d.xmat[b].reshape(3, 3), atol=1e-5, err_msg=body)
