"""A warm start for the commands pretraining: play held random actions, relabel each with the motion
it produced, and fit the policy to them before PPO.

PPO from a fresh policy has to discover, from a reward, which of its actions moves the root where
its command says; on a CPU budget the go2ar's does not (docs/results.md). Yet the
mapping can be read off the simulation: let each world hold a random action for a few strides, see
the velocity, turning rate and hand points it produced, and that action *is* a correct answer to
the command equal to them (hindsight relabelling, the supervised half of goal-conditioned RL).
Fitting the policy's mean to those answers, through the privileged encoder as PPO trains it, gives
PPO a start that already follows its commands roughly.

A segment's action is drawn per column: a gait generator's amplitudes (``buddy_warp.gait``) from
``HindsightConfig.amplitudes``, the joints of the gait's legs at 0 (the generator moves them),
every other joint (an arm, a wheel) uniform in ``[-joint_range, joint_range]``. Its label is the
mean, over its strides after the first ``settle`` (the amplitudes latch at a stride's start, and
the body needs a stride or two to change its pace), of the heading-frame planar velocity, the
turning rate and each hand point, in the command's layout (``CommandTrackingTask.command``). Segments that see an
episode end are dropped. A stride is ``commands.stride_steps``'s (a third of a second for a body
without a gait generator).

Only each segment's first observation is a sample. Later ones would show the held action in the
body's own posture (the arm where that action put it, the legs in its trot), and a policy fitted to
them learns to read its action off its posture rather than off its command: played, it holds
whatever it happens to be doing. The first observation shows the segment before, drawn
independently.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import torch

from buddy_warp.errors import BuddyError
from buddy_warp.gait import GAIT_COLUMNS, gait_joints
from buddy_warp.rl.commands import CommandTrackingTask, own_motion, stride_steps
from buddy_warp.rl.modules import PrivilegedImitationPolicy


@dataclass(frozen=True)
class HindsightConfig:
    """The warm start's play and fit (see the module docstring)."""

    segments: int = 12  # per world and character
    strides: int = 4  # per segment
    settle: int = 2  # of its strides before the label: the body changes its pace over a stride or two
    joint_range: float = 0.5
    # per gait column (GAIT_COLUMNS): uniform (low, high); each column is 0 instead with p_zero
    amplitudes: tuple[tuple[float, float], ...] = ((-1.0, 1.0), (-0.5, 0.5), (-0.5, 0.5), (0.5, 1.0))
    p_zero: float = 0.3
    # few passes: the actions are noisy answers to their labels, and a longer fit learns the noise
    epochs: int = 30
    batch: int = 1024
    learning_rate: float = 1e-3


@dataclass
class HindsightData:
    """Relabelled play: per sample, a character's own observation at its segment's start, the command
    its held action answers, and that action."""

    obs: torch.Tensor  # [N, proprio_dim]
    command: torch.Tensor  # [N, command_dim]
    action: torch.Tensor  # [N, action_dim]
    segments: int  # segments played (both characters)


def segment_actions(task: CommandTrackingTask, a: int, config: HindsightConfig, generator: torch.Generator) -> torch.Tensor:
    """A random held action [W, action_dims[a]] of character a per world (module docstring)."""
    env = task.env
    W, dev = task.num_worlds, env.device
    joints = (torch.rand(W, env.joint_dims[a], generator=generator, device=dev) * 2.0 - 1.0) * config.joint_range
    gait = env.gaits[a]
    if gait is None:
        return joints
    hips, abductions, knees, _, _ = gait_joints(env.embodiments[a])
    joints[:, hips + abductions + knees] = 0.0
    if len(config.amplitudes) != len(GAIT_COLUMNS):
        raise BuddyError(f"HindsightConfig.amplitudes: one range per gait column ({', '.join(GAIT_COLUMNS)})")
    low, high = (torch.tensor(v, device=dev) for v in zip(*config.amplitudes))
    amplitudes = low + (high - low) * torch.rand(W, gait.dims, generator=generator, device=dev)
    amplitudes *= torch.rand(W, gait.dims, generator=generator, device=dev) >= config.p_zero
    return torch.cat((joints, amplitudes), dim=1)


@torch.no_grad()
def collect(
    task: CommandTrackingTask, config: HindsightConfig, seed: int = 0, progress: Callable[[int], None] | None = None
) -> HindsightData:
    """Play ``config.segments`` held random actions per world from a reset of ``task`` and relabel
    them (module docstring). ``progress``: called with the segment count done after each."""
    env = task.env
    W, dev = task.num_worlds, env.device
    if env.agent_names[0] != env.agent_names[1]:
        raise BuddyError("the hindsight warm start trains one body: both agents must share the embodiment")
    if config.segments < 1 or not 0 <= config.settle < config.strides:
        raise BuddyError(f"HindsightConfig: {config.segments} segments of {config.strides} strides, {config.settle} to settle; "
                         "a segment needs at least one stride to label")  # fmt: skip
    stride = stride_steps(env)
    settle, steps = stride * config.settle, stride * config.strides
    rng = torch.Generator(device=dev).manual_seed(seed)
    obs = task.reset()
    n_hands = len(task.hands.bodies)
    kept_obs, kept_command, kept_action = [], [], []
    for segment in range(config.segments):
        actions = [segment_actions(task, a, config, rng) for a in range(2)]
        first = [obs["agent"][a][:, : task.proprio_dim].clone() for a in range(2)]
        label = [torch.zeros(W, task.command_dim, device=dev) for _ in range(2)]
        ended = torch.zeros(W, dtype=torch.bool, device=dev)
        for t in range(steps):
            obs, _, done, _ = task.step(actions)
            ended |= done
            if t >= settle:
                for a in range(2):
                    label[a] += torch.cat((own_motion(obs["agent"][a]), task.hand_positions(a).reshape(W, 3 * n_hands)), dim=1)
        good = ~ended
        for a in range(2):
            kept_obs.append(first[a][good])
            kept_command.append(label[a][good] / (steps - settle))
            kept_action.append(actions[a][good])
        if progress is not None:
            progress(segment + 1)
    data = HindsightData(torch.cat(kept_obs), torch.cat(kept_command), torch.cat(kept_action), 2 * W * config.segments)
    if not data.obs.shape[0]:
        raise BuddyError(f"{env.agent_names[0]}: every hindsight segment ended an episode (the body falls under held random actions)")
    return data


def fit(policy: PrivilegedImitationPolicy, data: HindsightData, config: HindsightConfig, seed: int = 0) -> list[float]:
    """Merge the data's observations and commands into the policy's normalizers, then fit its mean
    action (encoder and low level) to the data's actions by mean squared error with Adam for
    ``config.epochs`` passes of minibatches of ``config.batch``. Returns the loss per epoch."""
    policy.low.obs_normalizer.update(data.obs)
    policy.reference_normalizer.update(data.command)
    parameters = list(policy.encoder.parameters()) + [p for n, p in policy.low.named_parameters() if n != "log_std"]
    optimiser = torch.optim.Adam(parameters, lr=config.learning_rate)
    rng = torch.Generator(device=data.obs.device).manual_seed(seed)
    n = data.obs.shape[0]
    losses = []
    for _ in range(config.epochs):
        order = torch.randperm(n, generator=rng, device=data.obs.device)
        total = 0.0
        for start in range(0, n, config.batch):
            idx = order[start : start + config.batch]
            loss = ((policy.character_mean(data.obs[idx], data.command[idx]) - data.action[idx]) ** 2).mean()
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
            total += float(loss.detach()) * idx.numel()
        losses.append(total / n)
    if not all(math.isfinite(v) for v in losses):
        raise BuddyError("hindsight warm start: the fit diverged (a non-finite loss)")
    return losses


def warm_start(
    task: CommandTrackingTask, policy: PrivilegedImitationPolicy, config: HindsightConfig | None = None, seed: int = 0,
    progress: bool = False,
) -> dict[str, float | int]:
    """``collect`` then ``fit`` (``progress``: a bar over the segments played). Returns the figures of
    the warm start: samples kept of segments played, and the fit's first and last epoch losses."""
    config = config or HindsightConfig()
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=config.segments, desc="hindsight play", unit="segment", leave=False)
    try:
        data = collect(task, config, seed, None if bar is None else lambda k: bar.update(k - bar.n))
    finally:
        if bar is not None:
            bar.close()
    losses = fit(policy, data, config, seed)
    return {"samples": int(data.obs.shape[0]), "segments": data.segments, "first_loss": losses[0], "last_loss": losses[-1]}
