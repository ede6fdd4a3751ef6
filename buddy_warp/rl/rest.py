"""Where a transfer's high level starts: its pretrained low levels at rest.

A commands low level (``buddy_warp.rl.commands``) is trained under an encoder whose latents, over the
library's commands, lie far from 0, and whose latent follows the body's own state. So neither latent
0 nor any held latent is one it was trained to stand still at: from latent 0 the go2ar walks off and
turns (docs/results.md), and a transfer that starts there walks the pair apart before it has learned
anything. The pretraining therefore keeps, with the low level, its encoder at the rest command (no
velocity, no turning, the hands at the library's mean targets): ``RestLatent``, a latent as a
function of the body's normalised own observation. Before PPO, a transfer fits its high level's
latents to that rest latent on the states of a short rollout the rest latents play
(``fit_high_level_at_rest``), so the pair starts standing where it was put, and PPO moves the
latents from there. A character without one (a low level from scratch, or an imitation low level,
whose latent 0 stands) is fitted to latent 0, where ``start_latents_at_the_centre`` would put it.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import torch
from torch import nn

from buddy_warp.rl.modules import HierarchicalActorCritic, PrivilegedImitationPolicy, mlp


class RestLatent(nn.Module):
    """A pretraining's encoder held at one normalised reference: ``forward(own)`` maps a character's
    normalised own observation [N, obs_dim] to its rest latent [N, latent_dim]."""

    def __init__(self, obs_dim: int, reference: torch.Tensor, hidden: Sequence[int], latent_dim: int) -> None:
        super().__init__()
        self.encoder = mlp(obs_dim + reference.numel(), hidden, latent_dim)
        self.register_buffer("reference", reference.detach().clone().reshape(-1))

    def forward(self, own: torch.Tensor) -> torch.Tensor:
        return torch.tanh(self.encoder(torch.cat([own, self.reference.expand(own.shape[0], -1)], dim=-1)))


def rest_state(policy: PrivilegedImitationPolicy, command: torch.Tensor, hidden: Sequence[int]) -> dict[str, Any]:
    """What a low-level file keeps of ``policy``'s encoder at the raw reference ``command``
    [reference_dim] (``hidden``: the encoder's hidden sizes)."""
    with torch.no_grad():
        reference = policy.reference_normalizer(command.reshape(1, -1).to(policy.reference_normalizer.mean.device))[0]
    return {
        "encoder": {k: v.detach().cpu() for k, v in policy.encoder.state_dict().items()},
        "reference": reference.detach().cpu(),
        "hidden": list(hidden),
    }


def rest_latent(state: Mapping[str, Any], obs_dim: int, latent_dim: int, device: str | torch.device = "cpu") -> RestLatent:
    """The ``RestLatent`` of a low-level file's ``rest`` entry (``rest_state``)."""
    rest = RestLatent(obs_dim, torch.as_tensor(state["reference"], dtype=torch.float32), state["hidden"], latent_dim)
    rest.encoder.load_state_dict(state["encoder"])
    return rest.to(device)


def fit_high_level_at_rest(
    env: Any,
    policy: HierarchicalActorCritic,
    rests: Mapping[str, RestLatent],
    steps: int = 48,
    updates: int = 300,
    batch: int = 4096,
    lr: float = 1e-3,
    seed: int = 0,
) -> dict[str, float]:
    """Fit ``policy``'s high level so that each character's latent is its morphology's rest latent
    (``rests``; latent 0 for a morphology without one), on the states of a ``steps``-step rollout of
    ``env`` played by the low levels' mean actions at those latents; the high level's observation
    statistics gather that rollout's. Returns the fit's first and last mean squared latent errors
    and the rollout's samples. The env is left mid-episode: the runner resets it."""
    device = next(policy.parameters()).device
    inputs, targets = [], []
    obs = env.reset()
    with torch.no_grad():
        for _ in range(steps):
            per_character = list(obs["agent"])
            for normalizer, o in zip(policy.obs_normalizers, per_character):
                normalizer.update(o)
            latents, actions = [], []
            for i, o in enumerate(per_character):
                low = policy.low_level_of(i)
                own = low.obs_normalizer(o[:, : policy.low_level_obs_dims[i]])
                rest = rests.get(policy.morphologies[i])
                latent = rest(own) if rest is not None else torch.zeros(o.shape[0], policy.latent_dim, device=device)
                latents.append(latent)
                actions.append(low(own, latent).clamp(-1.0, 1.0))
            inputs.append(torch.cat(per_character, dim=-1))
            targets.append(torch.cat(latents, dim=-1))
            obs, _, _, _ = env.step(actions)
    inputs, targets = torch.cat(inputs), torch.cat(targets)
    optimiser = torch.optim.Adam(policy.high_level.parameters(), lr=lr)
    generator = torch.Generator(device="cpu").manual_seed(seed)
    with torch.no_grad():
        first = float(((policy.high_level_latents(inputs) - targets) ** 2).mean())
    for _ in range(updates):
        pick = torch.randint(inputs.shape[0], (min(batch, inputs.shape[0]),), generator=generator).to(device)
        loss = ((policy.high_level_latents(inputs[pick]) - targets[pick]) ** 2).mean()
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
    with torch.no_grad():
        last = float(((policy.high_level_latents(inputs) - targets) ** 2).mean())
    return {"samples": int(inputs.shape[0]), "first_error": first, "last_error": last}
