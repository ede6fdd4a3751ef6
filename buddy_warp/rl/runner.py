"""On-policy training loop: collect a rollout from the batched env, update with PPO, log, checkpoint.

The env follows ``buddy_warp.env.InteractionEnv``'s interface: ``reset() -> obs``, ``step(actions)
-> (obs, reward [W], done [W], info)`` with ``obs = {"agent": [Tensor [W, o_i], ...], "critic":
Tensor [W, c]}``, ``info["time_out"] [W]`` and optionally ``info["r_ic"] [W]``; done worlds are reset
by the env. Every iteration ends with an atomic checkpoint holding the iteration count, the
parameters and normaliser statistics, the optimiser state, the adaptive learning rate, the elapsed
training time and the metric history, so a run killed at any moment resumes where it stopped.
"""

from __future__ import annotations

import csv
import io
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import torch
import torch.distributed as dist
from tqdm import tqdm

from buddy_warp.atomic import atomic_path, write_text_atomic
from buddy_warp.rl.modules import HierarchicalActorCritic
from buddy_warp.rl.ppo import PPO, PPOConfig, all_reduce_mean, distributed
from buddy_warp.rl.storage import RolloutStorage

CHECKPOINT_NAME = "checkpoint.pt"
METRICS_NAME = "metrics.csv"
TENSORBOARD_DIR = "tensorboard"


@dataclass
class RunnerConfig:
    """When to stop (whichever comes first; both counted over the whole run, resumes included)."""

    iterations: int | None = None
    minutes: float | None = None
    seed: int = 0
    extra: dict[str, Any] = field(default_factory=dict)  # run description saved in the checkpoint


def rank() -> int:
    return dist.get_rank() if distributed() else 0


def world_size() -> int:
    return dist.get_world_size() if distributed() else 1


class OnPolicyRunner:
    """Trains ``policy`` on ``env``; rank 0 writes ``out_dir/checkpoint.pt`` and ``metrics.csv``."""

    def __init__(
        self,
        env: Any,
        policy: HierarchicalActorCritic,
        ppo_config: PPOConfig | None = None,
        runner_config: RunnerConfig | None = None,
        out_dir: str | Path | None = None,
        device: str = "cpu",
    ) -> None:
        self.env = env
        self.policy = policy.to(device)
        self.ppo = PPO(self.policy, ppo_config)
        self.config = runner_config or RunnerConfig()
        self.out_dir = Path(out_dir) if out_dir is not None else None
        self.device = device
        self.iteration = 0
        self.total_steps = 0
        self.elapsed_s = 0.0
        self.history: list[dict[str, float]] = []
        self.last_episode_length = float("nan")
        self._tensorboard: Any = None  # the SummaryWriter once opened; False where unavailable
        self.generator = torch.Generator().manual_seed(self.config.seed + 1000 * rank())
        c = self.ppo.config
        self.storage = RolloutStorage(
            c.steps_per_iteration,
            env.num_worlds,
            sum(policy.obs_dims),
            policy.critic_normalizer.dim,
            sum(policy.action_dims),
            device,
        )

    # ---- checkpoints -------------------------------------------------------------------------
    def state(self) -> dict[str, Any]:
        return {
            "iteration": self.iteration,
            "total_steps": self.total_steps,
            "elapsed_s": self.elapsed_s,
            "policy": self.policy.state_dict(),
            "optimizer": self.ppo.optimizer.state_dict(),
            "learning_rate": self.ppo.learning_rate,
            "ppo_config": asdict(self.ppo.config),
            "history": self.history,
            "run": self.config.extra,
        }

    def save(self, path: str | Path) -> None:
        with atomic_path(path) as tmp:
            torch.save(self.state(), tmp)

    def load(self, path: str | Path) -> None:
        state = torch.load(path, map_location=self.device, weights_only=False)
        self.policy.load_state_dict(state["policy"])
        self.ppo.optimizer.load_state_dict(state["optimizer"])
        self.ppo.learning_rate = float(state["learning_rate"])
        self.iteration = int(state["iteration"])
        self.total_steps = int(state["total_steps"])
        self.elapsed_s = float(state["elapsed_s"])
        self.history = list(state["history"])

    def write_outputs(self) -> None:
        if self.out_dir is None or rank() != 0:
            return
        self.save(self.out_dir / CHECKPOINT_NAME)
        if self.history:
            buffer = io.StringIO()
            writer = csv.DictWriter(buffer, fieldnames=list(self.history[0]))
            writer.writeheader()
            writer.writerows(self.history)
            write_text_atomic(self.out_dir / METRICS_NAME, buffer.getvalue())
            self._write_tensorboard()

    def _write_tensorboard(self) -> None:
        """The metric history as TensorBoard scalars under ``out_dir/tensorboard`` (``train/<metric>``).

        The first write of a process purges what earlier runs logged there and writes the whole
        history of the checkpoint, so after a resume TensorBoard shows exactly the CSV's rows."""
        if self._tensorboard is None:
            try:
                from torch.utils.tensorboard import SummaryWriter
            except ImportError:  # the package is optional at run time: the CSV has everything
                self._tensorboard = False
                print("note: tensorboard is not installed; metrics go to metrics.csv only")
                return
            self._tensorboard = SummaryWriter(str(self.out_dir / TENSORBOARD_DIR), purge_step=1, flush_secs=30)
            rows = self.history
        elif self._tensorboard is False:
            return
        else:
            rows = self.history[-1:]
        for row in rows:
            step = int(row["iteration"])
            for key, value in row.items():
                if key != "iteration":
                    self._tensorboard.add_scalar(f"train/{key}", float(value), step)
        self._tensorboard.flush()

    def close(self) -> None:
        """Close the TensorBoard writer (the files stay)."""
        if self._tensorboard:
            self._tensorboard.close()
        self._tensorboard = None

    # ---- training ----------------------------------------------------------------------------
    def finished(self) -> bool:
        c = self.config
        done = (c.iterations is not None and self.iteration >= c.iterations) or (
            c.minutes is not None and self.elapsed_s >= 60.0 * c.minutes
        )
        # every rank must stop at the same iteration, or the all-reduces would hang
        flag = torch.tensor(float(done), device=self.device)  # NCCL reduces device tensors only
        if distributed():
            dist.all_reduce(flag, op=dist.ReduceOp.MAX)
        return bool(flag.item())

    def collect(self, obs: dict, episode: dict[str, torch.Tensor]) -> tuple[dict, dict[str, float]]:
        """Fill the storage with one rollout; returns the last observation and rollout statistics."""
        storage, policy = self.storage, self.policy
        storage.clear()
        # statistics accumulate on the device: the rollout makes no host round trip per step
        zero = torch.zeros((), dtype=torch.float64, device=self.device)
        reward_sum, r_ic_sum, falls, ended = zero.clone(), zero.clone(), zero.clone(), zero.clone()
        length_sum = zero.clone()
        has_r_ic = True
        for _ in range(storage.steps):
            actor_obs = torch.cat(obs["agent"], dim=-1)
            critic_obs = obs["critic"]
            with torch.no_grad():
                distribution = policy.distribution(actor_obs)
                actions = distribution.sample()
                log_probs = distribution.log_prob(actions).sum(-1)
                values = policy.value(critic_obs)
            next_obs, reward, done, info = self.env.step(
                [a.clamp(-1.0, 1.0) for a in policy.split_actions(actions)]
            )
            time_out = info["time_out"]
            scaled = reward * self.ppo.config.reward_scale
            storage.add(
                actor_obs, critic_obs, actions, log_probs, values, scaled, done, time_out & done,
                distribution.mean, distribution.stddev,
            )
            reward_sum += reward.mean()
            has_r_ic = has_r_ic and "r_ic" in info
            if has_r_ic:
                r_ic_sum += info["r_ic"].mean()
            episode["length"] += 1
            falls += (done & ~time_out).sum()
            ended += done.sum()
            length_sum += torch.where(done, episode["length"], 0).sum()
            episode["length"].masked_fill_(done, 0)
            obs = next_obs
        with torch.no_grad():
            last_values = policy.value(obs["critic"])
        storage.compute_returns(last_values, self.ppo.config.gamma, self.ppo.config.lam)
        totals = torch.stack((reward_sum, r_ic_sum, falls, ended, length_sum)).tolist()
        reward_total, r_ic_total, falls, ended, length_total = totals
        if ended:
            self.last_episode_length = length_total / ended
        stats = {
            "mean_reward": reward_total / storage.steps,
            "r_ic": r_ic_total / storage.steps if has_r_ic else float("nan"),
            # episodes that ended in this rollout; the last such mean where none did (NaN before any)
            "episode_length": self.last_episode_length,
            "fall_fraction": falls / ended if ended else 0.0,
        }
        return obs, stats

    def learn(self, progress: bool = True, on_iteration: Callable[["OnPolicyRunner"], None] | None = None) -> list[dict[str, float]]:
        """Train until the configured iterations or minutes are reached; returns the metric history."""
        if not self.history:
            self.ppo.broadcast_parameters()
        obs = self.env.reset()
        # desynchronise the first episodes so that the worlds do not time out in lockstep
        stagger = getattr(self.env, "stagger_episodes", None)
        if stagger is not None:
            stagger()
        episode = {"length": torch.zeros(self.env.num_worlds, dtype=torch.long, device=self.device)}
        c = self.config
        bar_total = c.iterations if c.iterations is not None else int(60 * c.minutes) if c.minutes else None
        bar = tqdm(
            total=bar_total,
            initial=self.iteration if c.iterations is not None else int(self.elapsed_s),
            unit="it" if c.iterations is not None else "s",
            disable=not progress or rank() != 0,
            dynamic_ncols=True,
        )
        try:
            while not self.finished():
                start = time.perf_counter()
                obs, rollout_stats = self.collect(obs, episode)
                rollout_s = time.perf_counter() - start
                update_stats = self.ppo.update(self.storage, self.generator)
                # statistics change only between iterations, so each rollout and its update see one policy
                self.policy.update_normalizers(
                    self.storage.actor_obs.reshape(-1, self.storage.actor_obs.shape[-1]),
                    self.storage.critic_obs.reshape(-1, self.storage.critic_obs.shape[-1]),
                )
                iteration_s = time.perf_counter() - start
                steps = self.storage.steps * self.env.num_worlds * world_size()
                self.iteration += 1
                self.total_steps += steps
                self.elapsed_s += iteration_s
                # every rank's rollout and update statistics, averaged in one message
                stats = {**rollout_stats, **update_stats}
                merged = all_reduce_mean(torch.tensor(list(stats.values()), dtype=torch.float64, device=self.device))
                row = {
                    "iteration": self.iteration,
                    "total_steps": self.total_steps,
                    "elapsed_s": round(self.elapsed_s, 3),
                    "steps_per_s": steps / iteration_s,
                    "rollout_s": rollout_s,
                    **dict(zip(stats, merged.tolist())),
                }
                self.history.append(row)
                self.write_outputs()
                if on_iteration is not None:
                    on_iteration(self)
                if c.iterations is not None:
                    bar.update(1)
                else:
                    bar.update(max(0, min(int(self.elapsed_s), bar.total or 0) - bar.n))
                bar.set_postfix(
                    it=self.iteration,
                    sps=f"{row['steps_per_s']:.0f}",
                    rew=f"{row['mean_reward']:.3f}",
                    r_ic=f"{row['r_ic']:.3f}",
                    ep_len=f"{row['episode_length']:.0f}",
                )
        finally:
            bar.close()
            if self._tensorboard:
                self._tensorboard.flush()
        return self.history


@torch.no_grad()
def evaluate_episodes(
    env: Any,
    act: Callable[[dict], list[torch.Tensor]],
    episodes: int,
    max_steps: int | None = None,
    step: Callable[[list[torch.Tensor]], tuple] | None = None,
) -> dict[str, float]:
    """Run ``step(act(obs))`` (default ``env.step``) until ``episodes`` episodes have ended (over all
    worlds) or ``max_steps`` steps; mean r_ic and reward per step, fall fraction, mean episode length."""
    step = env.step if step is None else step
    obs = env.reset()
    length = torch.zeros(env.num_worlds, dtype=torch.long)
    r_ic_sum = reward_sum = 0.0
    step_count = 0
    lengths: list[int] = []
    falls = 0
    while len(lengths) < episodes and (max_steps is None or step_count < max_steps):
        obs, reward, done, info = step(act(obs))
        r_ic = info.get("r_ic", reward)
        r_ic_sum += r_ic.sum().item()
        reward_sum += reward.sum().item()
        step_count += env.num_worlds
        length += 1
        done = done.cpu()
        if done.any():
            lengths += length[done].tolist()
            falls += int((done & ~info["time_out"].cpu()).sum())
            length[done] = 0
    ended = max(len(lengths), 1)
    return {
        "r_ic_per_step": r_ic_sum / max(step_count, 1),
        "reward_per_step": reward_sum / max(step_count, 1),
        "episodes": len(lengths),
        "fall_fraction": falls / ended,
        "mean_episode_length": sum(lengths) / ended if lengths else float(length.float().mean()),
    }
