"""Proximal policy optimisation: clipped surrogate, clipped value loss, adaptive-KL learning rate.

The update reads top to bottom: normalise advantages per minibatch, ratio of new to old action
probabilities, clipped surrogate, clipped value regression, entropy bonus; then the learning rate
follows the measured KL divergence (down when the step was too large, up when too timid).
Under ``torch.distributed`` gradients and the KL are averaged over ranks, so every rank takes the
same step and keeps the same parameters.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.distributed as dist
from torch import nn
from torch.distributions import Normal, kl_divergence

from buddy_warp.rl.storage import RolloutStorage


@dataclass
class PPOConfig:
    """PPO hyper-parameters; the defaults suit a few hundred parallel worlds (docs/results.md has the
    runs they were chosen on)."""

    steps_per_iteration: int = 24
    epochs: int = 5
    minibatches: int = 2
    gamma: float = 0.99
    lam: float = 0.95
    clip: float = 0.2
    value_clip: float = 0.2
    # Rewards are scaled before GAE so returns of ~0-1 per-step rewards over ~100 steps are O(1), the
    # scale value clipping assumes; advantages are normalised, so the policy step does not change.
    reward_scale: float = 0.05
    value_coef: float = 1.0
    entropy_coef: float = 0.0
    learning_rate: float = 3e-4
    # a looser target than the usual 0.01: the per-minibatch schedule otherwise holds the learning
    # rate far below its start, too little motion for a short CPU budget
    desired_kl: float = 0.02
    min_learning_rate: float = 1e-5
    max_learning_rate: float = 1e-2
    max_grad_norm: float = 1.0


def distributed() -> bool:
    return dist.is_available() and dist.is_initialized()


def all_reduce_mean(tensor: torch.Tensor) -> torch.Tensor:
    if distributed():
        dist.all_reduce(tensor)
        tensor /= dist.get_world_size()
    return tensor


class PPO:
    """Updates ``policy`` (any module with ``distribution(actor_obs)`` and ``value(critic_obs)``)."""

    def __init__(self, policy: nn.Module, config: PPOConfig | None = None) -> None:
        self.policy = policy
        self.config = config or PPOConfig()
        self.learning_rate = self.config.learning_rate
        self.optimizer = torch.optim.Adam(policy.parameters(), lr=self.learning_rate)

    def broadcast_parameters(self) -> None:
        """Start every rank from rank 0's parameters and statistics."""
        if distributed():
            for tensor in self.policy.state_dict().values():
                dist.broadcast(tensor, src=0)

    def all_reduce_gradients(self) -> None:
        """Average gradients over ranks in one flat all-reduce (one message instead of one per tensor)."""
        params = [p for p in self.policy.parameters() if p.grad is not None]
        flat = all_reduce_mean(torch.cat([p.grad.reshape(-1) for p in params]))
        offset = 0
        for p in params:
            n = p.grad.numel()
            p.grad.copy_(flat[offset : offset + n].view_as(p.grad))
            offset += n

    def update(self, storage: RolloutStorage, generator: torch.Generator | None = None) -> dict[str, float]:
        c = self.config
        sums = {"policy_loss": 0.0, "value_loss": 0.0, "entropy": 0.0, "kl": 0.0, "clip_fraction": 0.0}
        count = 0
        for _ in range(c.epochs):
            for mb in storage.minibatches(c.minibatches, generator):
                dist_new = self.policy.distribution(mb["actor_obs"])
                log_prob = dist_new.log_prob(mb["actions"]).sum(-1)
                entropy = dist_new.entropy().sum(-1).mean()
                log_ratio = log_prob - mb["log_probs"]
                ratio = log_ratio.exp()
                with torch.no_grad():
                    # the exact KL(old || new) of the two Gaussians, averaged over the minibatch: a
                    # sample estimate is heavy-tailed and its spikes would collapse the learning rate
                    old = Normal(mb["action_means"], mb["action_stds"])
                    kl = all_reduce_mean(kl_divergence(old, dist_new).sum(-1).mean())
                    clip_fraction = ((ratio - 1).abs() > c.clip).float().mean()
                # adaptive-KL schedule, per minibatch as in legged-robot PPO practice
                if kl > 2.0 * c.desired_kl:
                    self.learning_rate = max(c.min_learning_rate, self.learning_rate / 1.5)
                elif kl < 0.5 * c.desired_kl:
                    self.learning_rate = min(c.max_learning_rate, self.learning_rate * 1.5)
                for group in self.optimizer.param_groups:
                    group["lr"] = self.learning_rate

                adv = mb["advantages"]
                adv = (adv - adv.mean()) / (adv.std() + 1e-8)
                policy_loss = torch.max(-adv * ratio, -adv * ratio.clamp(1 - c.clip, 1 + c.clip)).mean()

                value = self.policy.value(mb["critic_obs"])
                value_clipped = mb["values"] + (value - mb["values"]).clamp(-c.value_clip, c.value_clip)
                value_loss = torch.max((value - mb["returns"]) ** 2, (value_clipped - mb["returns"]) ** 2).mean()

                loss = policy_loss + c.value_coef * value_loss - c.entropy_coef * entropy
                self.optimizer.zero_grad()
                loss.backward()
                if distributed():
                    self.all_reduce_gradients()
                nn.utils.clip_grad_norm_(self.policy.parameters(), c.max_grad_norm)
                self.optimizer.step()

                sums["policy_loss"] += policy_loss.item()
                sums["value_loss"] += value_loss.item()
                sums["entropy"] += entropy.item()
                sums["kl"] += kl.item()
                sums["clip_fraction"] += clip_fraction.item()
                count += 1
        stats = {k: v / count for k, v in sums.items()}
        stats["learning_rate"] = self.learning_rate
        return stats
