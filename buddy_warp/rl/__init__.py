"""The learning system: PPO on a centralized hierarchical policy (rsl_rl-like split).

``normalizer`` (running observation statistics), ``modules`` (high level, per-morphology low levels,
centralized critic), ``storage`` (rollouts, GAE with time-out bootstrapping), ``ppo`` (the update),
``runner`` (training loop, checkpoints, metrics).
"""

from buddy_warp.rl.modules import HierarchicalActorCritic, LowLevelPolicy, PolicyConfig
from buddy_warp.rl.normalizer import RunningNormalizer
from buddy_warp.rl.ppo import PPO, PPOConfig
from buddy_warp.rl.runner import OnPolicyRunner, RunnerConfig, evaluate_episodes
from buddy_warp.rl.storage import RolloutStorage, compute_gae

__all__ = [
    "HierarchicalActorCritic",
    "LowLevelPolicy",
    "OnPolicyRunner",
    "PPO",
    "PPOConfig",
    "PolicyConfig",
    "RolloutStorage",
    "RunnerConfig",
    "RunningNormalizer",
    "compute_gae",
    "evaluate_episodes",
]
