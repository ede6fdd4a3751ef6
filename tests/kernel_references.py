"""Float64 NumPy references for the kernel tests, written from the formulas, independent of kernels/."""

from __future__ import annotations

import numpy as np


def random_unit_quaternions(rng: np.random.Generator, n: int) -> np.ndarray:
    """[n, 4] uniform random rotations as xyzw quaternions."""
    q = rng.normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def quaternion_matrix(q_xyzw: np.ndarray) -> np.ndarray:
    """[..., 4] unit quaternions (x, y, z, w) -> [..., 3, 3] rotation matrices."""
    x, y, z, w = np.moveaxis(np.asarray(q_xyzw, dtype=np.float64), -1, 0)
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
            np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
            np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )


def edge_features(pa: np.ndarray, pb: np.ndarray) -> np.ndarray:
    """[..., 3] endpoints -> [..., 6] (pb - pa, (pa + pb) / 2)."""
    return np.concatenate([pb - pa, (pa + pb) / 2], axis=-1)


def full_graph(pos_a: np.ndarray, pos_b: np.ndarray) -> np.ndarray:
    """[B, Na, 3], [B, Nb, 3] -> [B, Na*Nb, 6], edge i*Nb + j, by explicit loops."""
    pos_a = pos_a.astype(np.float64)
    pos_b = pos_b.astype(np.float64)
    worlds, na, nb = pos_a.shape[0], pos_a.shape[1], pos_b.shape[1]
    out = np.empty((worlds, na * nb, 6))
    for i in range(na):
        for j in range(nb):
            out[:, i * nb + j] = edge_features(pos_a[:, i], pos_b[:, j])
    return out


def vertex_positions(body_q: np.ndarray, vertex_body: np.ndarray, vertex_offset: np.ndarray) -> np.ndarray:
    """body_q [n, 7] (p, q xyzw), vertex_body [W, 2, V], vertex_offset [W, 2, V, 3] -> world [W, 2, V, 3]."""
    q = body_q.astype(np.float64)[vertex_body]
    rot = quaternion_matrix(q[..., 3:])
    return q[..., :3] + np.einsum("...ij,...j->...i", rot, vertex_offset.astype(np.float64))


def body_q_features(body_q, vertex_body, vertex_offset, edge_index) -> np.ndarray:
    """Embedded-graph features [W, k, 6] of edges [W, k, 2] between agent 0 and agent 1."""
    p = vertex_positions(body_q, vertex_body, vertex_offset)
    w = np.arange(edge_index.shape[0])[:, None]
    return edge_features(p[w, 0, edge_index[..., 0]], p[w, 1, edge_index[..., 1]])


def interaction_terms(
    feat_sim, feat_ref, L_sim, L_ref, w_contact: float, contact_scale: float, eps: float = 1e-6
) -> dict[str, np.ndarray]:
    """The DESIGN.md distances in float64: d_l (each edge weighted 1 + w_contact exp(-ref length / L /
    contact_scale)), d_ed (1 - cos; 1 when an xy length < eps), d_cp, d_far."""
    fs = np.asarray(feat_sim, dtype=np.float64)
    fr = np.asarray(feat_ref, dtype=np.float64)
    ls = np.asarray(L_sim, dtype=np.float64)[:, None]
    lr = np.asarray(L_ref, dtype=np.float64)[:, None]
    ref_length = np.linalg.norm(fr[..., :3], axis=-1) / lr
    emphasis = 1.0 + w_contact * np.exp(-ref_length / contact_scale)
    d_l = (emphasis * np.abs(np.linalg.norm(fs[..., :3], axis=-1) / ls - ref_length)).sum(1)
    d_cp = np.abs(fs[..., 5] / ls - fr[..., 5] / lr).sum(1)
    s, r = fs[:, 0, :2], fr[:, 0, :2]
    ns, nr = np.linalg.norm(s, axis=1), np.linalg.norm(r, axis=1)
    degenerate = (ns < eps) | (nr < eps)
    cos = (s * r).sum(1) / np.where(degenerate, 1.0, ns * nr)
    d_ed = np.where(degenerate, 1.0, 1.0 - cos)
    return {"d_l": d_l, "d_ed": d_ed, "d_cp": d_cp, "d_far": d_l.copy()}


def interaction_reward(terms: dict[str, np.ndarray], w_l, w_ed, w_cp, w_far) -> np.ndarray:
    return 0.9 * np.exp(-w_l * terms["d_l"]) * np.exp(-w_ed * terms["d_ed"]) * np.exp(
        -w_cp * terms["d_cp"]
    ) + 0.1 * np.exp(-w_far * terms["d_far"])


def assert_close(actual, expected, rtol: float = 1e-5) -> None:
    """Relative error < rtol, measured against the reference's scale where entries cancel to ~0."""
    actual = np.asarray(actual, dtype=np.float64)
    expected = np.asarray(expected, dtype=np.float64)
    assert actual.shape == expected.shape
    assert np.all(np.isfinite(actual)), "an output element was left unwritten (NaN poison survived)"
    scale = max(float(np.abs(expected).max(initial=0.0)), 1e-3)
    np.testing.assert_allclose(actual, expected, rtol=rtol, atol=rtol * scale)
