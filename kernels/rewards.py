"""Interaction-imitation reward and regularisers, per world (Warp kernels).

Interaction consistency (the one source of this formula). With the simulated agents' embedded-graph
features F^ [k, 6], the reference features F [k, 6] and morphology lengths L^ (sim) and L (reference):

    d_l   = sum_m c_m | |F^_m[:3]| / L^ - |F_m[:3]| / L |      edge lengths
    c_m   = 1 + w_contact exp(-(|F_m[:3]| / L) / contact_scale)   contact emphasis
    d_ed  = 1 - cos(angle between xy of F^_0[:3] and xy of F_0[:3])   root-edge heading (edge 0)
    d_cp  = sum_m | F^_m[5] / L^ - F_m[5] / L |                edge-midpoint heights
    d_far = d_l
    r     = 0.9 exp(-w_l d_l) exp(-w_ed d_ed) exp(-w_cp d_cp) + 0.1 exp(-w_far d_far)

The contact emphasis c_m is not in the paper's formula (there c_m = 1, i.e. ``w_contact = 0``). An
edge that is (nearly) a contact in the demonstration, such as held hands, weighs up to 1 + w_contact
times a long one. With equal weights, a body whose reach differs from the demonstrators' (a Stretch,
whose arm slides out sideways) scores better by keeping the long root-root edge exact and its
grippers apart than by stepping back far enough to join them; the joined hands are what a person
sees of the interaction.

d_ed is computed as |u^ - u|^2 / 2 with u^, u the unit xy directions (equal to 1 - cos, without the
cancellation of 1 - cos for small angles). Zero-length guard: when either xy projection is shorter than
`ROOT_EDGE_XY_EPS` metres the heading is undefined and d_ed = 1 (the value of perpendicular headings).
L^ and L must be positive. Terms are returned as `terms [W, 4]` with columns `TERM_NAMES`.

Regularisers (after CrossLoco), per world and agent:
    height error = z of the root body - target height (metres, signed)
    tilt         = 1 - up_z, up = the root body's local up axis rotated to the world (0 upright,
                   1 lying on its side, 2 upside down): lateral orientation, roll and pitch together
                   and blind to yaw
    torque       = mean over actuated dofs of (tau / effort_limit)^2, dofs with limit <= 0 left out.
"""

from __future__ import annotations

from dataclasses import dataclass

import warp as wp

from kernels.array_interop import (
    ArrayLike,
    any_torch,
    as_body_q,
    as_warp,
    check_same_device,
    output_array,
    returned,
)
from kernels.interaction_graph import FEATURE_DIM, check_vertex_table, vertex_world_position

TERM_NAMES = ("d_l", "d_ed", "d_cp", "d_far")
ROOT_EDGE_XY_EPS = wp.constant(1.0e-6)


@dataclass(frozen=True)
class RewardWeights:
    """Weights of the interaction reward; w_far is much lower than the others, as in the paper, so the
    far term still rewards progress when the agents are far from the reference."""

    w_l: float = 2.0
    w_ed: float = 2.0
    w_cp: float = 2.0
    w_far: float = 0.5
    #: extra weight of an edge of the demonstration's length 0 (contact emphasis; 0: the paper's d_l)
    w_contact: float = 4.0
    #: reference edge length (/ L) over which the emphasis decays by e
    contact_scale: float = 0.1


@wp.func
def root_edge_heading_distance(sx: float, sy: float, rx: float, ry: float) -> float:
    """1 - cos of the angle between the xy vectors s and r, as |s/|s| - r/|r||^2 / 2; 1 if either is ~0."""
    ls = wp.sqrt(sx * sx + sy * sy)
    lr = wp.sqrt(rx * rx + ry * ry)
    if ls < ROOT_EDGE_XY_EPS or lr < ROOT_EDGE_XY_EPS:
        return 1.0
    dx = sx / ls - rx / lr
    dy = sy / ls - ry / lr
    return 0.5 * (dx * dx + dy * dy)


@wp.func
def combined_reward(
    d_l: float, d_ed: float, d_cp: float, d_far: float, w_l: float, w_ed: float, w_cp: float, w_far: float
) -> float:
    """r = 0.9 exp(-w_l d_l) exp(-w_ed d_ed) exp(-w_cp d_cp) + 0.1 exp(-w_far d_far)."""
    return 0.9 * wp.exp(-(w_l * d_l + w_ed * d_ed + w_cp * d_cp)) + 0.1 * wp.exp(-w_far * d_far)


@wp.func
def edge_length_distance(s: wp.vec3, r: wp.vec3, inv_ls: float, inv_lr: float, w_contact: float, contact_scale: float) -> float:
    """One edge's term of d_l: c | |s|/L^ - |r|/L |, c = 1 + w_contact exp(-(|r|/L) / contact_scale)."""
    ref = wp.length(r) * inv_lr
    return (1.0 + w_contact * wp.exp(-ref / contact_scale)) * wp.abs(wp.length(s) * inv_ls - ref)


@wp.func
def edge_height_distance(h_sim: float, h_ref: float, inv_ls: float, inv_lr: float) -> float:
    """One edge's term of d_cp: | h^/L^ - h/L | of the midpoint heights."""
    return wp.abs(h_sim * inv_ls - h_ref * inv_lr)


@wp.func
def store_reward(
    b: int,
    d_l: float,
    d_ed: float,
    d_cp: float,
    w_l: float,
    w_ed: float,
    w_cp: float,
    w_far: float,
    reward: wp.array(dtype=wp.float32),
    terms: wp.array2d(dtype=wp.float32),
):
    """Write world b's reward and its terms (d_far = d_l)."""
    reward[b] = combined_reward(d_l, d_ed, d_cp, d_l, w_l, w_ed, w_cp, w_far)
    terms[b, 0] = d_l
    terms[b, 1] = d_ed
    terms[b, 2] = d_cp
    terms[b, 3] = d_l


@wp.kernel
def interaction_reward_kernel(
    feat_sim: wp.array3d(dtype=wp.float32),  # [B, k, 6]
    feat_ref: wp.array3d(dtype=wp.float32),  # [B, k, 6]
    length_sim: wp.array(dtype=wp.float32),  # [B]
    length_ref: wp.array(dtype=wp.float32),  # [B]
    w_l: float,
    w_ed: float,
    w_cp: float,
    w_far: float,
    w_contact: float,
    contact_scale: float,
    reward: wp.array(dtype=wp.float32),  # [B]
    terms: wp.array2d(dtype=wp.float32),  # [B, 4]
):
    # one thread per world, looping over its k edges
    b = wp.tid()
    inv_ls = 1.0 / length_sim[b]
    inv_lr = 1.0 / length_ref[b]
    d_l = float(0.0)
    d_cp = float(0.0)
    for m in range(feat_sim.shape[1]):
        s = wp.vec3(feat_sim[b, m, 0], feat_sim[b, m, 1], feat_sim[b, m, 2])
        r = wp.vec3(feat_ref[b, m, 0], feat_ref[b, m, 1], feat_ref[b, m, 2])
        d_l += edge_length_distance(s, r, inv_ls, inv_lr, w_contact, contact_scale)
        d_cp += edge_height_distance(feat_sim[b, m, 5], feat_ref[b, m, 5], inv_ls, inv_lr)
    d_ed = root_edge_heading_distance(feat_sim[b, 0, 0], feat_sim[b, 0, 1], feat_ref[b, 0, 0], feat_ref[b, 0, 1])
    store_reward(b, d_l, d_ed, d_cp, w_l, w_ed, w_cp, w_far, reward, terms)


@wp.kernel
def fused_interaction_reward_kernel(
    body_q: wp.array(dtype=wp.transform),  # [total bodies]
    vertex_body: wp.array3d(dtype=wp.int32),  # [W, 2, V]
    vertex_offset: wp.array4d(dtype=wp.float32),  # [W, 2, V, 3]
    ref_edge_index: wp.array3d(dtype=wp.int32),  # [T, k, 2]
    ref_features: wp.array3d(dtype=wp.float32),  # [T, k, 6]
    frame: wp.array(dtype=wp.int32),  # [W]
    length_sim: wp.array(dtype=wp.float32),  # [W]
    length_ref: wp.array(dtype=wp.float32),  # [W]
    w_l: float,
    w_ed: float,
    w_cp: float,
    w_far: float,
    w_contact: float,
    contact_scale: float,
    reward: wp.array(dtype=wp.float32),  # [W]
    terms: wp.array2d(dtype=wp.float32),  # [W, 4]
):
    # one thread per world: gather its k edges at its frame, compare with the reference, reduce
    w = wp.tid()
    t = wp.clamp(frame[w], 0, ref_features.shape[0] - 1)
    inv_ls = 1.0 / length_sim[w]
    inv_lr = 1.0 / length_ref[w]
    d_l = float(0.0)
    d_cp = float(0.0)
    d_ed = float(1.0)
    for m in range(ref_features.shape[1]):
        pa = vertex_world_position(body_q, vertex_body, vertex_offset, w, 0, ref_edge_index[t, m, 0])
        pb = vertex_world_position(body_q, vertex_body, vertex_offset, w, 1, ref_edge_index[t, m, 1])
        s = pb - pa
        r = wp.vec3(ref_features[t, m, 0], ref_features[t, m, 1], ref_features[t, m, 2])
        d_l += edge_length_distance(s, r, inv_ls, inv_lr, w_contact, contact_scale)
        d_cp += edge_height_distance(0.5 * (pa[2] + pb[2]), ref_features[t, m, 5], inv_ls, inv_lr)
        if m == 0:
            d_ed = root_edge_heading_distance(s[0], s[1], r[0], r[1])
    store_reward(w, d_l, d_ed, d_cp, w_l, w_ed, w_cp, w_far, reward, terms)


@wp.kernel
def root_regularisers_kernel(
    body_q: wp.array(dtype=wp.transform),  # [total bodies]
    root_body: wp.array2d(dtype=wp.int32),  # [W, 2]
    target_height: wp.array2d(dtype=wp.float32),  # [W, 2]
    up_local: wp.array3d(dtype=wp.float32),  # [W, 2, 3], or [0, 2, 3] for +z everywhere
    out: wp.array3d(dtype=wp.float32),  # [W, 2, 2]
):
    # one thread per (world, agent)
    w, agent = wp.tid()
    x = body_q[root_body[w, agent]]
    up = wp.vec3(0.0, 0.0, 1.0)
    if up_local.shape[0] > 0:
        up = wp.vec3(up_local[w, agent, 0], up_local[w, agent, 1], up_local[w, agent, 2])
    up_world = wp.quat_rotate(wp.transform_get_rotation(x), wp.normalize(up))
    out[w, agent, 0] = wp.transform_get_translation(x)[2] - target_height[w, agent]
    out[w, agent, 1] = 1.0 - up_world[2]


@wp.kernel
def torque_penalty_kernel(
    tau: wp.array2d(dtype=wp.float32),  # [W, D]
    effort_limit: wp.array(dtype=wp.float32),  # [D]
    penalty: wp.array(dtype=wp.float32),  # [W]
):
    # one thread per world, looping over its dofs
    w = wp.tid()
    total = float(0.0)
    count = int(0)
    for d in range(tau.shape[1]):
        limit = effort_limit[d]
        if limit > 0.0:
            x = tau[w, d] / limit
            total += x * x
            count += 1
    penalty[w] = total / float(wp.max(count, 1))


def _check_reward_lengths(length_sim: wp.array, length_ref: wp.array, worlds: int) -> None:
    if length_sim.shape[0] != worlds or length_ref.shape[0] != worlds:
        raise ValueError(f"L_sim and L_ref must be [{worlds}], got {length_sim.shape} and {length_ref.shape}")


def interaction_reward(
    feat_sim: ArrayLike,
    feat_ref: ArrayLike,
    L_sim: ArrayLike,
    L_ref: ArrayLike,
    w_l: float = RewardWeights.w_l,
    w_ed: float = RewardWeights.w_ed,
    w_cp: float = RewardWeights.w_cp,
    w_far: float = RewardWeights.w_far,
    out: tuple[ArrayLike, ArrayLike] | None = None,
    w_contact: float = RewardWeights.w_contact,
    contact_scale: float = RewardWeights.contact_scale,
) -> tuple[ArrayLike, dict[str, ArrayLike]]:
    """Interaction-consistency reward from ready-made features (formula in the module docstring).

    feat_sim, feat_ref [B, k, 6] (edge 0 the root edge), L_sim, L_ref [B] -> (reward [B],
    {"d_l", "d_ed", "d_cp", "d_far"} each [B], views of the columns of one [B, 4] array).
    `out` = (reward [B], terms [B, 4]) float32, if given, is overwritten.
    """
    if not contact_scale > 0:
        raise ValueError(f"contact_scale must be positive, got {contact_scale}")
    torch_out = any_torch(feat_sim, feat_ref, L_sim, L_ref)
    fs = as_warp(feat_sim, wp.float32, 3, "feat_sim")
    fr = as_warp(feat_ref, wp.float32, 3, "feat_ref")
    ls = as_warp(L_sim, wp.float32, 1, "L_sim")
    lr = as_warp(L_ref, wp.float32, 1, "L_ref")
    if tuple(fs.shape) != tuple(fr.shape) or fs.shape[2] != FEATURE_DIM or fs.shape[1] < 1:
        raise ValueError(f"feat_sim and feat_ref must both be [B, k >= 1, 6], got {fs.shape} and {fr.shape}")
    worlds = fs.shape[0]
    _check_reward_lengths(ls, lr, worlds)
    device = check_same_device({"feat_sim": fs, "feat_ref": fr, "L_sim": ls, "L_ref": lr})
    given_reward, given_terms = (None, None) if out is None else out
    reward = output_array(given_reward, (worlds,), device, "out[0]")
    terms = output_array(given_terms, (worlds, len(TERM_NAMES)), device, "out[1]")
    wp.launch(
        interaction_reward_kernel,
        dim=worlds,
        inputs=[fs, fr, ls, lr, float(w_l), float(w_ed), float(w_cp), float(w_far), float(w_contact), float(contact_scale)],
        outputs=[reward, terms],
        device=device,
    )
    terms_r = returned(terms, given_terms, torch_out)
    return returned(reward, given_reward, torch_out), {name: terms_r[:, c] for c, name in enumerate(TERM_NAMES)}


class _FusedStatic:
    """The per-episode inputs of the fused reward, converted and checked once, and its outputs."""

    def __init__(self, vertex_body, vertex_offset, ref_edge_index, ref_features, L_sim, L_ref, weights, out, torch_out):
        vb = as_warp(vertex_body, wp.int32, 3, "vertex_body")
        vo = as_warp(vertex_offset, wp.float32, 4, "vertex_offset")
        edges = as_warp(ref_edge_index, wp.int32, 3, "ref_edge_index")
        feats = as_warp(ref_features, wp.float32, 3, "ref_features")
        ls = as_warp(L_sim, wp.float32, 1, "L_sim")
        lr = as_warp(L_ref, wp.float32, 1, "L_ref")
        check_vertex_table(vb, vo)
        frames, k = feats.shape[0], feats.shape[1]
        if feats.shape[2] != FEATURE_DIM or k < 1 or tuple(edges.shape) != (frames, k, 2):
            raise ValueError(
                f"ref_features must be [T, k >= 1, 6] and ref_edge_index [T, k, 2], got {feats.shape} and {edges.shape}"
            )
        self.worlds = vb.shape[0]
        _check_reward_lengths(ls, lr, self.worlds)
        self.device = check_same_device(
            {
                "vertex_body": vb,
                "vertex_offset": vo,
                "ref_edge_index": edges,
                "ref_features": feats,
                "L_sim": ls,
                "L_ref": lr,
            }
        )
        self.arrays = (vb, vo, edges, feats)
        self.lengths = (ls, lr)
        self.weights = tuple(
            float(getattr(weights, name)) for name in ("w_l", "w_ed", "w_cp", "w_far", "w_contact", "contact_scale")
        )
        given_reward, given_terms = (None, None) if out is None else out
        self.reward = output_array(given_reward, (self.worlds,), self.device, "out[0]")
        self.terms = output_array(given_terms, (self.worlds, len(TERM_NAMES)), self.device, "out[1]")
        self.returned = (
            returned(self.reward, given_reward, torch_out),
            returned(self.terms, given_terms, torch_out),
        )

    def frame_array(self, frame: ArrayLike) -> wp.array:
        f = as_warp(frame, wp.int32, 1, "frame")
        if f.shape[0] != self.worlds or f.device != self.device:
            raise ValueError(f"frame must be [{self.worlds}] on {self.device}, got {f.shape} on {f.device}")
        return f

    def body_q_array(self, body_q: ArrayLike) -> wp.array:
        q = as_body_q(body_q)
        if q.device != self.device:
            raise ValueError(f"body_q is on {q.device}, the reward's inputs on {self.device}")
        return q

    def inputs(self, q: wp.array, f: wp.array) -> list:
        return [q, *self.arrays, f, *self.lengths, *self.weights]


class FusedInteractionReward:
    """The training loop's reward: one prepared launch from `body_q` and the world frames.

    Converts the per-episode inputs once (an input that needed a copy, being of another dtype or not
    contiguous, is a snapshot) and reuses one pair of output arrays, so each call costs one recorded
    kernel launch. Arguments as in `fused_interaction_reward`; outputs are torch tensors if `torch_out`
    (default: if any argument here is a torch tensor). Calling returns the same output objects each
    time, overwritten (copy them to keep a step's values).
    """

    def __init__(
        self,
        vertex_body: ArrayLike,
        vertex_offset: ArrayLike,
        ref_edge_index: ArrayLike,
        ref_features: ArrayLike,
        L_sim: ArrayLike,
        L_ref: ArrayLike,
        weights: RewardWeights = RewardWeights(),
        out: tuple[ArrayLike, ArrayLike] | None = None,
        torch_out: bool | None = None,
    ) -> None:
        if torch_out is None:
            torch_out = any_torch(vertex_body, vertex_offset, ref_edge_index, ref_features, L_sim, L_ref)
        self._static = _FusedStatic(
            vertex_body, vertex_offset, ref_edge_index, ref_features, L_sim, L_ref, weights, out, torch_out
        )
        st = self._static
        self.worlds, self.device = st.worlds, st.device
        placeholder_q = wp.empty(1, dtype=wp.transform, device=st.device)
        placeholder_frame = wp.empty(st.worlds, dtype=wp.int32, device=st.device)
        self._launch = wp.launch(
            fused_interaction_reward_kernel,
            dim=st.worlds,
            inputs=st.inputs(placeholder_q, placeholder_frame),
            outputs=[st.reward, st.terms],
            device=st.device,
            record_cmd=True,
        )
        self._frame_source: object = None
        self._frame: wp.array | None = None

    def __call__(self, body_q: ArrayLike, frame: ArrayLike) -> tuple[ArrayLike, ArrayLike]:
        """body_q wp.transform [total bodies] (or a float32 tensor [..., 7]), frame [W] int32 ->
        (reward [W], terms [W, 4] columns d_l, d_ed, d_cp, d_far)."""
        if frame is not self._frame_source:
            f = self._static.frame_array(frame)
            self._launch.set_param_at_index(5, f)
            # a frame array advanced in place is seen through a zero-copy view: keep it for later calls
            zero_copy = isinstance(frame, wp.array) or f.ptr == frame.data_ptr()
            self._frame_source, self._frame = (frame, f) if zero_copy else (None, f)
        self._launch.set_param_at_index(0, self._static.body_q_array(body_q))
        self._launch.launch()
        return self._static.returned


def fused_interaction_reward(
    body_q: ArrayLike,
    vertex_body: ArrayLike,
    vertex_offset: ArrayLike,
    ref_edge_index: ArrayLike,
    ref_features: ArrayLike,
    frame: ArrayLike,
    L_sim: ArrayLike,
    L_ref: ArrayLike,
    weights: RewardWeights = RewardWeights(),
    out: tuple[ArrayLike, ArrayLike] | None = None,
) -> tuple[ArrayLike, ArrayLike]:
    """Interaction reward of every world straight from Newton's state, in one launch.

    body_q wp.transform [total bodies] (or a float32 tensor [..., 7]); vertex_body [W, 2, V] int32
    (global body of each graph vertex of agent 0 / 1); vertex_offset [W, 2, V, 3] (in the body's
    frame); ref_edge_index [T, k, 2] int32 and ref_features [T, k, 6] of the reference EIG; frame [W]
    int32, each world's reference frame (clamped to [0, T-1]); L_sim, L_ref [W] -> (reward [W],
    terms [W, 4] columns d_l, d_ed, d_cp, d_far). Equals `embedded_graph_features_from_body_q` on the
    frame's edges followed by `interaction_reward`. In a loop, `FusedInteractionReward` (built once)
    saves the per-call conversions.
    """
    torch_out = any_torch(body_q, vertex_body, vertex_offset, ref_edge_index, ref_features, frame, L_sim, L_ref)
    st = _FusedStatic(vertex_body, vertex_offset, ref_edge_index, ref_features, L_sim, L_ref, weights, out, torch_out)
    wp.launch(
        fused_interaction_reward_kernel,
        dim=st.worlds,
        inputs=st.inputs(st.body_q_array(body_q), st.frame_array(frame)),
        outputs=[st.reward, st.terms],
        device=st.device,
    )
    return st.returned


def root_regularisers(
    body_q: ArrayLike,
    root_body: ArrayLike,
    target_height: ArrayLike,
    up_local: ArrayLike | None = None,
    out: ArrayLike | None = None,
) -> ArrayLike:
    """Root height error and tilt of both agents of every world.

    body_q wp.transform [total bodies] (or a float32 tensor [..., 7]); root_body [W, 2] int32 (global
    root body of agent 0 / 1); target_height [W, 2] metres; up_local [W, 2, 3]: each root body's up
    axis in its own frame (default +z) -> [W, 2, 2]: [..., 0] = root z - target height,
    [..., 1] = tilt = 1 - up_z of the root frame.
    """
    torch_out = any_torch(body_q, root_body, target_height, up_local)
    q = as_body_q(body_q)
    roots = as_warp(root_body, wp.int32, 2, "root_body")
    heights = as_warp(target_height, wp.float32, 2, "target_height")
    worlds = roots.shape[0]
    if tuple(roots.shape) != (worlds, 2) or tuple(heights.shape) != (worlds, 2):
        raise ValueError(f"root_body and target_height must be [W, 2], got {roots.shape} and {heights.shape}")
    if up_local is None:
        up = wp.empty((0, 2, 3), dtype=wp.float32, device=q.device)
    else:
        up = as_warp(up_local, wp.float32, 3, "up_local")
        if tuple(up.shape) != (worlds, 2, 3):
            raise ValueError(f"up_local must be [{worlds}, 2, 3], got {up.shape}")
    device = check_same_device({"body_q": q, "root_body": roots, "target_height": heights, "up_local": up})
    result = output_array(out, (worlds, 2, 2), device, "out")
    wp.launch(
        root_regularisers_kernel, dim=(worlds, 2), inputs=[q, roots, heights, up], outputs=[result], device=device
    )
    return returned(result, out, torch_out)


def torque_penalty(tau: ArrayLike, effort_limit: ArrayLike, out: ArrayLike | None = None) -> ArrayLike:
    """Mean squared normalised torque of every world.

    tau [W, D] (joint torques of the actuated dofs, both agents), effort_limit [D] -> [W] =
    mean over dofs with limit > 0 of (tau / limit)^2 (0 when no dof has a limit).
    """
    torch_out = any_torch(tau, effort_limit)
    t = as_warp(tau, wp.float32, 2, "tau")
    limit = as_warp(effort_limit, wp.float32, 1, "effort_limit")
    if limit.shape[0] != t.shape[1]:
        raise ValueError(f"effort_limit must be [{t.shape[1]}] like tau's dofs, got {limit.shape}")
    device = check_same_device({"tau": t, "effort_limit": limit})
    penalty = output_array(out, (t.shape[0],), device, "out")
    wp.launch(torque_penalty_kernel, dim=t.shape[0], inputs=[t, limit], outputs=[penalty], device=device)
    return returned(penalty, out, torch_out)
