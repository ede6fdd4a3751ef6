"""Edge selection by hard cross-attention, the graph encoder, and the interaction pose predictor.

Per character k and frame t the query is the encoded current pose of k; the keys are the 484
edges of the full interaction graph, each encoded on its own (an MLP of its 6-D feature and its
length plus a learned embedding of its index, so that edges with similar geometry stay
distinguishable); the values are the 6-D edge features (standardised per component with one affine
map for all edges, fitted on the clip's demonstration graph: ``InteractionPredictor.fit_graph_normaliser``;
keys and values both see them). The scores carry a learned scale and a learned per-head edge bias
(``EdgeSelector``). Each attention head picks exactly one edge, distinct from the edges of the heads
before it, with a hard Gumbel-softmax (one-hot forward, soft gradients backward: straight-through;
early in training a relaxed soft sample, see ``embed.set_selection_schedule``); head 0 is fixed to
the root edge, pelvis to pelvis. A learned head picks among 22 candidates per frame, one per
partner vertex j: the edge to j from the character's own vertex nearest to it (``nearest_edges``).
The picked features alone go through a graph encoder to a latent z (as the paper has it: the
graph encoder reads the embedded graph, the decoder the pose), and the pretrained MVAE decoder
turns (pose_t, z) into pose_t+1, clamped to the clip's pose range. The encoder not seeing the pose
makes z carry only what the edges say: without edges (E0) z is a constant and the decoder plays
the average transition.

Frame of the edge features: the graph is expressed for character k. Both characters' joints are
moved into k's heading frame (origin at k's pelvis ground point, +X along k's heading, Z up), and
k plays character 1 of the graph: for k = 0 the edge e = i*22 + j joins k's vertex i to the
partner's vertex j as in DESIGN.md; for k = 1 the roles are swapped (vertex i of character 2 to
vertex j of character 1). One model thus serves both characters.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from buddy_warp.embedding.mvae import mlp
from buddy_warp.embedding.pose import POSE_DIM, to_local
from buddy_warp.errors import BuddyError
from buddy_warp.skeleton import JOINT_INDEX, JOINT_NAMES, NUM_JOINTS
from kernels.interaction_graph import full_graph_features

NUM_EDGES = NUM_JOINTS * NUM_JOINTS
EDGE_DIM = 6
ROOT_EDGE = 0


def character_frame_graph(positions: torch.Tensor, root_xy: torch.Tensor, yaw: torch.Tensor) -> torch.Tensor:
    """Full graphs of both characters, each in its own frame.

    positions [B, 2, 22, 3] world joints, root_xy [B, 2, 2], yaw [B, 2] of each character ->
    [B, 2, 484, 6]: entry [:, k] is the graph with character k as character 1 (see the module doc).
    No gradient flows through it (the features come from a Warp kernel).
    """
    B = positions.shape[0]
    with torch.no_grad():
        own, partner = [], []
        for k in (0, 1):
            local = to_local(positions, root_xy[:, k][:, None], yaw[:, k][:, None])  # [B, 2, 22, 3]
            own.append(local[:, k])
            partner.append(local[:, 1 - k])
        pos_a = torch.stack(own, 1).reshape(2 * B, NUM_JOINTS, 3).float().contiguous()
        pos_b = torch.stack(partner, 1).reshape(2 * B, NUM_JOINTS, 3).float().contiguous()
        return full_graph_features(pos_a, pos_b).reshape(B, 2, NUM_EDGES, EDGE_DIM)


def nearest_edges(graph: torch.Tensor) -> torch.Tensor:
    """graph [N, 484, 6] raw features -> [N, 484] bool: for each partner vertex j, the edge from the
    character's own vertex nearest to it (edge i*22 + j, i the argmin of the edge length over i).

    The learned heads pick among these. Given the character's own pose, which the predictor reads
    anyway, the edges i -> j of every own vertex i carry the same information (the partner's vertex
    j), so the prediction loss cannot tell them apart and the own end is left to rounding; the
    shortest of them is the relation the interaction acts through (the held hand, the fist at the
    partner's head), and the one the imitation reward should keep.
    """
    length = graph[..., :3].norm(dim=-1).reshape(-1, NUM_JOINTS, NUM_JOINTS)  # [N, own i, partner j]
    own = length.argmin(1)  # [N, 22]
    partner = torch.arange(NUM_JOINTS, device=graph.device)
    allowed = torch.zeros(graph.shape[0], NUM_EDGES, dtype=torch.bool, device=graph.device)
    allowed.scatter_(1, own * NUM_JOINTS + partner, True)
    return allowed


def world_edge_index(selection: np.ndarray, character: int = 0) -> np.ndarray:
    """Edge numbers [..., k] of ``character``'s own graph -> edge_index [..., k, 2] as
    (vertex of character 1, vertex of character 2)."""
    own, partner = np.divmod(np.asarray(selection), NUM_JOINTS)
    pair = (own, partner) if character == 0 else (partner, own)
    return np.stack(pair, axis=-1).astype(np.int32)


@dataclass(frozen=True)
class GraphVariant:
    """Which edges feed the graph encoder.

    mode: "none" (no graph: E0), "learned" (``edges`` heads, head 0 the root edge: E1, E4, E8),
    "full" (all 484 edges: EF), "random" (root plus ``edges - 1`` random edges fixed for the clip: ER),
    "fixed" (the edge numbers ``fixed`` of the character's own graph at every frame, ``edges`` of
    them: what given edges are worth to the prediction).
    """

    name: str
    mode: str
    edges: int
    fixed: tuple[int, ...] = ()

    def __post_init__(self) -> None:
        if self.mode == "fixed" and len(self.fixed) != self.edges:
            raise ValueError(f"variant {self.name}: {len(self.fixed)} fixed edges, {self.edges} expected")

    @property
    def feature_count(self) -> int:
        return {"none": 0, "full": NUM_EDGES}.get(self.mode, self.edges)


ABLATION_VARIANTS: tuple[GraphVariant, ...] = (
    GraphVariant("E0", "none", 0),
    GraphVariant("E1", "learned", 1),
    GraphVariant("E4", "learned", 4),
    GraphVariant("E8", "learned", 8),
    GraphVariant("EF", "full", NUM_EDGES),
    GraphVariant("ER", "random", 4),
)


def forced_edge_variants(edges: list[str]) -> tuple[GraphVariant, ...]:
    """The forced-edge probe: the root edge alone, then the root edge plus each of ``edges``, every one
    given as ``own joint-partner joint`` (e.g. ``r_wrist-r_wrist``) and the same for both characters.
    What one edge is worth to the prediction, whichever edge a selector would pick."""
    root = JOINT_INDEX["pelvis"] * NUM_JOINTS + JOINT_INDEX["pelvis"]
    variants = [GraphVariant("pelvis-pelvis", "fixed", 1, (root,))]
    for text in edges:
        own, _, partner = text.strip().partition("-")
        unknown = [name for name in (own, partner) if name not in JOINT_INDEX]
        if unknown:
            raise BuddyError(f"edge {text!r}: {unknown[0]!r} is not a joint (own-partner, joints: {', '.join(JOINT_NAMES)})")
        edge = JOINT_INDEX[own] * NUM_JOINTS + JOINT_INDEX[partner]
        if edge == root or any(v.fixed[-1] == edge for v in variants[1:]):
            raise BuddyError(f"edge {text!r}: given twice (the root edge is always there)")
        variants.append(GraphVariant(f"pelvis-pelvis+{own}-{partner}", "fixed", 2, (root, edge)))
    return tuple(variants)


@dataclass
class Selection:
    """What the attention picked. index [N, heads] edge numbers; soft [N, heads, 484] the (Gumbel-)softmax
    of each head; hard [N, heads, 484] the one-hot picks with straight-through gradients (what the
    heads feed on, except in the relaxed phase of training, where they feed on the soft sample);
    edge_length [N, 484] the length (m) of every edge (set by ``InteractionPredictor``)."""

    index: torch.Tensor
    soft: torch.Tensor
    hard: torch.Tensor
    edge_length: torch.Tensor | None = None


class EdgeSelector(nn.Module):
    """Hard multi-head cross-attention over the 484 edges; head 0 is the root edge.

    Scores: ``exp(log_scale) * q_h . key_e / sqrt(key_dim) + prior[h, e]``. The query q_h is an MLP of
    the (normalised) pose; the key of edge e an MLP of its own standardised 6-D feature and its
    standardised length, plus a learned embedding of its index (each edge encoded on its own). The
    score scale ``log_scale`` and the per-head edge bias ``prior`` are learned: with the plain
    ``1/sqrt(key_dim)`` scale and Adam steps of about the learning rate per iteration, the scores stay
    close to each other over the whole training (a near uniform attention over 484 edges).

    Head h > 0 picks one edge among those not already taken by head 0..h-1 of the same sample
    (sequential sampling without replacement: k heads give k distinct edges). Training mode adds
    Gumbel noise (times ``noise_scale``) and divides by the temperature ``tau``; with ``hard`` the
    forward is the one-hot argmax and the backward the Gumbel-softmax's (straight-through); without
    it the forward is the relaxed Gumbel-softmax sample (the trainer starts relaxed, anneals ``tau``
    and ends hard, on noise-free argmax selections). Eval mode takes the argmax.
    """

    def __init__(self, heads: int, hidden: int, key_dim: int, tau: float = 1.0):
        super().__init__()
        if heads < 1:
            raise ValueError(f"an edge selector needs at least the root head, got {heads} heads")
        self.heads = heads
        self.key_dim = key_dim
        self.tau = tau
        self.noise_scale = 1.0
        self.hard = True
        learned = heads - 1
        self.query = mlp([POSE_DIM, hidden, max(learned, 1) * key_dim])
        self.key = mlp([EDGE_DIM + 1, key_dim, key_dim])
        self.edge_embedding = nn.Parameter(torch.randn(NUM_EDGES, key_dim) * 0.1)
        self.log_scale = nn.Parameter(torch.zeros(()))
        self.prior = nn.Parameter(torch.zeros(max(learned, 1), NUM_EDGES))

    def logits(self, pose: torch.Tensor, graph: torch.Tensor) -> torch.Tensor:
        """pose [N, 69] (normalised), graph [N, 484, 7] (standardised features and length) -> attention
        logits [N, heads - 1, 484] (the root edge not masked here).

        q . key(f_e) with key = W2 elu(W1 f_e + b1) + b2 + embedding_e, computed as (q W2) . elu(...) +
        q . (b2 + embedding_e): the same numbers without the [N, 484, key_dim]^2 product.
        """
        learned = self.heads - 1
        q = self.query(pose).reshape(pose.shape[0], -1, self.key_dim)[:, :learned]
        first, last = self.key[0], self.key[-1]
        hidden = nn.functional.elu(first(graph))  # [N, 484, key_dim]
        q_last = q @ last.weight  # [N, heads - 1, key_dim]
        dot = torch.einsum("nhd,ned->nhe", q_last, hidden) + (q @ (last.bias[:, None] + self.edge_embedding.T))
        return dot * (self.log_scale.exp() / math.sqrt(self.key_dim)) + self.prior[:learned]

    def forward(
        self, pose: torch.Tensor, graph: torch.Tensor, generator: torch.Generator | None = None,
        candidates: torch.Tensor | None = None,
    ) -> tuple[torch.Tensor, Selection]:
        """pose [N, 69], graph [N, 484, 7], candidates [N, 484] bool (the edges a learned head may
        pick; default all) -> (attention [N, heads, 484], Selection); see the class doc.
        ``generator`` draws the Gumbel noise of training mode."""
        N = pose.shape[0]
        root = torch.zeros(N, 1, NUM_EDGES, dtype=graph.dtype, device=graph.device)
        root[:, 0, ROOT_EDGE] = 1.0
        if self.heads == 1:
            return root, Selection(torch.zeros(N, 1, dtype=torch.long, device=graph.device), root, root)
        logits = self.logits(pose, graph)
        if self.training and self.noise_scale > 0.0:
            uniform = torch.rand(logits.shape, generator=generator, dtype=logits.dtype, device=logits.device)
            uniform = uniform.clamp(1e-9, 1.0 - 1e-9)
            logits = logits - self.noise_scale * torch.log(-torch.log(uniform))
        relaxed = self.training and not self.hard
        taken = root[:, 0] > 0
        if candidates is not None:
            taken = taken | ~candidates
        attention, onehots, softs = [root], [root], [root]
        indices = [torch.full((N,), ROOT_EDGE, dtype=torch.long, device=graph.device)]
        for h in range(self.heads - 1):
            soft = torch.softmax(logits[:, h].masked_fill(taken, float("-inf")) / self.tau, dim=-1)
            index = soft.argmax(-1)
            hard = torch.nn.functional.one_hot(index, NUM_EDGES).to(soft.dtype)
            # straight-through: exactly one-hot forward ((soft - soft) is exactly 0), soft gradients backward
            onehot = hard + (soft - soft.detach())
            attention.append((soft if relaxed else onehot)[:, None])
            onehots.append(onehot[:, None])
            softs.append(soft[:, None])
            indices.append(index)
            taken = taken | (hard > 0)
        return torch.cat(attention, 1), Selection(torch.stack(indices, 1), torch.cat(softs, 1), torch.cat(onehots, 1))


class InteractionPredictor(nn.Module):
    """pose_t and the character-frame full graph -> pose_t+1 of one character (shared by both).

    The graph encoder maps the selected edge features to the decoder's latent; the
    pretrained decoder is frozen. The predicted (normalised) pose is clamped to the range of the
    clip's poses widened by ``pose_margin`` times that range on either side (``fit_pose_range``;
    unbounded until fitted): a rollout whose inputs leave everything the model was trained on
    otherwise grows without bound, while the clamp keeps every pose a body could have.
    """

    def __init__(self, variant: GraphVariant, decoder: nn.Module, latent: int, hidden: int, key_dim: int,
                 seed: int = 0, tau: float = 1.0, pose_margin: float = 0.25):
        super().__init__()
        self.variant = variant
        self.pose_margin = pose_margin
        self.selector = EdgeSelector(variant.edges, hidden, key_dim, tau) if variant.mode == "learned" else None
        if variant.mode == "random":
            rng = np.random.default_rng(seed)
            picks = rng.choice(np.arange(1, NUM_EDGES), size=variant.edges - 1, replace=False)
            fixed = torch.as_tensor(np.concatenate([[ROOT_EDGE], picks]), dtype=torch.long)
        elif variant.mode == "fixed":
            fixed = torch.as_tensor(variant.fixed, dtype=torch.long)
        else:
            fixed = torch.zeros(0, dtype=torch.long)
        self.register_buffer("fixed_edges", fixed)
        # per-component scale of the edge features (relative position, midpoint) fitted on the clip's
        # demonstration graph (``fit_graph_normaliser``): keys and values see features of unit scale;
        # the keys also see the edge's length (standardised the same way)
        self.register_buffer("graph_mean", torch.zeros(EDGE_DIM))
        self.register_buffer("graph_std", torch.ones(EDGE_DIM))
        self.register_buffer("length_mean", torch.zeros(()))
        self.register_buffer("length_std", torch.ones(()))
        self.register_buffer("pose_low", torch.full((POSE_DIM,), -math.inf))
        self.register_buffer("pose_high", torch.full((POSE_DIM,), math.inf))
        self.graph_encoder = mlp([variant.feature_count * EDGE_DIM, hidden, hidden, latent])
        self.decoder = decoder
        for p in self.decoder.parameters():
            p.requires_grad_(False)

    def fit_graph_normaliser(self, graph: torch.Tensor) -> None:
        """graph [..., 484, 6] raw features: the mean and standard deviation of each of the 6 components
        over all edges and frames (one affine map for every edge, so edges stay comparable), and of
        the edge length."""
        flat = graph.reshape(-1, EDGE_DIM)
        self.graph_mean.copy_(flat.mean(0))
        self.graph_std.copy_(flat.std(0).clamp_min(1e-4))
        length = flat[:, :3].norm(dim=-1)
        self.length_mean.copy_(length.mean())
        self.length_std.copy_(length.std().clamp_min(1e-4))

    def fit_pose_range(self, poses: torch.Tensor) -> None:
        """poses [..., 69] normalised: the clamp range of the predictions (see the class doc)."""
        flat = poses.reshape(-1, POSE_DIM)
        low, high = flat.min(0).values, flat.max(0).values
        pad = self.pose_margin * (high - low).clamp_min(1e-3)
        self.pose_low.copy_(low - pad)
        self.pose_high.copy_(high + pad)

    def forward(
        self, pose: torch.Tensor, graph: torch.Tensor, generator: torch.Generator | None = None
    ) -> tuple[torch.Tensor, Selection | None]:
        """pose [N, 69] normalised, graph [N, 484, 6] raw -> (next pose [N, 69] normalised, selection);
        ``generator`` draws the selection's training noise."""
        selection = None
        mode = self.variant.mode
        raw = graph
        graph = (graph - self.graph_mean) / self.graph_std
        if mode == "none":
            features = graph.new_zeros(pose.shape[0], 0)
        elif mode == "full":
            features = graph.reshape(pose.shape[0], -1)
        elif mode in ("random", "fixed"):
            features = graph[:, self.fixed_edges].reshape(pose.shape[0], -1)
        else:
            length = (raw[..., :3].norm(dim=-1, keepdim=True) - self.length_mean) / self.length_std
            attention, selection = self.selector(pose, torch.cat([graph, length], -1), generator,
                                                 nearest_edges(raw))
            selection.edge_length = raw[..., :3].norm(dim=-1)
            features = torch.einsum("nhe,nef->nhf", attention, graph).reshape(pose.shape[0], -1)
        z = self.graph_encoder(features)
        pred = self.decoder(pose, z)
        return pred.clamp(self.pose_low, self.pose_high), selection
