"""The baselines a learned policy is judged against, as controllers of an ``InteractionEnv``: the
zero action (every joint held at its neutral target, wheels still) and the IK-retargeting baseline
(each agent's PD controllers track its person's motion retargeted by
``buddy_warp.retarget.ik_retarget``, through the same physics as the policy).

A controller is a pair ``(act, step)``: ``step(act(obs))`` advances every world one policy step and
returns what ``env.step`` returns, so ``buddy_warp.rl.evaluate_episodes(env, act, episodes,
step=step)`` scores it like a policy.

    trajectories = ik_trajectories(env.eig.clip, env.embodiments)
    act, step = ik_controller(env, trajectories)
    scores = evaluate_episodes(env, act, 16, step=step)
    played = play_trajectories(env, trajectories, start_frame=0)   # one episode from one frame
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
import torch

from buddy_warp.clip import InteractionClip
from buddy_warp.embodiments import ROOT_COORDS, Embodiment
from buddy_warp.env import InteractionEnv, Obs
from buddy_warp.errors import BuddyError
from buddy_warp.quat import yaw_of
from buddy_warp.retarget import fill_wheel_angles, ik_retarget, separate_pair

#: (act(obs) -> per-agent commands, step(commands) -> env.step's (obs, reward, done, info))
Controller = tuple[Callable[[Obs], list[torch.Tensor]], Callable[[list[torch.Tensor]], tuple]]


def ik_trajectories(clip: InteractionClip, embodiments: Sequence[Embodiment]) -> list[np.ndarray]:
    """Agent a's joint coordinates following person a of ``clip``: float32 [T, coords_a] each, free
    root first, at the clip's frames (``buddy_warp.retarget.ik_retarget``), the two roots moved apart
    in the frames where the bodies would stand inside each other (``retarget.separate_pair``, as the
    environment's resets do)."""
    q = [torch.tensor(np.asarray(ik_retarget(clip, person, embodiments[person]), dtype=np.float64)) for person in range(2)]
    xy = separate_pair(torch.stack([t[:, 0:2] for t in q], 1), torch.stack([yaw_of(t[:, 3:7]) for t in q], 1),
                       tuple(torch.as_tensor(e.neutral.footprint) for e in embodiments))
    out = []
    for a, t in enumerate(q):
        t[:, 0:2] = xy[:, a]
        out.append(t.numpy())
        fill_wheel_angles(out[-1], embodiments[a])
    return [t.astype(np.float32) for t in out]


def _trajectory_tensors(env: InteractionEnv, trajectories: Sequence) -> list[torch.Tensor]:
    """The two trajectories as float32 tensors on the env's device, checked to be [T, coords_a]."""
    if len(trajectories) != 2:
        raise BuddyError(f"need one trajectory per agent (2), got {len(trajectories)}")
    traj = [torch.as_tensor(t, dtype=torch.float32, device=env.device) for t in trajectories]
    for a, t in enumerate(traj):
        if t.ndim != 2 or t.shape[0] != env.num_frames or t.shape[1] != env.slots[a].coord_count:
            raise BuddyError(
                f"trajectory of agent {a} must be [{env.num_frames}, {env.slots[a].coord_count}], got {list(t.shape)}"
            )
    return traj


def policy_controller(env: InteractionEnv, policy) -> Controller:
    """A trained hierarchy's mean actions (``HierarchicalActorCritic``), clamped to the action range."""

    def act(obs: Obs) -> list[torch.Tensor]:
        mean = policy.act(torch.cat(obs["agent"], dim=-1), deterministic=True)
        return [a.clamp(-1.0, 1.0) for a in policy.split_actions(mean)]

    return act, env.step


def zero_controller(env: InteractionEnv) -> Controller:
    """The zero action: every position-driven joint targets its neutral angle, every wheel stands."""
    zeros = [torch.zeros(env.num_worlds, n, device=env.device) for n in env.action_dims]
    return (lambda obs: zeros), env.step


def ik_controller(env: InteractionEnv, trajectories: Sequence) -> Controller:
    """PD tracking of one joint trajectory per agent ([T, coords_a] each at the demonstration's
    frames, e.g. ``ik_trajectories``): each world's step targets the trajectory's pose at the
    reference frame the step ends at (the frame its reward reads), through ``env.step_targets``.

    A velocity-driven dof (a wheel) tracks the trajectory's angle relative to where the episode
    started: a world that starts at a random frame in the neutral pose has its wheels at the
    neutral angle, not at the angle the trajectory has accumulated by then, and chasing that angle
    would drive the body away. The offset is taken at each episode's first step."""
    traj = _trajectory_tensors(env, trajectories)
    wheels = [env.position_driven(a) == 0 for a in range(2)]  # [A] bool over each agent's actuated coords
    offsets = [torch.zeros(env.num_worlds, int(w.shape[0]), device=env.device) for w in wheels]

    def targets(obs: Obs) -> list[torch.Tensor]:
        now, frame = env.frame.long(), env.frame_after(env.steps + 1).long()
        started = (env.steps == 0)[:, None]
        out = []
        for a in range(2):
            joints = env.agent_joint_q(a)[:, ROOT_COORDS:]
            offsets[a] = torch.where(started, joints - traj[a][now, ROOT_COORDS:], offsets[a])
            target = traj[a][frame].clone()
            target[:, ROOT_COORDS:] = torch.where(wheels[a], target[:, ROOT_COORDS:] + offsets[a], target[:, ROOT_COORDS:])
            out.append(target)
        return out

    return targets, env.step_targets


def play_trajectories(env: InteractionEnv, trajectories: Sequence, start_frame: int = 0) -> dict[str, torch.Tensor]:
    """One episode of ``ik_controller`` with every world started at ``start_frame`` in the
    trajectories' pose (``episode_seconds`` or the rest of the clip). Returns "r_ic" [S, W] (0 once a
    world has fallen), "alive" [S, W] bool (no termination yet) and "frame" [S] (world 0's
    reference frame): the kinematic-retargeting baseline's interaction reward, step by step."""
    traj = _trajectory_tensors(env, trajectories)
    obs = env.reset_to(start_frame, (traj[0][start_frame], traj[1][start_frame]))
    act, step = ik_controller(env, traj)
    alive = torch.ones(env.num_worlds, dtype=torch.bool, device=env.device)
    rewards, alives, frames = [], [], []
    for _ in range(int(env.episode_length[0])):
        obs, _, _, info = step(act(obs))
        alive = alive & ~info["terminated"]
        rewards.append(torch.where(alive, info["r_ic"], torch.zeros_like(info["r_ic"])))
        alives.append(alive.clone())
        frames.append(info["frame"][0])
    return {"r_ic": torch.stack(rewards), "alive": torch.stack(alives), "frame": torch.stack(frames)}
