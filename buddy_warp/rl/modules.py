"""The centralized hierarchical actor-critic: one high level for the pair, one low level per morphology.

The high level reads every character's (normalised) observation and produces a deterministic latent
for each character; the low level of a character's morphology maps that character's own observation
and latent to the mean of a Gaussian over its actions. Characters of the same morphology share one
low-level module (parameters, action std and observation statistics). The critic is centralized: it
sees the env's critic observation. PPO trains it all end to end through the low-level Gaussian.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import torch
from torch import nn
from torch.distributions import Normal

from buddy_warp.rl.normalizer import RunningNormalizer


@dataclass
class PolicyConfig:
    """Network sizes of the hierarchy; the defaults train the two-robot scenes on a CPU."""

    latent_dim: int = 16
    high_level_hidden: tuple[int, ...] = (256, 128)
    low_level_hidden: tuple[int, ...] = (256, 128)
    critic_hidden: tuple[int, ...] = (256, 128)
    init_log_std: float = -1.0  # std 0.37 in the [-1, 1] action box


def mlp(in_dim: int, hidden: Sequence[int], out_dim: int, out_gain: float = 1.0) -> nn.Sequential:
    """ELU multilayer perceptron with orthogonal weights; ``out_gain`` scales the last layer."""
    layers: list[nn.Module] = []
    dims = [in_dim, *hidden]
    for a, b in zip(dims[:-1], dims[1:]):
        linear = nn.Linear(a, b)
        nn.init.orthogonal_(linear.weight, gain=2**0.5)
        nn.init.zeros_(linear.bias)
        layers += [linear, nn.ELU()]
    last = nn.Linear(dims[-1], out_dim)
    nn.init.orthogonal_(last.weight, gain=out_gain)
    nn.init.zeros_(last.bias)
    layers.append(last)
    return nn.Sequential(*layers)


class LowLevelPolicy(nn.Module):
    """One morphology's controller: (own observation [N, obs_dim], latent [N, latent_dim]) -> action
    mean [N, action_dim]; carries that body's action log-std (initially ``init_std``: one std for
    every action or one per action [action_dim]; else ``config.init_log_std``) and observation statistics."""

    def __init__(
        self, obs_dim: int, latent_dim: int, action_dim: int, config: PolicyConfig, init_std: float | Sequence[float] | None = None
    ) -> None:
        super().__init__()
        self.obs_dim, self.latent_dim, self.action_dim = obs_dim, latent_dim, action_dim
        self.obs_normalizer = RunningNormalizer(obs_dim)
        self.net = mlp(obs_dim + latent_dim, config.low_level_hidden, action_dim, out_gain=0.01)
        if init_std is None:
            log_std = torch.full((action_dim,), config.init_log_std)
        else:
            log_std = torch.log(torch.as_tensor(init_std, dtype=torch.float32)).expand(action_dim).clone()
        self.log_std = nn.Parameter(log_std)

    def forward(self, normalised_obs: torch.Tensor, latent: torch.Tensor) -> torch.Tensor:
        return self.net(torch.cat([normalised_obs, latent], dim=-1))


class GaussianActorCritic(nn.Module):
    """A Gaussian policy over actions and a value function; subclasses give the mean and std, and own
    ``critic`` and ``critic_normalizer``."""

    critic: nn.Module
    critic_normalizer: nn.Module

    def action_mean_and_std(self, actor_obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        raise NotImplementedError

    def distribution(self, actor_obs: torch.Tensor) -> Normal:
        mean, std = self.action_mean_and_std(actor_obs)
        return Normal(mean, std)

    def value(self, critic_obs: torch.Tensor) -> torch.Tensor:
        """``critic_obs [N, critic_obs_dim]`` -> ``[N]``."""
        return self.critic(self.critic_normalizer(critic_obs)).squeeze(-1)

    @torch.no_grad()
    def act(self, actor_obs: torch.Tensor, deterministic: bool = False) -> torch.Tensor:
        """Actions ``[N, sum(action_dims)]`` (unclipped; the env clips to [-1, 1])."""
        mean, std = self.action_mean_and_std(actor_obs)
        return mean if deterministic else torch.normal(mean, std)


class HierarchicalActorCritic(GaussianActorCritic):
    """Policy of ``len(morphologies)`` characters; the actor observation is the concatenation of the
    characters' observations ``[N, sum(obs_dims)]`` and the action the concatenation of their actions
    ``[N, sum(action_dims)]``.

    The high level reads every character's whole observation; a low level reads only the first
    ``low_level_obs_dims[i]`` entries of its character's observation (its own body's state, so the
    same low level works in pretraining and in any pair), default the whole observation.
    ``init_stds``: a morphology's initial action std where it declares one, for all its actions or
    one per action (``config.init_log_std`` otherwise).
    """

    def __init__(
        self,
        morphologies: Sequence[str],
        obs_dims: Sequence[int],
        action_dims: Sequence[int],
        critic_obs_dim: int,
        config: PolicyConfig | None = None,
        low_level_obs_dims: Sequence[int] | None = None,
        init_stds: Mapping[str, float | Sequence[float]] | None = None,
    ) -> None:
        super().__init__()
        config = config or PolicyConfig()
        low_level_obs_dims = obs_dims if low_level_obs_dims is None else low_level_obs_dims
        if not (len(morphologies) == len(obs_dims) == len(action_dims) == len(low_level_obs_dims)):
            raise ValueError("one morphology, observation size and action size per character")
        self.morphologies = tuple(morphologies)
        self.obs_dims = tuple(int(d) for d in obs_dims)
        self.low_level_obs_dims = tuple(int(d) for d in low_level_obs_dims)
        self.action_dims = tuple(int(d) for d in action_dims)
        self.latent_dim = config.latent_dim
        self.obs_normalizers = nn.ModuleList(RunningNormalizer(d) for d in self.obs_dims)
        self.low_level = nn.ModuleDict()
        for name, o, a in zip(self.morphologies, self.low_level_obs_dims, self.action_dims):
            if name in self.low_level:
                existing = self.low_level[name]
                if (existing.obs_dim, existing.action_dim) != (o, a):
                    raise ValueError(f"characters of morphology {name!r} disagree on observation/action size")
                continue
            self.low_level[name] = LowLevelPolicy(o, config.latent_dim, a, config, (init_stds or {}).get(name))
        self.high_level = mlp(sum(self.obs_dims), config.high_level_hidden, config.latent_dim * len(self.morphologies))
        self.critic_normalizer = RunningNormalizer(critic_obs_dim)
        self.critic = mlp(critic_obs_dim, config.critic_hidden, 1)

    @torch.no_grad()
    def start_latents_at_the_centre(self, gain: float = 0.01) -> None:
        """Scale the high level's output layer by ``gain`` and zero its bias, so that every latent
        starts near 0 for any observation.

        A pretrained low level knows the latents its encoder produced, centred on 0; a fresh high
        level's full-gain output layer would command it with arbitrary ones instead (docs/results.md:
        the humans then fall, where at latent 0 they stand), so a transfer from
        pretrained low levels starts from their behaviour at the centre of the latent space."""
        last = self.high_level[-1]
        last.weight.mul_(gain)
        last.bias.zero_()

    def low_level_of(self, character: int) -> LowLevelPolicy:
        return self.low_level[self.morphologies[character]]

    def split_obs(self, actor_obs: torch.Tensor) -> list[torch.Tensor]:
        return list(torch.split(actor_obs, self.obs_dims, dim=-1))

    def split_actions(self, actions: torch.Tensor) -> list[torch.Tensor]:
        return list(torch.split(actions, self.action_dims, dim=-1))

    @torch.no_grad()
    def update_normalizers(self, actor_obs: torch.Tensor, critic_obs: torch.Tensor) -> None:
        """Merge a batch into the statistics; same-morphology characters pool their observations."""
        pooled: dict[str, list[torch.Tensor]] = {}
        for i, obs in enumerate(self.split_obs(actor_obs)):
            self.obs_normalizers[i].update(obs)
            pooled.setdefault(self.morphologies[i], []).append(obs[:, : self.low_level_obs_dims[i]])
        for name in self.low_level:
            self.low_level[name].obs_normalizer.update(torch.cat(pooled[name], dim=0))
        self.critic_normalizer.update(critic_obs)

    def high_level_latents(self, actor_obs: torch.Tensor) -> torch.Tensor:
        """``actor_obs [N, sum(obs_dims)]`` -> the characters' latents, concatenated ``[N, characters * latent_dim]``."""
        high_in = torch.cat([norm(o) for norm, o in zip(self.obs_normalizers, self.split_obs(actor_obs))], dim=-1)
        return torch.tanh(self.high_level(high_in))

    def action_mean_and_std(self, actor_obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``actor_obs [N, sum(obs_dims)]`` -> (mean, std), each ``[N, sum(action_dims)]``."""
        per_character = self.split_obs(actor_obs)
        latents = self.high_level_latents(actor_obs).split(self.latent_dim, dim=-1)
        means, stds = [], []
        for i, (obs, latent) in enumerate(zip(per_character, latents)):
            low = self.low_level_of(i)
            means.append(low(low.obs_normalizer(obs[:, : self.low_level_obs_dims[i]]), latent))
            stds.append(low.log_std.exp().expand(obs.shape[0], -1))
        return torch.cat(means, dim=-1), torch.cat(stds, dim=-1)


class PrivilegedImitationPolicy(GaussianActorCritic):
    """Low-level pretraining policy: a privileged encoder per morphology sees a character's future
    reference joint targets and produces its latent; the morphology's ``LowLevelPolicy`` maps the
    character's own observation and that latent to actions. After pretraining only the low level is
    kept (the encoder is discarded), so the latent space is what the transfer's high level drives.

    Actor observation per character: ``[own obs (obs_dim), reference (reference_dim)]``.
    ``init_std``: the morphology's initial action std, one or one per action (``config.init_log_std`` when ``None``).
    """

    def __init__(
        self,
        morphology: str,
        characters: int,
        obs_dim: int,
        reference_dim: int,
        action_dim: int,
        critic_obs_dim: int,
        config: PolicyConfig | None = None,
        init_std: float | Sequence[float] | None = None,
    ) -> None:
        super().__init__()
        config = config or PolicyConfig()
        self.morphologies = (morphology,) * characters
        self.obs_dim, self.reference_dim = obs_dim, reference_dim
        self.obs_dims = (obs_dim + reference_dim,) * characters
        self.action_dims = (action_dim,) * characters
        self.latent_dim = config.latent_dim
        self.low_level = nn.ModuleDict({morphology: LowLevelPolicy(obs_dim, config.latent_dim, action_dim, config, init_std)})
        self.reference_normalizer = RunningNormalizer(reference_dim)
        self.encoder = mlp(obs_dim + reference_dim, config.high_level_hidden, config.latent_dim)
        self.critic_normalizer = RunningNormalizer(critic_obs_dim)
        self.critic = mlp(critic_obs_dim, config.critic_hidden, 1)

    @property
    def low(self) -> LowLevelPolicy:
        return self.low_level[self.morphologies[0]]

    def split_actions(self, actions: torch.Tensor) -> list[torch.Tensor]:
        return list(torch.split(actions, self.action_dims, dim=-1))

    def _parts(self, actor_obs: torch.Tensor) -> list[tuple[torch.Tensor, torch.Tensor]]:
        return [(x[:, : self.obs_dim], x[:, self.obs_dim :]) for x in torch.split(actor_obs, self.obs_dims, dim=-1)]

    @torch.no_grad()
    def update_normalizers(self, actor_obs: torch.Tensor, critic_obs: torch.Tensor) -> None:
        parts = self._parts(actor_obs)
        self.low.obs_normalizer.update(torch.cat([o for o, _ in parts]))
        self.reference_normalizer.update(torch.cat([r for _, r in parts]))
        self.critic_normalizer.update(critic_obs)

    def character_mean(self, obs: torch.Tensor, reference: torch.Tensor) -> torch.Tensor:
        """One character's mean action [N, action_dim] of its own observation ``obs`` [N, obs_dim] and
        reference ``reference`` [N, reference_dim]."""
        own = self.low.obs_normalizer(obs)
        latent = torch.tanh(self.encoder(torch.cat([own, self.reference_normalizer(reference)], dim=-1)))
        return self.low(own, latent)

    def action_mean_and_std(self, actor_obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        parts = self._parts(actor_obs)
        means = [self.character_mean(obs, reference) for obs, reference in parts]
        stds = [self.low.log_std.exp().expand(obs.shape[0], -1) for obs, _ in parts]
        return torch.cat(means, dim=-1), torch.cat(stds, dim=-1)
