"""The paper's ablation of the embedded graph: E0, E1, E4, E8, EF, ER on one clip.

Every variant is trained with the same budget (``EmbedConfig``) on the same clip with the same
pretrained decoder, then rolled out autoregressively for ``frames`` frames from ``starts`` random
start frames: both characters predicted together, each step's graph built from the predicted
world poses. The score is the mean squared error of all 2 x 22 world joint positions (m^2) against
the demonstration, per rollout frame (the curve) and averaged over the frames and starts (the
number; the median over the starts is kept too, since a few diverging rollouts can dominate the mean).

The variants (``selector.ABLATION_VARIANTS``): E0 feeds the graph encoder the pose alone; E1 the
root edge; E4 and E8 the root edge plus 3 or 7 learned edges; EF all 484 edges; ER the root edge
plus 3 edges drawn at random once and fixed for the whole clip (so ER and E4 read as many edges).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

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
from buddy_warp.embedding.pose import integrate
from buddy_warp.embedding.selector import ABLATION_VARIANTS, GraphVariant, InteractionPredictor
from buddy_warp.skeleton import JOINT_INDEX, NUM_JOINTS

#: Body regions of the selection heat map, each a list of SMPL joints.
BODY_REGIONS: dict[str, tuple[str, ...]] = {
    "root": ("pelvis",),
    "upper": ("spine1", "spine2", "spine3", "neck", "head", "l_collar", "r_collar"),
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
    chunk: int = 250


@torch.no_grad()
def rollout_error(
    predictor: InteractionPredictor, mvae: MVAE, data: ClipTensors, starts: np.ndarray, frames: int, chunk: int = 250
) -> np.ndarray:
    """Squared error of autoregressive rollouts of both characters from ``starts`` [S], each averaged
    over the 2 x 22 x 3 world joint coordinates: [S, frames]."""
    predictor.eval()
    errors = np.zeros((len(starts), frames))
    for lo in range(0, len(starts), chunk):
        s = torch.as_tensor(starts[lo : lo + chunk], device=data.positions.device)
        pose, positions, root_xy, yaw = data.poses[s], data.positions[s], data.root_xy[s], data.yaw[s]
        for f in range(frames):
            pose, _ = predict_both(predictor, pose, positions, root_xy, yaw)
            positions, root_xy, yaw = integrate(mvae.denormalise(pose), root_xy, yaw)
            squared = (positions - data.positions[s + f + 1]) ** 2
            errors[lo : lo + len(s), f] = squared.mean(dim=(1, 2, 3)).cpu().numpy()
    return errors


def region_frequency(selection: np.ndarray) -> np.ndarray:
    """How often the learned heads (not head 0) pick an edge between two body regions.

    selection [T, 2, heads] edge numbers of each character's own graph -> [4, 4] frequencies
    (rows: the selecting character's region, columns: the partner's), summing to 1.
    """
    learned = selection[..., 1:].reshape(-1)
    counts = np.zeros((len(BODY_REGIONS), len(BODY_REGIONS)))
    if learned.size:
        own, partner = np.divmod(learned, NUM_JOINTS)
        np.add.at(counts, (_REGION_OF_JOINT[own], _REGION_OF_JOINT[partner]), 1.0)
        counts /= counts.sum()
    return counts


def run_ablation(
    clip: InteractionClip,
    mvae: MVAE,
    embed_config: EmbedConfig,
    config: AblationConfig,
    variants: tuple[GraphVariant, ...] = ABLATION_VARIANTS,
    device: str = "cpu",
    progress: bool = True,
) -> dict:
    """Train and score each variant. Returns ``{name: mse, ..., "curves": {name: [frames]} (mean over
    the starts), "median": {name: median over the starts of each rollout's mean}, "train_s": {...},
    "rollout_s": {...}, "regions": {name: [4][4]}, "region_names": [...]}``."""
    data = clip_tensors(clip, mvae, device)
    if data.num_frames < config.frames + 2:
        raise BuddyError(f"{clip.source}: {data.num_frames} frames, need at least {config.frames + 2} for the rollouts")
    starts = np.random.default_rng(config.seed).integers(0, data.num_frames - config.frames - 1, size=config.starts)
    result: dict = {"curves": {}, "median": {}, "train_s": {}, "rollout_s": {}, "regions": {}}
    for variant in variants:
        t0 = time.perf_counter()
        predictor, _ = train_embedding(clip, variant, mvae, embed_config, device, progress)
        t1 = time.perf_counter()
        errors = rollout_error(predictor, mvae, data, starts, config.frames, config.chunk)
        result["train_s"][variant.name] = round(t1 - t0, 2)
        result["rollout_s"][variant.name] = round(time.perf_counter() - t1, 2)
        result[variant.name] = float(errors.mean())
        result["curves"][variant.name] = errors.mean(0).tolist()
        result["median"][variant.name] = float(np.median(errors.mean(1)))
        if variant.mode == "learned" and variant.edges > 1:
            result["regions"][variant.name] = region_frequency(demonstration_selection(predictor, data)).tolist()
    result["region_names"] = list(BODY_REGIONS)
    return result
