"""Interaction-graph feature kernels against float64 NumPy references (CPU, small sizes)."""

from __future__ import annotations

import numpy as np
import pytest
import torch
import warp as wp

import kernel_references as ref
from kernels.interaction_graph import (
    LAYOUTS,
    embedded_graph_features,
    embedded_graph_features_from_body_q,
    full_graph_features,
)

DEVICE = "cpu"


def _poisoned(shape: tuple[int, ...]) -> torch.Tensor:
    return torch.full(shape, float("nan"), dtype=torch.float32)


def _random_body_q(rng: np.random.Generator, bodies: int) -> np.ndarray:
    """[bodies, 7] random poses: positions within a few metres, uniform random rotations."""
    return np.concatenate([rng.uniform(-2, 2, (bodies, 3)), ref.random_unit_quaternions(rng, bodies)], 1).astype(
        np.float32
    )


@pytest.mark.parametrize("layout", LAYOUTS)
@pytest.mark.parametrize("worlds, na, nb", [(1, 22, 22), (3, 5, 4), (7, 1, 6), (2, 22, 9)])
def test_full_graph_features_match_the_float64_reference_and_fill_every_element(worlds, na, nb, layout):
    # every thread layout (the CPU's default, the GPU's and the third) on the CPU
    rng = np.random.default_rng(worlds * 100 + na * 10 + nb)
    pos_a = rng.normal(size=(worlds, na, 3)).astype(np.float32)
    pos_b = rng.normal(size=(worlds, nb, 3)).astype(np.float32)
    out = _poisoned((worlds, na * nb, 6))
    got = full_graph_features(torch.from_numpy(pos_a), torch.from_numpy(pos_b), out=out, layout=layout)
    assert got is out
    ref.assert_close(got.numpy(), ref.full_graph(pos_a, pos_b))


@pytest.mark.parametrize("layout", LAYOUTS)
def test_full_graph_features_read_strided_warp_points(layout):
    # every other vertex of a wider Warp array: the kernels index the points through their strides
    rng = np.random.default_rng(5)
    wide_a = rng.normal(size=(3, 10, 3)).astype(np.float32)
    wide_b = rng.normal(size=(3, 8, 3)).astype(np.float32)
    pos_a = wp.array(wide_a, dtype=wp.vec3, device=DEVICE)[:, ::2]
    pos_b = wp.array(wide_b, dtype=wp.vec3, device=DEVICE)[:, 1::2]
    assert not pos_a.is_contiguous
    got = full_graph_features(pos_a, pos_b, layout=layout)
    ref.assert_close(got.numpy(), ref.full_graph(wide_a[:, ::2], wide_b[:, 1::2]))


def test_full_graph_edge_e_joins_vertex_e_div_nb_of_a_to_vertex_e_mod_nb_of_b():
    pos_a = torch.tensor([[[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]]])
    pos_b = torch.tensor([[[0.0, 2.0, 0.0], [0.0, 0.0, 4.0], [0.0, 6.0, 0.0]]])
    feats = full_graph_features(pos_a, pos_b)
    assert feats.shape == (1, 6, 6)
    # e = 1*3 + 1: a[1] = (1,0,0) to b[1] = (0,0,4)
    np.testing.assert_allclose(feats[0, 4].numpy(), [-1.0, 0.0, 4.0, 0.5, 0.0, 2.0])


def test_an_unknown_full_graph_layout_is_refused_by_name():
    with pytest.raises(ValueError, match="'diagonal'"):
        full_graph_features(torch.zeros(1, 2, 3), torch.zeros(1, 2, 3), layout="diagonal")


@pytest.mark.parametrize("worlds, k", [(1, 1), (5, 4), (3, 8)])
def test_embedded_graph_features_gather_the_chosen_edges(worlds, k):
    rng = np.random.default_rng(k)
    na, nb = 22, 13
    pos_a = rng.normal(size=(worlds, na, 3)).astype(np.float32)
    pos_b = rng.normal(size=(worlds, nb, 3)).astype(np.float32)
    edges = np.stack([rng.integers(0, na, (worlds, k)), rng.integers(0, nb, (worlds, k))], -1).astype(np.int32)
    out = _poisoned((worlds, k, 6))
    embedded_graph_features(torch.from_numpy(pos_a), torch.from_numpy(pos_b), torch.from_numpy(edges), out=out)
    expected = ref.full_graph(pos_a, pos_b)[np.arange(worlds)[:, None], edges[..., 0] * nb + edges[..., 1]]
    ref.assert_close(out.numpy(), expected)


@pytest.mark.parametrize("worlds, k", [(1, 1), (3, 4), (6, 8)])
def test_body_q_features_equal_the_quaternion_rotation_reference(worlds, k):
    rng = np.random.default_rng(10 + k)
    bodies_per_world, vertices = 5, 22
    body_q = _random_body_q(rng, worlds * bodies_per_world)
    # each world's vertices sit on that world's bodies (global indices), at random local offsets
    local = rng.integers(0, bodies_per_world, (worlds, 2, vertices))
    vertex_body = (local + bodies_per_world * np.arange(worlds)[:, None, None]).astype(np.int32)
    vertex_offset = rng.uniform(-0.3, 0.3, (worlds, 2, vertices, 3)).astype(np.float32)
    edges = rng.integers(0, vertices, (worlds, k, 2)).astype(np.int32)
    out = wp.array(np.full((worlds, k, 6), np.nan, np.float32), device=DEVICE)
    got = embedded_graph_features_from_body_q(
        wp.array(body_q, dtype=wp.transform, device=DEVICE),
        wp.array(vertex_body, dtype=wp.int32, device=DEVICE),
        wp.array(vertex_offset, dtype=wp.float32, device=DEVICE),
        wp.array(edges, dtype=wp.int32, device=DEVICE),
        out=out,
    )
    assert got is out
    ref.assert_close(got.numpy(), ref.body_q_features(body_q, vertex_body, vertex_offset, edges))


def test_torch_in_gives_torch_out_and_warp_in_gives_warp_out_sharing_memory():
    pos_a = torch.randn(2, 3, 3)
    pos_b = torch.randn(2, 4, 3)
    from_torch = full_graph_features(pos_a, pos_b)
    assert isinstance(from_torch, torch.Tensor) and from_torch.shape == (2, 12, 6)
    wa, wb = wp.from_torch(pos_a), wp.from_torch(pos_b)
    out = wp.empty((2, 12, 6), dtype=wp.float32, device=DEVICE)
    from_warp = full_graph_features(wa, wb, out=out)
    assert isinstance(from_warp, wp.array) and from_warp.ptr == out.ptr
    np.testing.assert_array_equal(from_warp.numpy(), from_torch.numpy())
    from_vec3 = full_graph_features(wp.from_torch(pos_a, dtype=wp.vec3), wp.from_torch(pos_b, dtype=wp.vec3))
    np.testing.assert_array_equal(from_vec3.numpy(), from_torch.numpy())
    edges = torch.zeros(2, 1, 2, dtype=torch.int32)
    assert isinstance(embedded_graph_features(wa, wb, wp.from_torch(edges)), wp.array)
    assert isinstance(embedded_graph_features(pos_a, pos_b, edges), torch.Tensor)


def test_strided_and_float64_tensors_are_read_correctly():
    rng = np.random.default_rng(2)
    pos_a = rng.normal(size=(3, 10, 3))
    pos_b = rng.normal(size=(3, 4, 3))
    every_other = torch.from_numpy(pos_a)[:, ::2]  # float64 and not contiguous: copied once
    got = full_graph_features(every_other, torch.from_numpy(pos_b))
    assert got.dtype == torch.float32
    ref.assert_close(got.numpy(), ref.full_graph(pos_a[:, ::2], pos_b))


def test_body_q_as_a_torch_view_of_newton_state_gives_the_same_features():
    rng = np.random.default_rng(3)
    body_q = _random_body_q(rng, 8)
    vertex_body = rng.integers(0, 8, (2, 2, 22)).astype(np.int32)
    vertex_offset = rng.normal(size=(2, 2, 22, 3)).astype(np.float32)
    edges = rng.integers(0, 22, (2, 4, 2)).astype(np.int32)
    got = embedded_graph_features_from_body_q(
        torch.from_numpy(body_q).view(2, 4, 7),
        torch.from_numpy(vertex_body),
        torch.from_numpy(vertex_offset),
        torch.from_numpy(edges.astype(np.int64)),  # int64 indices are converted
    )
    assert isinstance(got, torch.Tensor)
    ref.assert_close(got.numpy(), ref.body_q_features(body_q, vertex_body, vertex_offset, edges))


def test_features_from_a_newton_model_state_follow_its_bodies():
    newton = pytest.importorskip("newton")
    rng = np.random.default_rng(4)
    builder = newton.ModelBuilder()
    for world in range(2):
        builder.begin_world()
        for agent in range(2):
            body = builder.add_body(xform=wp.transform(wp.vec3(agent, world, 1.0), wp.quat_identity()))
            builder.add_shape_sphere(body, radius=0.1)
        builder.end_world()
    model = builder.finalize(device=DEVICE)
    state = model.state()
    body_q = _random_body_q(rng, model.body_count)
    state.body_q.assign(body_q)
    # one body per agent: vertex v sits at offset v * 1 cm along a random direction of the body
    vertex_body = np.array([[[2 * w] * 22, [2 * w + 1] * 22] for w in range(2)], dtype=np.int32)
    vertex_offset = (np.arange(22)[None, None, :, None] * 0.01 * rng.normal(size=(2, 2, 1, 3))).astype(np.float32)
    edges = np.array([[[0, 0], [21, 3]], [[5, 21], [0, 0]]], dtype=np.int32)
    got = embedded_graph_features_from_body_q(
        state.body_q, wp.array(vertex_body, device=DEVICE), wp.array(vertex_offset, device=DEVICE),
        wp.array(edges, device=DEVICE),
    )
    ref.assert_close(got.numpy(), ref.body_q_features(body_q, vertex_body, vertex_offset, edges))


def test_mismatched_shapes_name_the_argument():
    with pytest.raises(ValueError, match="pos_a and pos_b"):
        full_graph_features(torch.zeros(2, 3, 3), torch.zeros(3, 3, 3))
    with pytest.raises(ValueError, match="edge_index"):
        embedded_graph_features(torch.zeros(2, 3, 3), torch.zeros(2, 3, 3), torch.zeros(2, 4, 3, dtype=torch.int32))
    with pytest.raises(ValueError, match="out"):
        full_graph_features(torch.zeros(2, 3, 3), torch.zeros(2, 3, 3), out=torch.zeros(2, 8, 6))
