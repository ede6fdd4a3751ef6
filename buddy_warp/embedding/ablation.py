"""The paper's ablation of the embedded graph: E0, E1, E4, E8, EF, ER on one clip.

Every variant is trained with the same budget (``EmbedConfig``: the same iterations, batch and
horizon) on the same clip with the same pretrained decoder, ``seeds`` times with different training
seeds, then rolled out autoregressively for ``frames`` frames from the same ``starts`` random start
frames: both characters predicted together, each step's graph built from the predicted world poses.
The score is the mean squared error of all 2 x 22 world joint positions (m^2) against the
demonstration, per rollout frame (the curve) and averaged over the frames, starts and seeds (the
number). One model's score varies with its training seed, so a single seed does not rank the
variants. Kept besides: the median over the rollouts (a few diverging rollouts can
dominate the mean), and the score split into its parts, ``local`` (each character's body pose in its
own root frame) and ``root`` (where the pelvis is): the world score is mostly root drift.

The variants (``selector.ABLATION_VARIANTS``): E0 feeds the graph encoder nothing (a constant
latent); E1 the root edge; E4 and E8 the root edge plus 3 or 7 learned edges; EF all 484 edges; ER
the root edge plus 3 edges drawn at random once and fixed for the whole clip (so ER and E4 read as
many edges). ``run_ablation`` can train the models in worker processes, with the same numbers.
"""

from __future__ import annotations

import multiprocessing
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, replace

import numpy as np
import torch

from buddy_warp.clip import InteractionClip
from buddy_warp.errors import BuddyError
from buddy_warp.embedding.embed import (
    ClipTensors,
    EmbedConfig,
    clip_tensors,
    demonstration_selection,
    predict_both,
    train_embedding,
)
from buddy_warp.embedding.mvae import MVAE
from buddy_warp.embedding.pose import integrate, to_local
from buddy_warp.embedding.reproducible import reproducible_torch
from buddy_warp.embedding.selector import ABLATION_VARIANTS, GraphVariant, InteractionPredictor
from buddy_warp.skeleton import JOINT_INDEX, NUM_JOINTS

#: Body regions of the selection heat map, each a list of SMPL joints: the paper's root (core,
#: spine), upper (chest, neck, head), lower (legs) and arms.
BODY_REGIONS: dict[str, tuple[str, ...]] = {
    "root": ("pelvis", "spine1", "spine2"),
    "upper": ("spine3", "neck", "head", "l_collar", "r_collar"),
    "lower": ("l_hip", "r_hip", "l_knee", "r_knee", "l_ankle", "r_ankle", "l_foot", "r_foot"),
    "arms": ("l_shoulder", "r_shoulder", "l_elbow", "r_elbow", "l_wrist", "r_wrist"),
}
_REGION_OF_JOINT = np.empty(NUM_JOINTS, dtype=np.int64)
for _r, _names in enumerate(BODY_REGIONS.values()):
    for _n in _names:
        _REGION_OF_JOINT[JOINT_INDEX[_n]] = _r


@dataclass
class AblationConfig:
    starts: int = 500
    frames: int = 120
    seed: int = 0
    #: training seeds per variant (EmbedConfig.seed + 0, 1, ...): one model's rollout MSE varies
    #: from seed to seed, by more than most gaps between the variants
    seeds: int = 3
    chunk: int = 250


@torch.no_grad()
def rollout_errors(
    predictor: InteractionPredictor, mvae: MVAE, data: ClipTensors, starts: np.ndarray, frames: int, chunk: int = 250
) -> dict[str, np.ndarray]:
    """Autoregressive rollouts of both characters from ``starts`` [S]; per rollout and frame [S, frames]:

    - ``world``: squared error of the 2 x 22 x 3 world joint coordinates, averaged (m^2): the score;
    - ``local``: the same for each character's joints in its own root frame (its pelvis ground
      point and heading; predicted pose in the predicted frame, demonstration in the demonstration's),
      i.e. the body pose without where the character is;
    - ``root``: squared distance of the pelvis ground points (m^2), averaged over the two characters.
    """
    predictor.eval()
    out = {key: np.zeros((len(starts), frames)) for key in ("world", "local", "root")}
    for lo in range(0, len(starts), chunk):
        s = torch.as_tensor(starts[lo : lo + chunk], device=data.positions.device)
        rows = slice(lo, lo + len(s))
        pose, positions, root_xy, yaw = data.poses[s], data.positions[s], data.root_xy[s], data.yaw[s]
        for f in range(frames):
            pose, _ = predict_both(predictor, pose, positions, root_xy, yaw)
            positions, root_xy, yaw = integrate(mvae.denormalise(pose), root_xy, yaw)
            t = s + f + 1
            out["world"][rows, f] = ((positions - data.positions[t]) ** 2).mean(dim=(1, 2, 3)).cpu().numpy()
            local = to_local(positions, root_xy, yaw) - to_local(data.positions[t], data.root_xy[t], data.yaw[t])
            out["local"][rows, f] = (local**2).mean(dim=(1, 2, 3)).cpu().numpy()
            out["root"][rows, f] = ((root_xy - data.root_xy[t]) ** 2).sum(-1).mean(-1).cpu().numpy()
    return out


def rollout_error(
    predictor: InteractionPredictor, mvae: MVAE, data: ClipTensors, starts: np.ndarray, frames: int, chunk: int = 250
) -> np.ndarray:
    """Squared error of autoregressive rollouts of both characters from ``starts`` [S], each averaged
    over the 2 x 22 x 3 world joint coordinates: [S, frames] (``rollout_errors``'s ``world``)."""
    return rollout_errors(predictor, mvae, data, starts, frames, chunk)["world"]


def region_counts(selection: np.ndarray) -> np.ndarray:
    """How many times the learned heads (not head 0) pick an edge between two body regions.

    selection [T, 2, heads] edge numbers of each character's own graph -> [4, 4] counts
    (rows: the selecting character's region, columns: the partner's).
    """
    learned = selection[..., 1:].reshape(-1)
    counts = np.zeros((len(BODY_REGIONS), len(BODY_REGIONS)))
    if learned.size:
        own, partner = np.divmod(learned, NUM_JOINTS)
        np.add.at(counts, (_REGION_OF_JOINT[own], _REGION_OF_JOINT[partner]), 1.0)
    return counts


def edge_region_counts(edge_index: np.ndarray) -> np.ndarray:
    """How many times a graph holds an edge between two body regions, every edge counted (the root
    edge too): edge_index [T, k, 2] (vertex of character 1, vertex of character 2) -> [4, 4] counts
    (rows: character 1's region, columns: character 2's)."""
    ei = np.asarray(edge_index).reshape(-1, 2)
    counts = np.zeros((len(BODY_REGIONS), len(BODY_REGIONS)))
    np.add.at(counts, (_REGION_OF_JOINT[ei[:, 0]], _REGION_OF_JOINT[ei[:, 1]]), 1.0)
    return counts


def region_frequency(selection: np.ndarray) -> np.ndarray:
    """``region_counts`` as frequencies summing to 1 (all zeros without learned heads)."""
    counts = region_counts(selection)
    total = counts.sum()
    return counts / total if total > 0 else counts


def _score(
    clip: InteractionClip, variant: GraphVariant, mvae: MVAE, embed_config: EmbedConfig, starts: np.ndarray,
    config: AblationConfig, device: str, progress: bool,
) -> dict:
    """Train one model of ``variant`` and roll it out from ``starts``: world errors [S, frames], the
    mean local and root errors, the region counts of its selection, the seconds of each part."""
    t0 = time.perf_counter()
    predictor, _ = train_embedding(clip, variant, mvae, embed_config, device, progress)
    t1 = time.perf_counter()
    data = clip_tensors(clip, mvae, device)
    with reproducible_torch(embed_config.seed):
        errors = rollout_errors(predictor, mvae, data, starts, config.frames, config.chunk)
        counts = (region_counts(demonstration_selection(predictor, data))
                  if variant.mode == "learned" and variant.edges > 1 else np.zeros((len(BODY_REGIONS),) * 2))
    return {"world": errors["world"], "local": float(errors["local"].mean()), "root": float(errors["root"].mean()),
            "counts": counts, "train_s": t1 - t0, "rollout_s": time.perf_counter() - t1}


def run_ablation(
    clip: InteractionClip,
    mvae: MVAE,
    embed_config: EmbedConfig,
    config: AblationConfig,
    variants: tuple[GraphVariant, ...] = ABLATION_VARIANTS,
    device: str = "cpu",
    progress: bool = True,
    workers: int = 1,
) -> dict:
    """Train and score each variant, ``config.seeds`` times (training seeds embed_config.seed + i),
    each model in one of ``workers`` processes (1: in this one).

    Returns ``{name: mse, ...}`` (world joint MSE, mean over the seeds, starts and frames) and
    ``"per_seed": {name: [mse of each seed]}``, ``"std": {name: std over the seeds}``, ``"curves":
    {name: [frames]}`` (mean over seeds and starts), ``"median": {name: median over the seeds' starts
    of each rollout's mean}``, ``"local"`` and ``"root"`` ({name: mean}, see ``rollout_errors``),
    ``"train_s"``, ``"rollout_s"`` (summed over the seeds), ``"regions": {name: [4][4]}`` (selection
    frequencies on the demonstration, pooled over the seeds), ``"region_names"``, ``"starts"``
    (the start frames) and ``"seeds"``.
    """
    data = clip_tensors(clip, mvae, device)
    if data.num_frames < config.frames + 2:
        raise BuddyError(f"{clip.source}: {data.num_frames} frames, need at least {config.frames + 2} for the rollouts")
    if config.seeds < 1:
        raise BuddyError(f"the ablation needs at least one training seed, got {config.seeds}")
    if workers < 1:
        raise BuddyError(f"--workers must be at least 1, got {workers}")
    reserved = {"per_seed", "std", "curves", "median", "local", "root", "train_s", "rollout_s", "regions",
                "region_names", "starts", "seeds"}
    if reserved & {v.name for v in variants}:
        raise BuddyError(f"variant names {sorted(reserved & {v.name for v in variants})} are keys of the result")
    starts = np.random.default_rng(config.seed).integers(0, data.num_frames - config.frames - 1, size=config.starts)
    seeds = [embed_config.seed + i for i in range(config.seeds)]
    jobs = [(clip, variant, mvae, replace(embed_config, seed=seed), starts, config, device, progress)
            for variant in variants for seed in seeds]
    if workers == 1:
        scored = [_score(*job) for job in jobs]
    else:
        # each model trains on one thread in its own process (reproducible_torch): the same numbers
        with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn")) as pool:
            scored = list(pool.map(_score, *zip(*jobs)))
    result: dict = {key: {} for key in ("per_seed", "std", "curves", "median", "local", "root", "train_s",
                                        "rollout_s", "regions")}
    for v, variant in enumerate(variants):
        runs = scored[v * len(seeds) : (v + 1) * len(seeds)]
        world = [r["world"] for r in runs]
        counts = sum(r["counts"] for r in runs)
        per_seed = [float(w.mean()) for w in world]
        result[variant.name] = float(np.mean(per_seed))
        result["per_seed"][variant.name] = per_seed
        result["std"][variant.name] = float(np.std(per_seed))
        result["curves"][variant.name] = np.mean([w.mean(0) for w in world], 0).tolist()
        result["median"][variant.name] = float(np.median(np.concatenate([w.mean(1) for w in world])))
        result["local"][variant.name] = float(np.mean([r["local"] for r in runs]))
        result["root"][variant.name] = float(np.mean([r["root"] for r in runs]))
        result["train_s"][variant.name] = round(sum(r["train_s"] for r in runs), 2)
        result["rollout_s"][variant.name] = round(sum(r["rollout_s"] for r in runs), 2)
        if counts.sum() > 0:
            result["regions"][variant.name] = (counts / counts.sum()).tolist()
    result["region_names"] = list(BODY_REGIONS)
    result["starts"] = starts.tolist()
    result["seeds"] = seeds
    return result
