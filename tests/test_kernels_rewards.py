"""Interaction reward, its fused path from body_q, and the regularisers, against float64 NumPy references."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
import warp as wp

import kernel_references as ref
from kernels.interaction_graph import embedded_graph_features, embedded_graph_features_from_body_q
from kernels.rewards import (
    TERM_NAMES,
    FusedInteractionReward,
    RewardWeights,
    fused_interaction_reward,
    interaction_reward,
    root_regularisers,
    torque_penalty,
)

WEIGHTS = RewardWeights(w_l=2.0, w_ed=1.5, w_cp=3.0, w_far=0.25, w_contact=3.0, contact_scale=0.3)
W_ARGS = (WEIGHTS.w_l, WEIGHTS.w_ed, WEIGHTS.w_cp, WEIGHTS.w_far)
#: the contact emphasis of WEIGHTS, as keywords of interaction_reward and positionals of the reference
CONTACT = {"w_contact": WEIGHTS.w_contact, "contact_scale": WEIGHTS.contact_scale}
DEFAULT_CONTACT = (RewardWeights.w_contact, RewardWeights.contact_scale)


def _poisoned_outputs(worlds: int) -> tuple[torch.Tensor, torch.Tensor]:
    return torch.full((worlds,), float("nan")), torch.full((worlds, 4), float("nan"))


def _rotation_z(theta: float) -> np.ndarray:
    c, s = math.cos(theta), math.sin(theta)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _scene(rng: np.random.Generator, worlds: int, k: int):
    """Two random 22-vertex characters per world and k edges per world, edge 0 pelvis to pelvis."""
    pos_a = rng.normal(size=(worlds, 22, 3)) + np.array([0.0, 0.0, 1.0])
    pos_b = rng.normal(size=(worlds, 22, 3)) + np.array([1.5, 0.0, 1.0])
    edges = rng.integers(0, 22, (worlds, k, 2)).astype(np.int32)
    edges[:, 0] = 0
    return pos_a, pos_b, edges


def _features(pos_a, pos_b, edges) -> torch.Tensor:
    return embedded_graph_features(
        torch.tensor(pos_a, dtype=torch.float32), torch.tensor(pos_b, dtype=torch.float32), torch.from_numpy(edges)
    )


@pytest.mark.parametrize("worlds, k", [(1, 1), (5, 4), (3, 8)])
def test_interaction_reward_matches_the_float64_reference_and_fills_every_element(worlds, k):
    rng = np.random.default_rng(worlds * 10 + k)
    feat_sim = rng.normal(size=(worlds, k, 6)).astype(np.float32)
    feat_ref = rng.normal(size=(worlds, k, 6)).astype(np.float32)
    L_sim = rng.uniform(0.5, 2.0, worlds).astype(np.float32)
    L_ref = rng.uniform(0.5, 2.0, worlds).astype(np.float32)
    out = _poisoned_outputs(worlds)
    reward, terms = interaction_reward(*map(torch.from_numpy, (feat_sim, feat_ref, L_sim, L_ref)), *W_ARGS, out=out, **CONTACT)
    assert reward is out[0] and set(terms) == set(TERM_NAMES)
    expected = ref.interaction_terms(feat_sim, feat_ref, L_sim, L_ref, *CONTACT.values())
    for name in TERM_NAMES:
        ref.assert_close(terms[name].numpy(), expected[name])
    ref.assert_close(out[1].numpy(), np.stack([expected[n] for n in TERM_NAMES], 1))
    ref.assert_close(reward.numpy(), ref.interaction_reward(expected, *W_ARGS))


def test_identical_graphs_give_the_full_reward_of_one():
    feats = torch.randn(4, 3, 6)
    reward, terms = interaction_reward(feats, feats.clone(), torch.ones(4), torch.ones(4))
    np.testing.assert_allclose(reward.numpy(), 1.0, rtol=1e-6)
    for name in TERM_NAMES:
        np.testing.assert_allclose(terms[name].numpy(), 0.0, atol=1e-6)


@pytest.mark.parametrize("theta", [0.3, -1.2, 2.5, math.pi])
def test_a_copy_rotated_about_z_and_moved_keeps_d_l_and_d_cp_and_turns_d_ed(theta):
    rng = np.random.default_rng(7)
    worlds, k = 3, 4
    pos_a, pos_b, edges = _scene(rng, worlds, k)
    rot, shift = _rotation_z(theta), np.array([0.7, -2.0, 0.0])
    feat_ref = _features(pos_a, pos_b, edges)
    feat_sim = _features(pos_a @ rot.T + shift, pos_b @ rot.T + shift, edges)
    lengths = torch.full((worlds,), 1.3)
    _, terms = interaction_reward(feat_sim, feat_ref, lengths, lengths, *W_ARGS)
    np.testing.assert_allclose(terms["d_l"].numpy(), 0.0, atol=2e-5)
    np.testing.assert_allclose(terms["d_cp"].numpy(), 0.0, atol=2e-5)
    np.testing.assert_allclose(terms["d_ed"].numpy(), 1.0 - math.cos(theta), rtol=1e-5, atol=1e-6)


def test_moving_each_scene_about_z_independently_leaves_d_l_and_d_cp_unchanged():
    rng = np.random.default_rng(8)
    worlds, k = 5, 8
    sim_a, sim_b, edges = _scene(rng, worlds, k)
    ref_a, ref_b, _ = _scene(rng, worlds, k)
    L_sim, L_ref = torch.full((worlds,), 0.8), torch.full((worlds,), 1.7)
    _, before = interaction_reward(_features(sim_a, sim_b, edges), _features(ref_a, ref_b, edges), L_sim, L_ref)
    r1, r2 = _rotation_z(0.9), _rotation_z(-2.1)
    moved_sim = _features(sim_a @ r1.T + [3.0, 1.0, 0.0], sim_b @ r1.T + [3.0, 1.0, 0.0], edges)
    moved_ref = _features(ref_a @ r2.T - [1.0, 4.0, 0.0], ref_b @ r2.T - [1.0, 4.0, 0.0], edges)
    _, after = interaction_reward(moved_sim, moved_ref, L_sim, L_ref)
    for name in ("d_l", "d_cp", "d_far"):
        ref.assert_close(after[name].numpy(), before[name].numpy())


def test_a_vertical_root_edge_has_the_guarded_heading_distance_of_one():
    feat_sim = torch.zeros(2, 2, 6)
    feat_sim[:, 0, 2] = 1.0  # root edge straight up: no xy heading
    feat_sim[:, 1, :3] = torch.tensor([1.0, 0.0, 0.0])
    feat_ref = torch.zeros(2, 2, 6)
    feat_ref[:, 0, :3] = torch.tensor([1.0, 0.0, 0.0])
    feat_ref[1, 0, :3] = 0.0  # zero-length reference root edge
    _, terms = interaction_reward(feat_sim, feat_ref, torch.ones(2), torch.ones(2))
    np.testing.assert_array_equal(terms["d_ed"].numpy(), [1.0, 1.0])


def test_an_edge_that_is_a_contact_in_the_demonstration_weighs_more_than_a_long_one():
    # the same absolute miss of 0.2 on a reference edge of length 0 (a contact) and of length 1.0
    feat_ref = torch.zeros(2, 1, 6)
    feat_ref[1, 0, 0] = 1.0
    feat_sim = feat_ref.clone()
    feat_sim[:, 0, 0] += 0.2
    ones = torch.ones(2)
    _, plain = interaction_reward(feat_sim, feat_ref, ones, ones, w_contact=0.0)
    np.testing.assert_allclose(plain["d_l"].numpy(), [0.2, 0.2], rtol=1e-5)
    _, emphasised = interaction_reward(feat_sim, feat_ref, ones, ones, w_contact=4.0, contact_scale=0.1)
    np.testing.assert_allclose(emphasised["d_l"].numpy(), [0.2 * 5.0, 0.2 * (1.0 + 4.0 * math.exp(-10.0))], rtol=1e-5)
    with pytest.raises(ValueError, match="contact_scale"):
        interaction_reward(feat_sim, feat_ref, ones, ones, contact_scale=0.0)


def test_default_weights_keep_the_far_term_weakest():
    w = RewardWeights()
    assert w.w_far < min(w.w_l, w.w_ed, w.w_cp)
    with pytest.raises(AttributeError):
        w.w_l = 1.0  # frozen


def _fused_inputs(rng: np.random.Generator, worlds: int, k: int, frames: int):
    bodies = 6 * worlds
    body_q = np.concatenate([rng.uniform(-1, 1, (bodies, 3)), ref.random_unit_quaternions(rng, bodies)], 1)
    body_q = body_q.astype(np.float32)
    local = rng.integers(0, 6, (worlds, 2, 22))
    vertex_body = (local + 6 * np.arange(worlds)[:, None, None]).astype(np.int32)
    vertex_offset = rng.uniform(-0.2, 0.2, (worlds, 2, 22, 3)).astype(np.float32)
    ref_edges = rng.integers(0, 22, (frames, k, 2)).astype(np.int32)
    ref_edges[:, 0] = 0
    ref_features = rng.normal(size=(frames, k, 6)).astype(np.float32)
    frame = rng.integers(0, frames, worlds).astype(np.int32)
    L_sim = rng.uniform(0.5, 1.5, worlds).astype(np.float32)
    L_ref = rng.uniform(1.0, 2.0, worlds).astype(np.float32)
    return body_q, vertex_body, vertex_offset, ref_edges, ref_features, frame, L_sim, L_ref


def _reference_fused(body_q, vertex_body, vertex_offset, ref_edges, ref_features, frame, L_sim, L_ref):
    frame = np.clip(frame, 0, ref_features.shape[0] - 1)
    feat_sim = ref.body_q_features(body_q, vertex_body, vertex_offset, ref_edges[frame])
    terms = ref.interaction_terms(feat_sim, ref_features[frame], L_sim, L_ref, *CONTACT.values())
    return ref.interaction_reward(terms, *W_ARGS), np.stack([terms[n] for n in TERM_NAMES], 1)


@pytest.mark.parametrize("worlds, k", [(1, 1), (5, 4), (4, 8)])
def test_fused_reward_equals_the_unfused_composition_and_the_reference(worlds, k):
    rng = np.random.default_rng(20 + k)
    inputs = _fused_inputs(rng, worlds, k, frames=7)
    body_q, vertex_body, vertex_offset, ref_edges, ref_features, frame, L_sim, L_ref = map(torch.from_numpy, inputs)
    out = _poisoned_outputs(worlds)
    reward, terms = fused_interaction_reward(
        body_q, vertex_body, vertex_offset, ref_edges, ref_features, frame, L_sim, L_ref, WEIGHTS, out=out
    )
    assert reward is out[0] and terms is out[1]
    frame_long = frame.long()
    feat_sim = embedded_graph_features_from_body_q(body_q, vertex_body, vertex_offset, ref_edges[frame_long])
    unfused_reward, unfused_terms = interaction_reward(feat_sim, ref_features[frame_long], L_sim, L_ref, *W_ARGS, **CONTACT)
    np.testing.assert_allclose(reward.numpy(), unfused_reward.numpy(), rtol=1e-6, atol=1e-7)
    for c, name in enumerate(TERM_NAMES):
        np.testing.assert_allclose(terms[:, c].numpy(), unfused_terms[name].numpy(), rtol=1e-6, atol=1e-6)
    expected_reward, expected_terms = _reference_fused(*inputs)
    ref.assert_close(reward.numpy(), expected_reward)
    ref.assert_close(terms.numpy(), expected_terms)


@pytest.mark.parametrize("frame_dtype", [torch.int32, torch.int64])
def test_prepared_fused_reward_follows_new_states_and_frames_advanced_in_place(frame_dtype):
    rng = np.random.default_rng(30)
    worlds, k, frames = 6, 4, 5
    inputs = list(_fused_inputs(rng, worlds, k, frames))
    body_q, vertex_body, vertex_offset, ref_edges, ref_features, frame, L_sim, L_ref = inputs
    frame_t = torch.from_numpy(frame.copy()).to(frame_dtype)
    fused = FusedInteractionReward(
        *(wp.array(a, device="cpu") for a in (vertex_body, vertex_offset, ref_edges, ref_features, L_sim, L_ref)),
        weights=WEIGHTS,
        torch_out=True,
    )
    for step in range(3):
        state = np.concatenate([rng.uniform(-1, 1, (len(body_q), 3)), ref.random_unit_quaternions(rng, len(body_q))], 1)
        state = state.astype(np.float32)
        reward, terms = fused(wp.array(state, dtype=wp.transform, device="cpu"), frame_t)
        inputs[0], inputs[5] = state, frame_t.numpy()
        expected_reward, expected_terms = _reference_fused(*inputs)
        ref.assert_close(reward.numpy(), expected_reward)
        ref.assert_close(terms.numpy(), expected_terms)
        frame_t += 2  # past the last frame on the last step: clamped to T - 1


def test_rewards_of_warp_arrays_are_warp_arrays():
    rng = np.random.default_rng(31)
    body_q, *rest = _fused_inputs(rng, 3, 2, 4)
    reward, terms = fused_interaction_reward(
        wp.array(body_q, dtype=wp.transform, device="cpu"), *(wp.array(a, device="cpu") for a in rest)
    )
    assert isinstance(reward, wp.array) and isinstance(terms, wp.array) and terms.shape == (3, 4)
    feats = rng.normal(size=(3, 2, 6)).astype(np.float32)
    lengths = np.ones(3, np.float32)
    reward, named = interaction_reward(*(wp.array(a, device="cpu") for a in (feats, feats[::-1].copy(), lengths, lengths)))
    assert isinstance(reward, wp.array) and all(isinstance(named[n], wp.array) for n in TERM_NAMES)
    expected = ref.interaction_terms(feats, feats[::-1], lengths, lengths, *DEFAULT_CONTACT)
    for name in TERM_NAMES:
        ref.assert_close(named[name].numpy(), expected[name])


def test_root_regularisers_give_height_error_and_tilt_of_each_agent():
    rng = np.random.default_rng(40)
    worlds = 4
    body_q = np.concatenate([rng.uniform(-1, 1, (3 * worlds, 3)), ref.random_unit_quaternions(rng, 3 * worlds)], 1)
    half = math.sqrt(0.5)
    body_q[0, 3:] = [0.0, 0.0, 0.0, 1.0]  # upright: tilt 0
    body_q[1, 3:] = [half, 0.0, 0.0, half]  # rolled 90 degrees: tilt 1
    body_q = body_q.astype(np.float32)
    root_body = (np.array([[0, 1]] * worlds) + 3 * np.arange(worlds)[:, None]).astype(np.int32)
    root_body[0] = [0, 1]
    target = rng.uniform(0.3, 1.0, (worlds, 2)).astype(np.float32)
    up_local = np.zeros((worlds, 2, 3), np.float32)
    up_local[..., 2] = 1.0
    up_local[3, 1] = [0.0, 2.0, 0.0]  # a body whose up is its local y (not unit: normalised)
    out = torch.full((worlds, 2, 2), float("nan"))
    got = root_regularisers(*map(torch.from_numpy, (body_q, root_body, target, up_local)), out=out)
    rot = ref.quaternion_matrix(body_q[root_body, 3:])
    up_world = np.einsum("...ij,...j->...i", rot, up_local / np.linalg.norm(up_local, axis=-1, keepdims=True))
    expected = np.stack([body_q[root_body, 2] - target, 1.0 - up_world[..., 2]], -1)
    ref.assert_close(got.numpy(), expected)
    np.testing.assert_allclose(got[0, :, 1].numpy(), [0.0, 1.0], atol=1e-6)
    default_up = root_regularisers(torch.from_numpy(body_q), torch.from_numpy(root_body), torch.from_numpy(target))
    ref.assert_close(default_up[:3].numpy(), expected[:3])


def test_torque_penalty_is_the_mean_squared_normalised_torque_of_limited_dofs():
    rng = np.random.default_rng(50)
    tau = rng.normal(scale=20.0, size=(5, 7)).astype(np.float32)
    limit = np.array([0.0, 10.0, 20.0, 40.0, 0.0, 5.0, 80.0], np.float32)
    out = torch.full((5,), float("nan"))
    torque_penalty(torch.from_numpy(tau), torch.from_numpy(limit), out=out)
    limited = limit > 0
    expected = ((tau[:, limited].astype(np.float64) / limit[limited]) ** 2).mean(1)
    ref.assert_close(out.numpy(), expected)
    none_limited = torque_penalty(wp.array(tau, device="cpu"), wp.zeros(7, dtype=wp.float32, device="cpu"))
    assert isinstance(none_limited, wp.array)
    np.testing.assert_array_equal(none_limited.numpy(), 0.0)


def test_reward_inputs_of_unlike_shapes_name_the_argument():
    feats = torch.zeros(3, 2, 6)
    with pytest.raises(ValueError, match="feat_sim and feat_ref"):
        interaction_reward(feats, torch.zeros(3, 4, 6), torch.ones(3), torch.ones(3))
    with pytest.raises(ValueError, match="L_sim and L_ref"):
        interaction_reward(feats, feats, torch.ones(2), torch.ones(3))
    with pytest.raises(ValueError, match="frame"):
        fused_interaction_reward(
            torch.zeros(4, 7), torch.zeros(2, 2, 22, dtype=torch.int32), torch.zeros(2, 2, 22, 3),
            torch.zeros(5, 2, 2, dtype=torch.int32), torch.zeros(5, 2, 6), torch.zeros(3, dtype=torch.int32),
            torch.ones(2), torch.ones(2),
        )
