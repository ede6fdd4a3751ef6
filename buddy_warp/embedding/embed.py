"""Training the interaction embedding on one clip, and building its Embedded Interaction Graph.

The predictor (``selector.InteractionPredictor``) is trained on short rollouts of both characters
at once from random frames of the clip: each step builds both characters' graphs from the current
(ground-truth or predicted) world poses, predicts each character's next pose with the same model,
and places the predictions in the world by integrating their root deltas. Scheduled sampling as
in the MVAE (teacher forcing, a ramp, then autoregressive), per sample: a teacher-forced sample
goes on from the demonstration's full state (pose and root), a sampled one from its prediction.

The loss per step is the MSE of the normalised next poses, plus ``world_weight`` times the MSE of
the predicted world joint positions (m^2; the root state carries its gradient along the horizon, so
root drift is trained against: the rollout score is dominated by it, while the root deltas are 3 of
the 69 pose numbers), plus ``consistency`` (lambda) times the graph consistency
(``graph_consistency``: the expected variance over the batch's frames of each head's one-hot pick,
1 - sum_e pbar_e^2), minus ``contact`` times the contact prior (``contact_prior``: the expected
closeness exp(-length / ``contact_scale``) of the learned heads' picks). The prediction loss alone
does not pick the contact: two joined hands move together, so the partner's hand is where one's
own hand already says it is, and the edge between them adds nothing to a one-step prediction that
the other edges do not; the contact prior breaks that tie toward the edges in contact, which are
the interaction the imitation reward must keep, and is near 0 for every edge longer than a hand,
so the prediction loss alone ranks those. lambda is small because the reconstruction term is a
mean over the 69 pose numbers, not the paper's sum: too large a lambda keeps every head on one
edge for the whole clip, none lets the picks change from frame to frame.

The selection's schedule (``set_selection_schedule``): the Gumbel-softmax temperature falls
exponentially from ``tau`` to ``tau_end``; before ``hard_from`` of the iterations the heads feed
the graph encoder the relaxed (soft) Gumbel-softmax sample, so every edge of non-zero weight gets
the exact gradient of the relaxed loss, after it the one-hot pick with straight-through gradients;
the Gumbel noise is ``noise`` times a factor annealed linearly from 1 to 0 over the first
``noise_end`` of the iterations, so the last ones train on the argmax selections that the EIG and
the rollouts use. The selector's parameters learn at ``selector_lr`` (the others at ``lr``): its
scores must move by several units to separate 484 edges, and Adam moves a parameter by about its
learning rate per step. The edge features are standardised per component on the clip's
demonstration graph. The graph features carry no gradient (they come from a Warp kernel);
gradients reach the selection through the attention weights.

The EIG's edges at frame t are character 1's selection on the demonstration (eval mode: argmax,
no noise), written as (vertex of character 1, vertex of character 2); edge 0 is the root edge.
Training runs under ``reproducible_torch``: the same seed, MVAE and versions give the same graph
on any thread count, on one processor; on another (another vector width of torch's CPU kernels)
the training takes another path, and a rebuild may pick other edges than the shipped graph.
"""

from __future__ import annotations

import random
from dataclasses import dataclass

import numpy as np
import torch
from tqdm import tqdm

from buddy_warp.clip import InteractionClip
from buddy_warp.eig import EmbeddedGraph
from buddy_warp.errors import BuddyError
from buddy_warp.embedding.mvae import MVAE, library_mvae, sampling_probability
from buddy_warp.embedding.pose import encode_sequence, integrate
from buddy_warp.embedding.reproducible import reproducible_torch, seeded_generator
from buddy_warp.embedding.selector import (
    GraphVariant,
    InteractionPredictor,
    Selection,
    character_frame_graph,
    world_edge_index,
)


@dataclass
class EmbedConfig:
    iterations: int = 600
    batch: int = 64
    horizon: int = 4
    hidden: int = 128
    key_dim: int = 32
    lr: float = 1e-3
    selector_lr: float = 1e-2
    tau: float = 1.0
    tau_end: float = 0.1
    hard_from: float = 0.5
    normalise_graph: bool = True
    consistency: float = 0.001
    contact: float = 0.02
    contact_scale: float = 0.1
    world_weight: float = 100.0
    teacher_fraction: float = 0.2
    ramp_fraction: float = 0.3
    noise: float = 1.0
    noise_end: float = 0.8
    seed: int = 0

    @classmethod
    def quick(cls) -> "EmbedConfig":
        """Small models and a short training; without the world-position term, which made the small
        models' rollouts diverge more often."""
        return cls(iterations=300, hidden=64, key_dim=16, world_weight=0.0)

    # The scheduled-sampling schedule reads these names (shared with MVAEConfig).
    @property
    def steps(self) -> int:
        return self.iterations


@dataclass
class ClipTensors:
    """A clip ready for rollouts: positions [T, 2, 22, 3], poses [T, 2, 69] (normalised),
    root_xy [T, 2, 2], yaw [T, 2]."""

    positions: torch.Tensor
    poses: torch.Tensor
    root_xy: torch.Tensor
    yaw: torch.Tensor

    @property
    def num_frames(self) -> int:
        return int(self.positions.shape[0])


def clip_tensors(clip: InteractionClip, mvae: MVAE, device: str = "cpu") -> ClipTensors:
    encoded = [encode_sequence(clip.positions[:, person]) for person in (0, 1)]
    poses = torch.stack([e[0] for e in encoded], 1).to(device)
    return ClipTensors(
        positions=torch.as_tensor(clip.positions, dtype=torch.float32, device=device),
        poses=mvae.normalise(poses),
        root_xy=torch.stack([e[1] for e in encoded], 1).to(device),
        yaw=torch.stack([e[2] for e in encoded], 1).to(device),
    )


def predict_both(
    predictor: InteractionPredictor, pose: torch.Tensor, positions: torch.Tensor, root_xy: torch.Tensor,
    yaw: torch.Tensor, generator: torch.Generator | None = None,
) -> tuple[torch.Tensor, Selection | None]:
    """One step for both characters. pose [B, 2, 69] normalised, positions [B, 2, 22, 3], root_xy
    [B, 2, 2], yaw [B, 2] -> (next poses [B, 2, 69] normalised, selection over the 2B characters,
    character-major within each frame). ``generator`` draws the selection's training noise."""
    B = pose.shape[0]
    graph = character_frame_graph(positions, root_xy, yaw)
    pred, selection = predictor(pose.reshape(2 * B, -1), graph.reshape(2 * B, *graph.shape[2:]), generator)
    return pred.reshape(B, 2, -1), selection


def graph_consistency(selection: Selection, batch: int) -> torch.Tensor:
    """The variance over the batch's frames of each learned head's one-hot pick, in expectation over
    the Gumbel-softmax: a head that picks edge e with probability p_e(t) at frame t has the pick
    variance sum_e Var_t = 1 - sum_e pbar_e^2, pbar the mean of p over the frames; averaged over the
    heads and the two characters. It is 0 when a head always picks the same edge and largest (1 -
    1/484) for a flat attention. (The variance of the softmax vectors themselves, or of the
    straight-through one-hots, is smallest for a flat attention, so its gradient drives every score
    to the same value.)"""
    soft = selection.soft[:, 1:].reshape(batch, 2, -1, selection.soft.shape[-1])
    return (1.0 - (soft.mean(0) ** 2).sum(-1)).mean()


def contact_prior(selection: Selection, scale: float) -> torch.Tensor:
    """The expected closeness exp(-length / scale) of the learned heads' picks under their
    (Gumbel-)softmax, averaged over heads and samples: near 1 for an edge between touching joints,
    near 0 for any edge a hand's length or more long, so it tells apart edges in contact and
    leaves the others to the prediction loss."""
    closeness = torch.exp(-selection.edge_length / scale)  # [N, 484]
    return (selection.soft[:, 1:] * closeness[:, None]).sum(-1).mean()


def set_selection_schedule(selector, it: int, config: EmbedConfig) -> None:
    """The selection's schedule at iteration ``it``: temperature annealed exponentially from ``tau``
    to ``tau_end``, relaxed (soft Gumbel-softmax) forward before ``hard_from`` of the iterations and
    straight-through one-hot after, Gumbel noise annealed linearly to 0 at ``noise_end``."""
    progress = it / max(config.iterations - 1, 1)
    selector.tau = config.tau * (config.tau_end / config.tau) ** progress
    selector.hard = progress >= config.hard_from
    selector.noise_scale = config.noise * max(0.0, 1.0 - it / max(config.noise_end * config.iterations, 1.0))


def train_embedding(
    clip: InteractionClip, variant: GraphVariant, mvae: MVAE, config: EmbedConfig, device: str = "cpu",
    progress: bool = True,
) -> tuple[InteractionPredictor, list[dict]]:
    """Fit the edge selection and graph encoder of ``variant`` on ``clip``; the MVAE decoder stays fixed.
    Reproducible: runs under ``reproducible_torch(config.seed)``."""
    with reproducible_torch(config.seed):
        return _train_embedding(clip, variant, mvae, config, device, progress)


def _train_embedding(
    clip: InteractionClip, variant: GraphVariant, mvae: MVAE, config: EmbedConfig, device: str, progress: bool
) -> tuple[InteractionPredictor, list[dict]]:
    data = clip_tensors(clip, mvae, device)
    if data.num_frames < config.horizon + 2:
        raise BuddyError(f"{clip.source}: {data.num_frames} frames, need at least {config.horizon + 2} to train")
    rng = random.Random(config.seed)
    sampler = seeded_generator(config.seed, device)
    predictor = InteractionPredictor(
        variant, mvae.decoder, mvae.config.latent, config.hidden, config.key_dim, seed=config.seed, tau=config.tau
    ).to(device)
    if config.normalise_graph:
        predictor.fit_graph_normaliser(character_frame_graph(data.positions, data.root_xy, data.yaw))
    predictor.fit_pose_range(data.poses)
    params = [p for p in predictor.parameters() if p.requires_grad]
    chosen = {id(p) for p in predictor.selector.parameters()} if predictor.selector is not None else set()
    optimiser = torch.optim.Adam([
        {"params": [p for p in params if id(p) not in chosen], "lr": config.lr},
        {"params": [p for p in params if id(p) in chosen], "lr": config.selector_lr},
    ])
    history: list[dict] = []
    predictor.train()
    bar = tqdm(range(config.iterations), desc=variant.name, disable=not progress, dynamic_ncols=True)
    for it in bar:
        starts = torch.tensor([rng.randrange(data.num_frames - config.horizon - 1) for _ in range(config.batch)],
                              device=device)
        pose, positions = data.poses[starts], data.positions[starts]
        root_xy, yaw = data.root_xy[starts], data.yaw[starts]
        p_sample = sampling_probability(it, config)
        if predictor.selector is not None:
            set_selection_schedule(predictor.selector, it, config)
        recon = pose.new_zeros(())
        world = pose.new_zeros(())
        variance = pose.new_zeros(())
        closeness = pose.new_zeros(())
        for s in range(config.horizon):
            frame = starts + s + 1
            target = data.poses[frame]
            pred, selection = predict_both(predictor, pose, positions, root_xy, yaw, sampler)
            recon = recon + ((pred - target) ** 2).mean()
            # the prediction placed in the world from the current (possibly predicted) root state;
            # the root state keeps its gradient, so drift over the horizon is trained against
            pred_positions, pred_root, pred_yaw = integrate(mvae.denormalise(pred), root_xy, yaw)
            world = world + ((pred_positions - data.positions[frame]) ** 2).mean()
            if selection is not None and selection.hard.shape[1] > 1:
                variance = variance + graph_consistency(selection, config.batch)
                closeness = closeness + contact_prior(selection, config.contact_scale)
            # scheduled sampling per sample: go on from the prediction, or from the demonstration's state
            use_pred = torch.rand(config.batch, 1, generator=sampler, device=device) < p_sample
            pose = torch.where(use_pred[..., None], pred, target)
            root_xy = torch.where(use_pred[..., None], pred_root, data.root_xy[frame])
            yaw = torch.where(use_pred, pred_yaw, data.yaw[frame])
            positions = torch.where(use_pred[..., None, None], pred_positions.detach(), data.positions[frame])
        loss = (recon + config.world_weight * world + config.consistency * variance
                - config.contact * closeness) / config.horizon
        optimiser.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(params, 10.0)
        optimiser.step()
        history.append({"iteration": it + 1, "recon": recon.item() / config.horizon,
                        "world": world.item() / config.horizon,
                        "variance": variance.item() / config.horizon,
                        "closeness": closeness.item() / config.horizon})
        bar.set_postfix(recon=f"{history[-1]['recon']:.4f}")
    return predictor.eval(), history


@torch.no_grad()
def demonstration_selection(predictor: InteractionPredictor, data: ClipTensors, chunk: int = 256) -> np.ndarray:
    """Each character's selected edge numbers (its own graph) on the demonstration: [T, 2, heads]."""
    predictor.eval()
    out = []
    for lo in range(0, data.num_frames, chunk):
        sl = slice(lo, lo + chunk)
        _, selection = predict_both(predictor, data.poses[sl], data.positions[sl], data.root_xy[sl], data.yaw[sl])
        out.append(selection.index.reshape(-1, 2, selection.index.shape[-1]).cpu().numpy())
    return np.concatenate(out)


def build_eig(
    clip: InteractionClip,
    edges: int = 4,
    config: EmbedConfig | None = None,
    mvae: MVAE | None = None,
    device: str = "cpu",
    progress: bool = True,
) -> EmbeddedGraph:
    """Learn the embedded interaction graph of ``clip`` with ``edges`` edges (edge 0 the root edge).

    ``config`` is the embedding's training (default ``EmbedConfig()``); ``mvae`` the decoder
    (default the shipped library MVAE, ``mvae.library_mvae()``). Edges per frame are character 1's
    selection. Always builds; ``buddy_warp.embedding.graph_for_clip`` looks the graph up first.
    """
    if edges < 1:
        raise BuddyError(f"--edges must be at least 1 (edge 0 is the root edge), got {edges}")
    config = EmbedConfig() if config is None else config
    if mvae is None:
        mvae = library_mvae(device=device, progress=progress)
    predictor, _ = train_embedding(clip, GraphVariant(f"E{edges}", "learned", edges), mvae, config, device, progress)
    with reproducible_torch(config.seed):
        selection = demonstration_selection(predictor, clip_tensors(clip, mvae, device))
    return EmbeddedGraph.from_edges(clip, world_edge_index(selection[:, 0], character=0))
