"""Motion VAE: a single-person pose-transition model (after Ling et al. 2020).

The encoder q(z | pose_t, pose_t+1) and the mixture-of-experts decoder p(pose_t+1 | pose_t, z) work on
normalised poses of ``buddy_warp.embedding.pose`` (69-D). The decoder's experts are blended per
sample by a gating network on (z, pose_t); since every expert layer is linear before its
activation, blending the experts' outputs equals blending their weights (Ling et al.'s form), and
costs [batch, experts, width] instead of [batch, in, out].

Training minimises reconstruction (sum of squares over the 69 normalised dimensions) plus
``beta`` (0.3) times the KL divergence to N(0, I), over rollouts of ``rollout`` frames with
scheduled sampling: teacher forcing for the first ``teacher_fraction`` of the steps, then a linear
ramp of the probability of feeding the model's own prediction back as the next input, then fully
autoregressive rollouts. Only the decoder is used after training (by the embedding module).

The library MVAE (``library_mvae``) is trained on clips its caller hands in (the library knows no
scene package); it is keyed by its configuration and a digest of those clips and looked up shipped
with the package, then in the user cache, else trained (see ``buddy_warp.embedding.store``).
Training runs under ``reproducible_torch``: the same seed and versions give the same weights on any
thread count.
"""

from __future__ import annotations

import hashlib
import json
import os
import random
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch
from torch import nn
from tqdm import tqdm

from buddy_warp.atomic import atomic_path
from buddy_warp.clip import InteractionClip
from buddy_warp.errors import BuddyError
from buddy_warp.embedding.pose import POSE_DIM, encode_sequence
from buddy_warp.embedding.reproducible import reproducible_torch, seeded_generator
from buddy_warp.embedding import store


@dataclass
class MVAEConfig:
    latent: int = 32
    hidden: int = 256
    experts: int = 4
    gate_hidden: int = 64
    beta: float = 0.3
    steps: int = 1000
    batch: int = 128
    rollout: int = 6
    lr: float = 1e-3
    teacher_fraction: float = 0.2
    ramp_fraction: float = 0.3
    checkpoint_every: int = 250
    seed: int = 0

    @classmethod
    def quick(cls) -> "MVAEConfig":
        """A small model with a short training."""
        return cls(hidden=128, experts=4, steps=600, batch=64, rollout=4)


def mlp(sizes: list[int]) -> nn.Sequential:
    """Linear layers of ``sizes`` with ELU between them (none after the last)."""
    layers: list[nn.Module] = []
    for i in range(len(sizes) - 1):
        layers.append(nn.Linear(sizes[i], sizes[i + 1]))
        if i < len(sizes) - 2:
            layers.append(nn.ELU())
    return nn.Sequential(*layers)


class MixtureOfExpertsDecoder(nn.Module):
    """p(pose_t+1 | pose_t, z): ``experts`` MLPs with z fed to every layer, blended by a gate."""

    def __init__(self, pose_dim: int, latent: int, hidden: int, experts: int, gate_hidden: int):
        super().__init__()
        self.gate = mlp([latent + pose_dim, gate_hidden, gate_hidden, experts])
        sizes = [(latent + pose_dim, hidden), (latent + hidden, hidden), (latent + hidden, pose_dim)]
        self.weights = nn.ParameterList()
        self.biases = nn.ParameterList()
        for fan_in, fan_out in sizes:
            bound = 1.0 / fan_in**0.5
            self.weights.append(nn.Parameter(torch.empty(experts, fan_in, fan_out).uniform_(-bound, bound)))
            self.biases.append(nn.Parameter(torch.zeros(experts, fan_out)))

    def forward(self, pose: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        """pose [B, 69] (normalised), z [B, latent] -> next pose [B, 69] (normalised)."""
        coef = torch.softmax(self.gate(torch.cat([z, pose], dim=-1)), dim=-1)  # [B, E]
        h = pose
        for layer, (w, b) in enumerate(zip(self.weights, self.biases)):
            x = torch.cat([z, h], dim=-1)
            per_expert = torch.einsum("bi,eio->beo", x, w) + b  # [B, E, out]
            h = torch.einsum("be,beo->bo", coef, per_expert)
            if layer < len(self.weights) - 1:
                h = nn.functional.elu(h)
        return h


class MVAE(nn.Module):
    """Encoder, decoder and the pose normaliser (mean/std buffers fitted on the training data)."""

    def __init__(self, config: MVAEConfig):
        super().__init__()
        self.config = config
        self.encoder = mlp([2 * POSE_DIM, config.hidden, config.hidden, 2 * config.latent])
        self.decoder = MixtureOfExpertsDecoder(
            POSE_DIM, config.latent, config.hidden, config.experts, config.gate_hidden
        )
        self.register_buffer("pose_mean", torch.zeros(POSE_DIM))
        self.register_buffer("pose_std", torch.ones(POSE_DIM))

    def fit_normaliser(self, poses: torch.Tensor) -> None:
        """poses [N, 69]; dimensions that never vary (the pelvis's own x, y) keep a unit scale."""
        self.pose_mean.copy_(poses.mean(0))
        std = poses.std(0)
        self.pose_std.copy_(torch.where(std > 1e-4, std, torch.ones_like(std)))

    def normalise(self, pose: torch.Tensor) -> torch.Tensor:
        return (pose - self.pose_mean) / self.pose_std

    def denormalise(self, pose: torch.Tensor) -> torch.Tensor:
        return pose * self.pose_std + self.pose_mean

    def encode(self, pose: torch.Tensor, next_pose: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Normalised poses [B, 69] x 2 -> (mu, logvar) each [B, latent]."""
        mu, logvar = self.encoder(torch.cat([pose, next_pose], dim=-1)).chunk(2, dim=-1)
        return mu, logvar.clamp(-10.0, 10.0)

    def decode(self, pose: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        return self.decoder(pose, z)


def sampling_probability(step: int, config: MVAEConfig) -> float:
    """Probability of feeding the model's own prediction back (scheduled sampling) at ``step``."""
    progress = step / max(config.steps, 1)
    if progress < config.teacher_fraction:
        return 0.0
    ramp_end = config.teacher_fraction + config.ramp_fraction
    if progress < ramp_end:
        return (progress - config.teacher_fraction) / max(config.ramp_fraction, 1e-9)
    return 1.0


def rollout_loss(
    model: MVAE, windows: torch.Tensor, p_sample: float, generator: torch.Generator | None = None
) -> tuple[torch.Tensor, dict[str, float]]:
    """ELBO over rollouts. windows: normalised poses [B, rollout + 1, 69]."""
    beta = model.config.beta
    pose = windows[:, 0]
    recon_total = windows.new_zeros(())
    kl_total = windows.new_zeros(())
    steps = windows.shape[1] - 1
    for s in range(steps):
        target = windows[:, s + 1]
        mu, logvar = model.encode(pose, target)
        z = mu + torch.randn(mu.shape, generator=generator, device=mu.device) * torch.exp(0.5 * logvar)
        pred = model.decode(pose, z)
        recon_total = recon_total + ((pred - target) ** 2).sum(-1).mean()
        kl_total = kl_total + (-0.5 * (1 + logvar - mu**2 - logvar.exp()).sum(-1)).mean()
        if p_sample > 0.0:
            use_pred = (torch.rand(pose.shape[0], 1, generator=generator, device=pose.device) < p_sample).float()
            pose = use_pred * pred + (1.0 - use_pred) * target
        else:
            pose = target
    recon_total = recon_total / steps
    kl_total = kl_total / steps
    return recon_total + beta * kl_total, {"recon": recon_total.item(), "kl": kl_total.item()}


@dataclass
class PoseWindows:
    """Training windows drawn from sequences of poses (each [T_i, 69], unnormalised)."""

    sequences: list[torch.Tensor]
    length: int
    starts: list[tuple[int, int]] = field(init=False)

    def __post_init__(self) -> None:
        self.starts = [(i, t) for i, seq in enumerate(self.sequences) for t in range(1, seq.shape[0] - self.length)]
        if not self.starts:
            raise BuddyError(f"no training window of {self.length + 1} frames: every clip is too short")

    def sample(self, batch: int, rng: random.Random) -> torch.Tensor:
        """[batch, length + 1, 69] windows at random starts drawn from ``rng``."""
        picks = [self.starts[rng.randrange(len(self.starts))] for _ in range(batch)]
        return torch.stack([self.sequences[i][t : t + self.length + 1] for i, t in picks])


def sequences_from_clips(clips: list[InteractionClip]) -> list[torch.Tensor]:
    """Every person of every clip ([T, 2, 22, 3] positions) -> pose sequences [T, 69]."""
    return [encode_sequence(clip.positions[:, person])[0] for clip in clips for person in range(2)]


def mvae_key(config: MVAEConfig, clips: list[InteractionClip]) -> str:
    """What a trained MVAE is a function of: its configuration and its training clips (16 hex digits)."""
    digest = hashlib.sha1(json.dumps(asdict(config), sort_keys=True).encode())
    for clip in clips:
        digest.update(clip.scene.encode())
        digest.update(np.float64(clip.fps).tobytes())
        digest.update(np.ascontiguousarray(clip.positions, dtype=np.float32).tobytes())
    return digest.hexdigest()[:16]


def model_digest(model: nn.Module) -> str:
    """A digest of a model's parameters and buffers (16 hex digits): two models with the same
    digest compute the same function."""
    digest = hashlib.sha1()
    for name, tensor in sorted(model.state_dict().items()):
        digest.update(name.encode())
        digest.update(tensor.detach().cpu().contiguous().numpy().tobytes())
    return digest.hexdigest()[:16]


def save_checkpoint(
    path: Path, model: MVAE, optimiser: torch.optim.Optimizer, step: int, history: list, rng: random.Random,
    sampler: torch.Generator,
) -> None:
    """Everything a resumed run needs to continue exactly as an uninterrupted one (random states too)."""
    version, state, gauss = rng.getstate()
    with atomic_path(path, suffix=".pt") as tmp:
        torch.save(
            {
                "config": asdict(model.config),
                "model": model.state_dict(),
                "optimiser": optimiser.state_dict(),
                "step": step,
                "history": history,
                "python_rng": [version, list(state), gauss],
                "torch_rng": sampler.get_state(),
            },
            tmp,
        )


def save_model(path: str | os.PathLike, model: MVAE, key: str) -> Path:
    """The trained model alone (no optimiser: what is shipped), with its ``mvae_key``."""
    path = Path(path)
    state = {name: tensor.detach().cpu().clone() for name, tensor in model.state_dict().items()}
    with atomic_path(path, suffix=".pt") as tmp:
        torch.save({"config": asdict(model.config), "model": state, "key": key, "step": model.config.steps}, tmp)
    return path


def load_mvae(path: str | os.PathLike, device: str = "cpu") -> MVAE:
    """The trained MVAE of a checkpoint written by ``train_mvae`` or a model file of ``save_model``."""
    state = _read(Path(path), device, {"config", "model"})
    model = MVAE(MVAEConfig(**state["config"])).to(device)
    model.load_state_dict(state["model"])
    return model.eval()


def model_key(path: str | os.PathLike) -> str | None:
    """The ``mvae_key`` a model file was saved with (None for a training checkpoint)."""
    return _read(Path(path), "cpu", {"config", "model"}).get("key")


def checkpoint_config(path: str | os.PathLike) -> MVAEConfig:
    """The configuration a checkpoint was trained with (to resume it as it was)."""
    return MVAEConfig(**_read_checkpoint(Path(path), "cpu")["config"])


def _read_checkpoint(path: Path, device: str) -> dict:
    return _read(path, device, {"config", "model", "optimiser", "step", "python_rng", "torch_rng"})


def _read(path: Path, device: str, required: set[str]) -> dict:
    if not path.is_file():
        raise BuddyError(f"{path}: no such checkpoint")
    try:
        state = torch.load(path, map_location=device, weights_only=True)
    except Exception as exc:  # torch raises many types for a corrupt or foreign file
        raise BuddyError(f"{path}: not a readable MVAE checkpoint ({exc})") from None
    if not isinstance(state, dict) or not required <= state.keys():
        raise BuddyError(f"{path}: not an MVAE checkpoint (missing {', '.join(sorted(required))})")
    return state


def train_mvae(
    sequences: list[torch.Tensor],
    config: MVAEConfig,
    checkpoint: str | os.PathLike | None = None,
    resume: bool = False,
    device: str = "cpu",
    progress: bool = True,
) -> tuple[MVAE, list[dict]]:
    """Train (or, with ``resume``, continue training) an MVAE on pose sequences [T_i, 69].

    Writes ``checkpoint`` atomically every ``config.checkpoint_every`` steps and at the end.
    Returns the model and the loss history (one dict per logged step). Reproducible: runs under
    ``reproducible_torch(config.seed)``.
    """
    with reproducible_torch(config.seed):
        return _train_mvae(sequences, config, checkpoint, resume, device, progress)


def _train_mvae(
    sequences: list[torch.Tensor], config: MVAEConfig, checkpoint: str | os.PathLike | None, resume: bool,
    device: str, progress: bool,
) -> tuple[MVAE, list[dict]]:
    rng = random.Random(config.seed)
    sampler = seeded_generator(config.seed, device)
    model = MVAE(config).to(device)
    optimiser = torch.optim.Adam(model.parameters(), lr=config.lr)
    step, history = 0, []
    path = Path(checkpoint) if checkpoint is not None else None
    if resume and path is not None and path.exists():
        state = _read_checkpoint(path, device)
        model.load_state_dict(state["model"])
        optimiser.load_state_dict(state["optimiser"])
        step, history = int(state["step"]), list(state.get("history", []))
        version, rng_state, gauss = state["python_rng"]
        rng.setstate((version, tuple(rng_state), gauss))
        sampler.set_state(state["torch_rng"])
    else:
        model.fit_normaliser(torch.cat(sequences).to(device))
    windows = PoseWindows([s.to(device) for s in sequences], config.rollout)
    model.train()
    bar = tqdm(total=config.steps, initial=step, desc="mvae", disable=not progress, dynamic_ncols=True)
    while step < config.steps:
        batch = model.normalise(windows.sample(config.batch, rng))
        loss, terms = rollout_loss(model, batch, sampling_probability(step, config), sampler)
        optimiser.zero_grad()
        loss.backward()
        nn.utils.clip_grad_norm_(model.parameters(), 10.0)
        optimiser.step()
        step += 1
        history.append({"step": step, "loss": loss.item(), **terms})
        bar.update(1)
        bar.set_postfix(recon=f"{terms['recon']:.3f}", kl=f"{terms['kl']:.2f}")
        if path is not None and (step % config.checkpoint_every == 0 or step == config.steps):
            save_checkpoint(path, model, optimiser, step, history, rng, sampler)
    bar.close()
    return model.eval(), history


def library_mvae(
    clips: list[InteractionClip] | None = None, quick: bool = False, device: str = "cpu", progress: bool = True,
    use_shipped: bool = True,
) -> MVAE:
    """The MVAE pretrained on every person of ``clips`` (the caller's training set).

    Looked up in order: the model shipped with the package (``store.SHIPPED_MVAE``; unless not
    ``use_shipped``), used when its key (configuration and data digest, ``mvae_key``) matches, or,
    without ``clips``, when its configuration does; then the user cache
    (``store.cache_dir()/mvae-<key>.pt``); else trained on ``clips`` and cached (a half-trained
    cache entry resumes).
    """
    config = MVAEConfig.quick() if quick else MVAEConfig()
    key = mvae_key(config, clips) if clips is not None else None
    shipped = store.SHIPPED_MVAE
    if use_shipped and shipped.is_file():
        state = _read(shipped, device, {"config", "model", "key"})
        if state["key"] == key or (key is None and state["config"] == asdict(config)):
            return load_mvae(shipped, device)
    if clips is None:
        raise BuddyError(f"{shipped}: no shipped MVAE of this configuration; hand in the clips to train it on "
                         "(python -m train.mvae --ship makes the shipped one)")
    path = store.cache_dir() / f"mvae-{key}.pt"
    if path.exists() and int(_read_checkpoint(path, device)["step"]) >= config.steps:
        return load_mvae(path, device)
    model, _ = train_mvae(sequences_from_clips(clips), config, path, resume=True, device=device, progress=progress)
    return model
