"""IK retargeting (``buddy_warp.retarget.ik_retarget``) on a short handshake clip.

The independent check: Newton's forward kinematics (``newton.eval_fk``) of the returned coordinates,
against targets built here from the clip, the vertex correspondence and the body scale. The bar is
the home-made solver's accuracy that Newton's IK replaced (docs/retarget.md).
"""

from __future__ import annotations

import newton
import numpy as np
import pytest
import warp as wp

import scenes
from buddy_warp import skeleton
from buddy_warp.embodiments import EMBODIMENT_NAMES, ROOT_COORDS, correspond, get_embodiment
from buddy_warp.errors import BuddyError
from buddy_warp.retarget import body_scale, ik_retarget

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
