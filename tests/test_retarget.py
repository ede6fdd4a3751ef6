"""IK retargeting (``buddy_warp.retarget.ik_retarget``) on a short handshake clip.

The independent check: Newton's forward kinematics (``newton.eval_fk``) of the returned coordinates,
against targets built here from the clip, the vertex correspondence and the body scale. The bar is
the home-made solver's accuracy that Newton's IK replaced (docs/retarget.md).
"""

from __future__ import annotations

import mujoco
import newton
import numpy as np
import pytest
import torch
import warp as wp

import scenes
from buddy_warp import baselines, skeleton
from buddy_warp.clip import InteractionClip
from buddy_warp.embodiments import EMBODIMENT_NAMES, ROOT_COORDS, correspond, get_embodiment
from buddy_warp.errors import BuddyError
from buddy_warp.retarget import CLEARANCE, body_scale, clearing_distance, ik_retarget, separate_pair

FRAMES = 40
# The bar: the home-made solver's humanoid accuracy, rounded up (docs/retarget.md).
END_EFFECTOR_MEAN_M = 0.006
END_EFFECTOR_P95_M = 0.015
NAMES = ("pelvis", *skeleton.END_EFFECTORS)


@pytest.fixture(scope="module")
def clip():
    full = scenes.generate("handshake", 0)
    return type(full)(full.positions[:FRAMES], full.fps, full.scene)


def _placement_error(clip, body: str, joint_q: np.ndarray) -> np.ndarray:
    """[T, 6, 3] the posed root and end-effector points minus the scaled demonstration's (m)."""
    e = get_embodiment(body)
    positions = clip.positions[:, 0].astype(np.float64)
    joints = [skeleton.JOINT_INDEX[n] for n in NAMES]
    target = positions[:, joints] * body_scale(e, positions)
    corr = correspond(e)
    builder = newton.ModelBuilder()
    e.add_to_builder(builder)
    model = builder.finalize(device="cpu")
    state = model.state()
    error = np.empty((len(joint_q), len(NAMES), 3))
    for t, q in enumerate(joint_q):
        newton.eval_fk(model, wp.array(q, dtype=float, device="cpu"), model.joint_qd, state)
        body_q = state.body_q.numpy().astype(np.float64)[corr.body_index[joints]]
        rot = np.array([np.asarray(wp.quat_to_matrix(wp.quat(*b[3:])), dtype=np.float64).reshape(3, 3) for b in body_q])
        points = body_q[:, :3] + np.einsum("pij,pj->pi", rot, corr.offset[joints])
        error[t] = points - target[t]
    return error


@pytest.mark.parametrize("body", ["humanoid", "child"])
def test_ik_retarget_places_humanoid_end_effectors_on_the_scaled_demonstration(clip, body):
    joint_q = ik_retarget(clip, 0, body)
    assert joint_q.shape == (FRAMES, get_embodiment(body).coord_count) and joint_q.dtype == np.float32
    error = np.linalg.norm(_placement_error(clip, body, joint_q), axis=-1)
    assert error[:, 1:].mean() < END_EFFECTOR_MEAN_M
    assert np.percentile(error[:, 1:], 95) < END_EFFECTOR_P95_M
    assert error[:, 0].max() < 0.01  # the root leads


@pytest.mark.parametrize("body", EMBODIMENT_NAMES)
def test_ik_retarget_keeps_every_body_inside_its_joint_limits_and_under_the_pelvis(clip, body):
    e = get_embodiment(body)
    joint_q = ik_retarget(clip, 0, body).astype(np.float64)
    hinges = joint_q[:, ROOT_COORDS:]
    assert np.all(hinges >= np.array([j.lower for j in e.actuated_joints]) - 1e-6)
    assert np.all(hinges <= np.array([j.upper for j in e.actuated_joints]) + 1e-6)
    assert np.allclose(np.linalg.norm(joint_q[:, 3:7], axis=-1), 1.0, atol=1e-5)
    # the root follows the pelvis on the floor plane (a wheeled base keeps its own height)
    root_xy = np.linalg.norm(_placement_error(clip, body, joint_q)[:, 0, :2], axis=-1)
    assert root_xy.mean() < 0.05


def test_ik_retarget_names_a_bad_person(clip):
    with pytest.raises(BuddyError, match="person"):
        ik_retarget(clip, 2, "child")


def _world_projection(points: np.ndarray, yaw: float, xy: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Footprint points [P, 2] turned by ``yaw`` and placed at ``xy``, projected on ``u``."""
    rotation = np.array([[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]])
    return (points @ rotation.T + xy) @ u


def test_separate_pair_moves_overlapping_footprints_to_the_clearance_along_the_line_between_them():
    """Against a float64 reference on random footprints, roots and headings: footprints that already
    leave the clearance along the line between the roots stay put; the others end exactly the clearance
    apart along it, each root moved half the way."""
    rng = np.random.default_rng(3)
    footprints = (rng.normal(0, 0.2, (9, 2)), rng.normal(0, 0.3, (13, 2)))
    n = 400
    xy = rng.uniform(-1, 1, (n, 2, 2))
    yaw = rng.uniform(-np.pi, np.pi, (n, 2))
    out = separate_pair(torch.tensor(xy), torch.tensor(yaw), tuple(torch.tensor(f) for f in footprints), clearance=0.05).numpy()
    moved = 0
    for i in range(n):
        d = xy[i, 1] - xy[i, 0]
        u = d / np.linalg.norm(d)
        gap = (_world_projection(footprints[1], yaw[i, 1], xy[i, 1], u).min()
               - _world_projection(footprints[0], yaw[i, 0], xy[i, 0], u).max())
        if gap >= 0.05:
            np.testing.assert_allclose(out[i], xy[i], atol=1e-12)
            continue
        moved += 1
        shift = out[i] - xy[i]
        np.testing.assert_allclose(shift[0], -shift[1], atol=1e-12)
        np.testing.assert_allclose(shift[1], u * (0.05 - gap) / 2, atol=1e-9)
        new_gap = (_world_projection(footprints[1], yaw[i, 1], out[i, 1], u).min()
                   - _world_projection(footprints[0], yaw[i, 0], out[i, 0], u).max())
        assert new_gap == pytest.approx(0.05, abs=1e-9)
    assert 50 < moved < n - 50  # both cases drawn


def test_separate_pair_parts_coincident_roots_along_the_first_agents_heading():
    square = torch.tensor([[0.2, 0.2], [0.2, -0.2], [-0.2, 0.2], [-0.2, -0.2]], dtype=torch.float64)
    yaw = torch.tensor([[np.pi / 2, 0.0]], dtype=torch.float64)
    out = separate_pair(torch.zeros(1, 2, 2, dtype=torch.float64), yaw, (square, square), clearance=0.0)
    np.testing.assert_allclose(out[0].numpy(), [[0.0, -0.2], [0.0, 0.2]], atol=1e-12)


def test_clearing_distance_parts_every_pair_of_shapes_at_one_height_against_a_float64_reference():
    """Random shapes (outlines and heights) of two agents: the roots' distance along u is the largest,
    over the pairs of shapes whose heights come within the clearance, of how far one reaches along u
    plus how far the other reaches back, plus the clearance; shapes at other heights are ignored."""
    rng = np.random.default_rng(11)
    outlines = (rng.normal(0, 0.3, (5, 7, 2)), rng.normal(0, 0.2, (4, 7, 2)))
    bottoms = (rng.uniform(0, 1, 5), rng.uniform(0, 1, 4))
    heights = tuple(np.stack([b, b + rng.uniform(0.02, 0.3, len(b))], -1) for b in bottoms)
    n = 200
    angle = rng.uniform(-np.pi, np.pi, n)
    u = np.stack([np.cos(angle), np.sin(angle)], -1)
    yaw = rng.uniform(-np.pi, np.pi, (n, 2))
    shapes = tuple((torch.tensor(o), torch.tensor(h)) for o, h in zip(outlines, heights))
    out = clearing_distance(torch.tensor(u), torch.tensor(yaw), shapes, clearance=0.05).numpy()
    for i in range(n):
        best = -np.inf
        for s0 in range(5):
            for s1 in range(4):
                (lo0, hi0), (lo1, hi1) = heights[0][s0], heights[1][s1]
                if lo0 >= hi1 + 0.05 or lo1 >= hi0 + 0.05:
                    continue
                reach0 = _world_projection(outlines[0][s0], yaw[i, 0], np.zeros(2), u[i]).max()
                reach1 = _world_projection(outlines[1][s1], yaw[i, 1], np.zeros(2), -u[i]).max()
                best = max(best, reach0 + reach1 + 0.05)
        assert out[i] == pytest.approx(best, abs=1e-9)


def _placed_geoms(embodiment, xy: np.ndarray, yaw: float) -> list[tuple[int, np.ndarray, np.ndarray, np.ndarray]]:
    """(type, size, position, rotation matrix) of every collision geom of ``embodiment`` in its neutral
    pose with its root at ``xy`` facing ``yaw``, by MuJoCo's own kinematics of its MJCF."""
    m = embodiment._compiled
    d = mujoco.MjData(m)
    q = np.array(embodiment.neutral_joint_q, dtype=np.float64)
    q[:2] = xy
    d.qpos[:] = np.concatenate([q[:3], [np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)], q[7:]])
    mujoco.mj_kinematics(m, d)
    return [(int(m.geom_type[g]), m.geom_size[g].copy(), d.geom_xpos[g].copy(), d.geom_xmat[g].reshape(3, 3).copy())
            for g in range(m.ngeom) if m.geom_contype[g] or m.geom_conaffinity[g]]


def _closest_surfaces(agents: list[list[tuple]]) -> float:
    """The smallest signed distance between a geom of one agent and one of the other (mj_geomDistance)."""
    spec = mujoco.MjSpec()
    for geoms in agents:
        for kind, size, pos, mat in geoms:
            quat = np.empty(4)
            mujoco.mju_mat2Quat(quat, mat.ravel())
            spec.worldbody.add_geom(type=mujoco.mjtGeom(kind), size=size, pos=pos, quat=quat)
    model = spec.compile()
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    n0 = len(agents[0])
    return min(mujoco.mj_geomDistance(model, data, g0, g1, 2.0, None) for g0 in range(n0) for g1 in range(n0, model.ngeom))


@pytest.mark.parametrize("names", [("go2ar", "go2ar"), ("go2ar", "stretch"), ("humanoid", "child")])
def test_resets_part_a_pair_until_no_shape_arms_included_is_within_the_clearance(names):
    """The independent check is MuJoCo's collision library on the agents' own MJCF: two agents face
    to face too close for their bodies, parted with their shapes, leave no two surfaces nearer than
    the clearance. Two go2ar parted by their footprints alone start gripper against gripper (their
    arms are held forward at one height); a humanoid and a child, arms out to the sides, are parted
    by their footprints only."""
    embodiments = [get_embodiment(n) for n in names]
    xy = torch.tensor([[[0.0, 0.0], [0.3, 0.0]]], dtype=torch.float64)
    yaw = torch.tensor([[0.0, np.pi]], dtype=torch.float64)
    footprints = tuple(torch.tensor(e.neutral.footprint) for e in embodiments)
    shapes = tuple((torch.tensor(e.neutral.shape_outlines), torch.tensor(e.neutral.shape_heights)) for e in embodiments)
    by_body = separate_pair(xy, yaw, footprints)[0].numpy()
    parted = separate_pair(xy, yaw, footprints, shapes=shapes)[0].numpy()
    gap = _closest_surfaces([_placed_geoms(e, parted[a], float(yaw[0, a])) for a, e in enumerate(embodiments)])
    assert gap >= CLEARANCE - 1e-6
    body_gap = _closest_surfaces([_placed_geoms(e, by_body[a], float(yaw[0, a])) for a, e in enumerate(embodiments)])
    if names == ("go2ar", "go2ar"):
        assert body_gap < 0.01  # the grippers touch
        assert np.linalg.norm(parted[1] - parted[0]) > np.linalg.norm(by_body[1] - by_body[0]) + 0.3
    if names == ("humanoid", "child"):
        np.testing.assert_allclose(parted, by_body, atol=1e-12)
        assert body_gap >= CLEARANCE - 1e-6


def test_the_ik_baseline_keeps_a_go2ar_pair_out_of_each_other_and_leaves_a_human_pair_alone():
    """Two demonstrators 0.9 m apart, face to face: scaled to a go2ar's size their pelvises are 0.27 m
    apart, inside each other's trunks. The IK baseline parts them; two adults keep their spacing."""
    rest = skeleton.rest_positions()
    facing = rest * np.array([-1.0, -1.0, 1.0]) + np.array([0.9, 0.0, 0.0])
    positions = np.stack([np.broadcast_to(rest, (8, 22, 3)), np.broadcast_to(facing, (8, 22, 3))], axis=1)
    clip = InteractionClip(positions.astype(np.float32), 30.0, "facing")
    go2ar = get_embodiment("go2ar")
    q = baselines.ik_trajectories(clip, [go2ar, go2ar])
    spacing = np.linalg.norm(q[1][:, :2] - q[0][:, :2], axis=-1)
    front = go2ar.neutral.footprint[:, 0].max()
    assert np.all(spacing >= 2 * front + CLEARANCE - 1e-4), spacing
    humans = [get_embodiment("humanoid")] * 2
    q = baselines.ik_trajectories(clip, humans)
    for person in range(2):
        np.testing.assert_array_equal(q[person], ik_retarget(clip, person, "humanoid"))
