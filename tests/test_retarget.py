"""IK retargeting (``buddy_warp.retarget.ik_retarget``) on a short handshake clip.

The independent check: Newton's forward kinematics (``newton.eval_fk``) of the returned coordinates,
against targets built here from the clip, the vertex correspondence and the body scale. The bar is
the home-made solver's accuracy that Newton's IK replaced (docs/retarget.md).
"""

from __future__ import annotations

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
from buddy_warp.retarget import CLEARANCE, body_scale, ik_retarget, separate_pair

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
