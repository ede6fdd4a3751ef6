"""The skeleton table, the clip and EIG data models, and atomic writes."""

from __future__ import annotations

import subprocess
import sys

import kernel_references as ref
import numpy as np
import pytest
import torch

from buddy_warp import skeleton as sk
from buddy_warp.atomic import atomic_path
from buddy_warp.clip import ClipError, InteractionClip, load_clip
from buddy_warp.eig import EmbeddedGraph, load_eig


def _random_rotations(rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
    """Uniform random rotation matrices via QR of Gaussian matrices (independent of the module)."""
    q, r = np.linalg.qr(rng.normal(size=shape + (3, 3)))
    q = q * np.sign(np.diagonal(r, axis1=-2, axis2=-1))[..., None, :]
    det = np.linalg.det(q)
    q[..., :, 0] *= det[..., None]
    return q


def test_skeleton_table_matches_the_design_contract():
    assert sk.NUM_JOINTS == len(sk.JOINT_NAMES) == len(sk.PARENTS) == 22
    assert sk.PARENTS == (-1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19)
    assert sk.JOINT_NAMES[0] == "pelvis" and sk.JOINT_NAMES[-1] == "r_wrist"
    assert all(p < j for j, p in enumerate(sk.PARENTS))
    assert sk.joint_index("head") == 15
    with pytest.raises(KeyError, match="unknown joint"):
        sk.joint_index("tail")


def test_rest_pose_is_an_adult_standing_on_the_floor_facing_x():
    p = sk.rest_positions()
    feet = p[[sk.joint_index("l_foot"), sk.joint_index("r_foot")]]
    assert np.all(np.abs(feet[:, 2]) < 0.05)
    assert 1.45 < sk.height(p) < 1.65  # head joint; the crown is ~0.14 m above it
    assert p[sk.joint_index("l_wrist"), 1] > 0.5 and p[sk.joint_index("r_wrist"), 1] < -0.5  # left is +Y
    assert np.all(feet[:, 0] > p[[sk.joint_index("l_ankle"), sk.joint_index("r_ankle")], 0])  # toes forward (+X)
    half = sk.rest_positions(0.5)
    np.testing.assert_allclose(half, p * 0.5, atol=1e-12)


def test_forward_kinematics_keeps_bone_lengths_under_any_rotation():
    rng = np.random.default_rng(0)
    rot = _random_rotations(rng, (7, 22))
    root = rng.normal(size=(7, 3))
    pos = sk.forward_kinematics(rot, root)
    np.testing.assert_allclose(pos[:, 0], root)
    np.testing.assert_allclose(sk.bone_lengths(pos), np.broadcast_to(sk.rest_bone_lengths(), (7, 21)), rtol=1e-12)


def test_forward_kinematics_matches_a_hand_computed_chain():
    # Rotate the left shoulder by +90 deg about Z: the elbow and wrist swing from +Y to -X.
    rot = np.broadcast_to(np.eye(3), (22, 3, 3)).copy()
    sh = sk.joint_index("l_shoulder")
    rot[sh] = sk.axis_angle_to_matrix(np.array([0.0, 0.0, np.pi / 2]))
    pos = sk.forward_kinematics(rot)
    rest = sk.rest_positions()
    upper = sk.REST_OFFSETS[sk.joint_index("l_elbow"), 1]
    fore = sk.REST_OFFSETS[sk.joint_index("l_wrist"), 1]
    np.testing.assert_allclose(pos[sk.joint_index("l_elbow")], rest[sh] + [-upper, 0, 0], atol=1e-12)
    np.testing.assert_allclose(pos[sk.joint_index("l_wrist")], rest[sh] + [-(upper + fore), 0, 0], atol=1e-12)


def test_axis_angle_matches_rotation_matrix_properties():
    rng = np.random.default_rng(1)
    v = rng.normal(size=(50, 3))
    R = sk.axis_angle_to_matrix(v)
    np.testing.assert_allclose(R @ np.swapaxes(R, -1, -2), np.broadcast_to(np.eye(3), R.shape), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-12)
    np.testing.assert_allclose(np.einsum("nij,nj->ni", R, v), v, atol=1e-12)  # the axis is fixed
    angle = np.arccos(np.clip((np.trace(R, axis1=1, axis2=2) - 1) / 2, -1, 1))
    np.testing.assert_allclose(angle, np.minimum(np.linalg.norm(v, axis=1) % (2 * np.pi), 2 * np.pi - np.linalg.norm(v, axis=1) % (2 * np.pi)), atol=1e-9)


def test_yaw_rotate_turns_a_rotation_about_z_in_numpy_and_torch():
    from buddy_warp.quat import quat_mul, yaw_quat, yaw_rotate

    rng = np.random.default_rng(2)
    q = ref.random_unit_quaternions(rng, 64).reshape(8, 8, 4)
    yaw = rng.uniform(-4.0, 4.0, size=(8, 8))
    c, s = np.cos(yaw), np.sin(yaw)
    turn = np.zeros((8, 8, 3, 3))
    turn[..., 0, 0], turn[..., 0, 1], turn[..., 1, 0], turn[..., 1, 1], turn[..., 2, 2] = c, -s, s, c, 1.0
    expected = turn @ ref.quaternion_matrix(q)
    np.testing.assert_allclose(ref.quaternion_matrix(yaw_rotate(q, yaw)), expected, atol=1e-12)
    got = yaw_rotate(torch.tensor(q, dtype=torch.float32), torch.tensor(yaw, dtype=torch.float32))
    assert isinstance(got, torch.Tensor) and got.dtype == torch.float32
    np.testing.assert_allclose(ref.quaternion_matrix(got.double().numpy()), expected, atol=1e-5)
    np.testing.assert_allclose(yaw_rotate(q, yaw), quat_mul(yaw_quat(yaw), q), atol=1e-12)


def _clip(T: int = 5, seed: int = 0) -> InteractionClip:
    rng = np.random.default_rng(seed)
    return InteractionClip(rng.normal(size=(T, 2, 22, 3)).astype(np.float32), 30.0, "test", meta={"seed": seed})


@pytest.mark.parametrize(
    "positions, fps, scene, message",
    [
        (np.zeros((5, 2, 21, 3)), 30.0, "s", "shape"),
        (np.zeros((1, 2, 22, 3)), 30.0, "s", "at least 2 frames"),
        (np.full((3, 2, 22, 3), np.nan), 30.0, "s", "non-finite"),
        (np.zeros((3, 2, 22, 3)), 0.0, "s", "fps"),
        (np.zeros((3, 2, 22, 3)), float("inf"), "s", "fps"),
        (np.zeros((3, 2, 22, 3)), 30.0, "", "scene"),
        (np.zeros((3, 2, 22, 3), dtype=np.int64), 30.0, "s", "floating"),
    ],
)
def test_clip_rejects_invalid_data_naming_the_source(positions, fps, scene, message):
    with pytest.raises(ClipError, match=message) as info:
        InteractionClip(positions, fps, scene, source="demo.npz")
    assert str(info.value).startswith("demo.npz:")


def test_clip_file_round_trip(tmp_path):
    clip = _clip()
    path = clip.save(tmp_path / "sub" / "clip.npz")
    back = load_clip(path)
    np.testing.assert_array_equal(back.positions, clip.positions)
    assert back.fps == 30.0 and back.scene == "test" and back.meta == {"seed": 0}
    with np.load(path) as data:  # the DESIGN.md file format, readable without the project
        assert data["positions"].dtype == np.float32 and data["positions"].shape == (5, 2, 22, 3)
        assert float(data["fps"]) == 30.0 and str(data["scene"]) == "test"
    assert sorted(p.name for p in path.parent.iterdir()) == ["clip.npz"]  # no temp file left


def test_load_clip_names_the_file_and_the_problem(tmp_path):
    with pytest.raises(ClipError, match="no such file"):
        load_clip(tmp_path / "missing.npz")
    junk = tmp_path / "junk.npz"
    junk.write_bytes(b"not a zip")
    with pytest.raises(ClipError, match=r"junk\.npz: not a readable"):
        load_clip(junk)
    partial = tmp_path / "partial.npz"
    np.savez(partial, positions=np.zeros((3, 2, 22, 3), np.float32))
    with pytest.raises(ClipError, match="missing fps, scene"):
        load_clip(partial)


def test_atomic_write_keeps_the_old_file_when_writing_fails(tmp_path):
    target = tmp_path / "out.txt"
    target.write_text("old")
    with pytest.raises(RuntimeError):
        with atomic_path(target) as tmp:
            tmp.write_text("half")
            raise RuntimeError("crash mid-write")
    assert target.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["out.txt"]


def test_eig_features_equal_the_full_graph_at_the_edges(tmp_path):
    clip = _clip(T=6, seed=3)
    rng = np.random.default_rng(4)
    edges = rng.integers(0, 22, size=(6, 4, 2))
    edges[:, 0] = 0
    graph = EmbeddedGraph.from_edges(clip, edges)
    p = clip.positions.astype(np.float64)
    for t in range(6):
        for m, (i, j) in enumerate(edges[t]):
            want = np.concatenate([p[t, 1, j] - p[t, 0, i], (p[t, 0, i] + p[t, 1, j]) / 2])
            np.testing.assert_allclose(graph.features[t, m], want, rtol=1e-6, atol=1e-6)
    back = load_eig(graph.save(tmp_path / "eig.npz"))
    np.testing.assert_array_equal(back.edge_index, graph.edge_index)
    np.testing.assert_array_equal(back.features, graph.features)
    assert back.num_edges == 4 and back.scene == "test"


def test_eig_requires_the_root_edge_first():
    clip = _clip()
    edges = np.ones((5, 2, 2), dtype=np.int32)
    with pytest.raises(ClipError, match="root edge"):
        EmbeddedGraph.from_edges(clip, edges)


def test_transfer_entry_point_parses_scene_and_help():
    out = subprocess.run([sys.executable, "-m", "train.transfer", "--help"], capture_output=True, text=True)
    assert out.returncode == 0 and "--scene" in out.stdout
