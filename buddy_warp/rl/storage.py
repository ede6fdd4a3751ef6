"""Rollout storage of one PPO iteration and generalized advantage estimation (GAE).

Shapes: ``steps`` rows of ``worlds`` parallel environments. A time-out (episode cut by the horizon,
not by a fall) is not a terminal state: its reward is bootstrapped with the value of the state it
was cut at, and the return trace then restarts with the reset world.
"""

from __future__ import annotations

from collections.abc import Iterator

import torch


def compute_gae(
    rewards: torch.Tensor,
    values: torch.Tensor,
    dones: torch.Tensor,
    time_outs: torch.Tensor,
    last_values: torch.Tensor,
    gamma: float,
    lam: float,
    timeout_values: torch.Tensor | None = None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Advantages and returns, each ``[steps, worlds]``.

    rewards, values, dones, time_outs: ``[steps, worlds]``; step t's ``dones`` says the episode ended
    after action t (fall or time-out), ``time_outs`` that it ended by the horizon. ``last_values
    [worlds]``: V of the observation after the last step. ``timeout_values [steps, worlds]``: V of the
    state an episode was cut at (default ``values``, the state before the last action, since the env
    returns the reset observation).
    """
    steps = rewards.shape[0]
    timeout_values = values if timeout_values is None else timeout_values
    rewards = rewards + gamma * timeout_values * time_outs.to(rewards.dtype)
    not_done = 1.0 - dones.to(rewards.dtype)
    advantages = torch.zeros_like(rewards)
    running = torch.zeros_like(last_values)
    for t in reversed(range(steps)):
        next_value = last_values if t == steps - 1 else values[t + 1]
        delta = rewards[t] + gamma * next_value * not_done[t] - values[t]
        running = delta + gamma * lam * not_done[t] * running
        advantages[t] = running
    return advantages, advantages + values


class RolloutStorage:
    """Preallocated buffers ``[steps, worlds, ...]`` for one iteration's transitions."""

    def __init__(
        self, steps: int, worlds: int, actor_obs_dim: int, critic_obs_dim: int, action_dim: int, device: str = "cpu"
    ) -> None:
        self.steps, self.worlds = steps, worlds
        z = lambda *shape: torch.zeros(steps, worlds, *shape, device=device)  # noqa: E731
        self.actor_obs = z(actor_obs_dim)
        self.critic_obs = z(critic_obs_dim)
        self.actions = z(action_dim)
        self.action_means = z(action_dim)  # the sampling distribution, for the exact KL of the update
        self.action_stds = z(action_dim)
        self.log_probs = z()
        self.values = z()
        self.rewards = z()
        self.dones = z()
        self.time_outs = z()
        self.advantages = z()
        self.returns = z()
        self.step = 0

    def add(
        self,
        actor_obs: torch.Tensor,
        critic_obs: torch.Tensor,
        actions: torch.Tensor,
        log_probs: torch.Tensor,
        values: torch.Tensor,
        rewards: torch.Tensor,
        dones: torch.Tensor,
        time_outs: torch.Tensor,
        action_means: torch.Tensor,
        action_stds: torch.Tensor,
    ) -> None:
        if self.step >= self.steps:
            raise RuntimeError("rollout storage is full; call clear() after the update")
        t = self.step
        self.actor_obs[t] = actor_obs
        self.critic_obs[t] = critic_obs
        self.actions[t] = actions
        self.log_probs[t] = log_probs
        self.values[t] = values
        self.rewards[t] = rewards
        self.dones[t] = dones.to(self.dones.dtype)
        self.time_outs[t] = time_outs.to(self.time_outs.dtype)
        self.action_means[t] = action_means
        self.action_stds[t] = action_stds
        self.step += 1

    def compute_returns(self, last_values: torch.Tensor, gamma: float, lam: float) -> None:
        self.advantages, self.returns = compute_gae(
            self.rewards, self.values, self.dones, self.time_outs, last_values, gamma, lam
        )

    def clear(self) -> None:
        self.step = 0

    def minibatches(self, num_minibatches: int, generator: torch.Generator | None = None) -> Iterator[dict[str, torch.Tensor]]:
        """Shuffled minibatches of flattened transitions (each a dict of ``[n, ...]`` tensors)."""
        n = self.steps * self.worlds
        flat = {
            "actor_obs": self.actor_obs.reshape(n, -1),
            "critic_obs": self.critic_obs.reshape(n, -1),
            "actions": self.actions.reshape(n, -1),
            "action_means": self.action_means.reshape(n, -1),
            "action_stds": self.action_stds.reshape(n, -1),
            "log_probs": self.log_probs.reshape(n),
            "values": self.values.reshape(n),
            "advantages": self.advantages.reshape(n),
            "returns": self.returns.reshape(n),
        }
        order = torch.randperm(n, generator=generator, device="cpu").to(self.actor_obs.device)
        size = n // num_minibatches
        for k in range(num_minibatches):
            idx = order[k * size : (k + 1) * size]
            yield {key: value[idx] for key, value in flat.items()}
