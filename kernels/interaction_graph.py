"""Interaction-graph edge features of two characters, batched over worlds (Warp kernels).

An edge joins vertex i of character a to vertex j of character b; its 6-d feature is the relative
position and the midpoint, both in the world frame:

    feature = (p_b[j] - p_a[i], (p_a[i] + p_b[j]) / 2)

The full graph has every pair, edge `e = i * Nb + j`. An embedded graph has k chosen edges per world,
given as `edge_index [worlds, k, 2]` = (i, j); its vertices come either from position arrays or
straight from Newton's `state.body_q` through a per-world table of (body, local offset) per vertex.
Newton lays the worlds' bodies out consecutively in one flat `body_q` (position xyz, quaternion xyzw),
so the table holds global body indices: world w's body b is `w * bodies_per_world + b` for replicated
worlds, or whatever `ModelBuilder` assigned.

Torch in gives torch out and Warp in gives Warp out (zero-copy, see `kernels.array_interop`); every
function takes an optional `out=` array that it overwrites completely. Indices are not range-checked on
the device: they must lie inside the arrays they index.
"""

from __future__ import annotations

import functools

import warp as wp

from kernels.array_interop import (
    ArrayLike,
    any_torch,
    as_body_q,
    as_warp,
    as_warp_points,
    check_same_device,
    output_array,
    returned,
)

FEATURE_DIM = 6
LAYOUTS = ("edge", "vertex", "element")


@wp.kernel
def full_graph_kernel(
    pos_a: wp.array2d(dtype=wp.vec3),  # [B, Na]
    pos_b: wp.array2d(dtype=wp.vec3),  # [B, Nb]
    features: wp.array3d(dtype=wp.float32),  # [B, Na*Nb, 6]
):
    # one thread per (world b, vertex i of a), looping over the vertices of b: on the CPU the loop
    # stays in registers and the thread index is decoded once (bench.kernels compares)
    b, i = wp.tid()
    nb = pos_b.shape[1]
    pa = pos_a[b, i]
    for j in range(nb):
        e = i * nb + j
        pb = pos_b[b, j]
        for c in range(3):
            features[b, e, c] = pb[c] - pa[c]
            features[b, e, c + 3] = 0.5 * (pa[c] + pb[c])


@functools.cache
def full_graph_element_kernel(na: int, nb: int) -> wp.Kernel:
    """The full graph's kernel of one thread per output float for characters of ``na`` and ``nb``
    vertices, one kernel (and module) per pair of sizes."""
    edges = na * nb

    # flat index t = (b * Na*Nb + e) * 6 + c of a one-dimensional launch: neighbouring GPU threads
    # write neighbouring addresses, so the writes, nearly all of the traffic, coalesce; the sizes
    # are compile-time constants, so the index decodes with multiplications rather than divisions,
    # and each thread reads only the two floats it combines
    @wp.kernel(module="unique", enable_backward=False)
    def kernel(
        pos_a: wp.array3d(dtype=wp.float32),  # [B, Na, 3]
        pos_b: wp.array3d(dtype=wp.float32),  # [B, Nb, 3]
        features: wp.array3d(dtype=wp.float32),  # [B, Na*Nb, 6]
    ):
        t = wp.tid()
        f = t // 6
        c = t - 6 * f
        b = f // edges
        e = f - b * edges
        i = e // nb
        j = e - i * nb
        if c < 3:
            features[b, e, c] = pos_b[b, j, c] - pos_a[b, i, c]
        else:
            features[b, e, c] = 0.5 * (pos_a[b, i, c - 3] + pos_b[b, j, c - 3])

    return kernel


def _components(points: wp.array) -> wp.array:
    """A float32 [B, N, 3] view of the wp.vec3 [B, N] array ``points`` (which it keeps referenced)."""
    view = wp.array(ptr=points.ptr, dtype=wp.float32, shape=(*points.shape, 3), strides=(*points.strides, 4), device=points.device)
    view._points_source = points
    return view


@wp.kernel
def full_graph_edge_kernel(
    pos_a: wp.array2d(dtype=wp.vec3),  # [B, Na]
    pos_b: wp.array2d(dtype=wp.vec3),  # [B, Nb]
    features: wp.array3d(dtype=wp.float32),  # [B, Na*Nb, 6]
):
    # one thread per (world b, edge e) of a one-dimensional launch: a multi-dimensional launch
    # decodes its thread index with 64-bit divisions, and one thread per edge reads each vertex
    # pair once for its six values
    t = wp.tid()
    nb = pos_b.shape[1]
    edges = pos_a.shape[1] * nb
    b = t // edges
    e = t - b * edges
    i = e // nb
    pa = pos_a[b, i]
    pb = pos_b[b, e - i * nb]
    d = pb - pa
    mid = 0.5 * (pa + pb)
    for c in range(3):
        features[b, e, c] = d[c]
        features[b, e, c + 3] = mid[c]


@wp.kernel
def embedded_graph_kernel(
    pos_a: wp.array2d(dtype=wp.vec3),  # [B, Na]
    pos_b: wp.array2d(dtype=wp.vec3),  # [B, Nb]
    edge_index: wp.array3d(dtype=wp.int32),  # [B, k, 2]
    features: wp.array3d(dtype=wp.float32),  # [B, k, 6]
):
    # one thread per (world b, edge m)
    b, m = wp.tid()
    pa = pos_a[b, edge_index[b, m, 0]]
    pb = pos_b[b, edge_index[b, m, 1]]
    for c in range(3):
        features[b, m, c] = pb[c] - pa[c]
        features[b, m, c + 3] = 0.5 * (pa[c] + pb[c])


@wp.func
def vertex_world_position(
    body_q: wp.array(dtype=wp.transform),  # [total bodies]
    vertex_body: wp.array3d(dtype=wp.int32),  # [W, 2, V]
    vertex_offset: wp.array4d(dtype=wp.float32),  # [W, 2, V, 3]
    w: int,
    agent: int,
    v: int,
) -> wp.vec3:
    """World position of graph vertex v of one agent: its body's transform applied to the local offset."""
    offset = wp.vec3(vertex_offset[w, agent, v, 0], vertex_offset[w, agent, v, 1], vertex_offset[w, agent, v, 2])
    return wp.transform_point(body_q[vertex_body[w, agent, v]], offset)


@wp.kernel
def embedded_graph_from_body_q_kernel(
    body_q: wp.array(dtype=wp.transform),  # [total bodies]
    vertex_body: wp.array3d(dtype=wp.int32),  # [W, 2, V]
    vertex_offset: wp.array4d(dtype=wp.float32),  # [W, 2, V, 3]
    edge_index: wp.array3d(dtype=wp.int32),  # [W, k, 2]
    features: wp.array3d(dtype=wp.float32),  # [W, k, 6]
):
    # one thread per (world w, edge m)
    w, m = wp.tid()
    pa = vertex_world_position(body_q, vertex_body, vertex_offset, w, 0, edge_index[w, m, 0])
    pb = vertex_world_position(body_q, vertex_body, vertex_offset, w, 1, edge_index[w, m, 1])
    d = pb - pa
    mid = 0.5 * (pa + pb)
    for c in range(3):
        features[w, m, c] = d[c]
        features[w, m, c + 3] = mid[c]


def _check_positions(pos_a: wp.array, pos_b: wp.array) -> None:
    if pos_a.shape[0] != pos_b.shape[0]:
        raise ValueError(f"pos_a and pos_b must have the same worlds B, got {pos_a.shape[0]} and {pos_b.shape[0]}")


def full_graph_features(pos_a: ArrayLike, pos_b: ArrayLike, out: ArrayLike | None = None, layout: str | None = None) -> ArrayLike:
    """Features of the fully connected graph between two characters.

    pos_a [B, Na, 3], pos_b [B, Nb, 3] -> features [B, Na*Nb, 6], edge e = i*Nb + j, feature
    (pos_b[j] - pos_a[i], (pos_a[i] + pos_b[j]) / 2). `out` [B, Na*Nb, 6] float32, if given, is
    overwritten and returned. Positions may also be Warp arrays of wp.vec3 [B, N]. `layout`: the
    threads the kernel runs, one of `LAYOUTS`: "edge", one per edge (the default on CUDA);
    "vertex", one per vertex of a looping over b (the default on the CPU, where the loop stays in
    registers); "element", one per output value (one kernel per Na, Nb). bench.kernels compares them.
    """
    if layout is not None and layout not in LAYOUTS:
        raise ValueError(f"layout must be one of {', '.join(LAYOUTS)}, got {layout!r}")
    torch_out = any_torch(pos_a, pos_b)
    a = as_warp_points(pos_a, "pos_a")
    b = as_warp_points(pos_b, "pos_b")
    _check_positions(a, b)
    device = check_same_device({"pos_a": a, "pos_b": b})
    worlds, na, nb = a.shape[0], a.shape[1], b.shape[1]
    features = output_array(out, (worlds, na * nb, FEATURE_DIM), device, "out")
    layout = layout or ("edge" if device.is_cuda else "vertex")
    inputs = [a, b]
    if layout == "edge":
        dim, kernel = worlds * na * nb, full_graph_edge_kernel
    elif layout == "element":
        dim = worlds * na * nb * FEATURE_DIM
        if dim >= 2**31:
            raise ValueError(f"layout 'element' indexes its {dim} output values with 32-bit threads: use 'edge'")
        kernel, inputs = full_graph_element_kernel(na, nb), [_components(a), _components(b)]
    else:
        dim, kernel = (worlds, na), full_graph_kernel
    wp.launch(kernel, dim=dim, inputs=inputs, outputs=[features], device=device)
    return returned(features, out, torch_out)


def embedded_graph_features(
    pos_a: ArrayLike, pos_b: ArrayLike, edge_index: ArrayLike, out: ArrayLike | None = None
) -> ArrayLike:
    """Features of k chosen edges per world.

    pos_a [B, Na, 3], pos_b [B, Nb, 3], edge_index [B, k, 2] int32 (vertex i of a, vertex j of b)
    -> features [B, k, 6], the same feature as `full_graph_features`.
    """
    torch_out = any_torch(pos_a, pos_b, edge_index)
    a = as_warp_points(pos_a, "pos_a")
    b = as_warp_points(pos_b, "pos_b")
    edges = as_warp(edge_index, wp.int32, 3, "edge_index")
    _check_positions(a, b)
    if edges.shape[0] != a.shape[0] or edges.shape[2] != 2:
        raise ValueError(f"edge_index must be [B={a.shape[0]}, k, 2], got {edges.shape}")
    device = check_same_device({"pos_a": a, "pos_b": b, "edge_index": edges})
    worlds, k = edges.shape[0], edges.shape[1]
    features = output_array(out, (worlds, k, FEATURE_DIM), device, "out")
    wp.launch(embedded_graph_kernel, dim=(worlds, k), inputs=[a, b, edges], outputs=[features], device=device)
    return returned(features, out, torch_out)


def check_vertex_table(vertex_body: wp.array, vertex_offset: wp.array) -> None:
    """Raise unless vertex_body is [W, 2, V] and vertex_offset [W, 2, V, 3] of the same W and V."""
    if vertex_body.shape[1] != 2:
        raise ValueError(f"vertex_body must be [W, 2, V] (two agents), got {vertex_body.shape}")
    if tuple(vertex_offset.shape) != tuple(vertex_body.shape) + (3,):
        raise ValueError(f"vertex_offset must be {tuple(vertex_body.shape) + (3,)}, got {vertex_offset.shape}")


def embedded_graph_features_from_body_q(
    body_q: ArrayLike,
    vertex_body: ArrayLike,
    vertex_offset: ArrayLike,
    edge_index: ArrayLike,
    out: ArrayLike | None = None,
) -> ArrayLike:
    """Embedded-graph features of the simulated agents, read straight from Newton's state.

    body_q: `state.body_q`, wp.transform [total bodies] (or a float32 tensor [..., 7]: position xyz,
    quaternion xyzw); vertex_body [W, 2, V] int32: global body index of graph vertex v of agent 0 / 1;
    vertex_offset [W, 2, V, 3] float32: that vertex in its body's frame (e.g. a gripper tip);
    edge_index [W, k, 2] int32 (vertex of agent 0, vertex of agent 1) -> features [W, k, 6].
    """
    torch_out = any_torch(body_q, vertex_body, vertex_offset, edge_index)
    q = as_body_q(body_q)
    vb = as_warp(vertex_body, wp.int32, 3, "vertex_body")
    vo = as_warp(vertex_offset, wp.float32, 4, "vertex_offset")
    edges = as_warp(edge_index, wp.int32, 3, "edge_index")
    check_vertex_table(vb, vo)
    if edges.shape[0] != vb.shape[0] or edges.shape[2] != 2:
        raise ValueError(f"edge_index must be [W={vb.shape[0]}, k, 2], got {edges.shape}")
    device = check_same_device({"body_q": q, "vertex_body": vb, "vertex_offset": vo, "edge_index": edges})
    worlds, k = edges.shape[0], edges.shape[1]
    features = output_array(out, (worlds, k, FEATURE_DIM), device, "out")
    wp.launch(
        embedded_graph_from_body_q_kernel, dim=(worlds, k), inputs=[q, vb, vo, edges], outputs=[features], device=device
    )
    return returned(features, out, torch_out)
