"""Low-level pretraining task: each character of a same-body pair tracks its own reference motion.

Wraps an ``InteractionEnv`` whose two agents share one embodiment and whose clip is the body's
motion library (e.g. the IK-retargeted demonstrations, ``reference_q [2, T, coords]``: character a
tracks person a). It presents the runner's env interface with, per character, the observation
``[own proprioception (proprio_dim), privileged reference (reference_dim)]``: the reference is the
future target joint positions (relative to the neutral pose) and the future reference root position
and heading in the character's heading frame, at ``future_frames`` ahead. The privileged part feeds
the encoder of ``PrivilegedImitationPolicy`` and is discarded with it after pretraining.

Reward per world: the mean over both characters of
``0.5 exp(-w_joint * mean_j (q_j - q_ref_j)^2) + 0.3 exp(-w_root * |root_xy - ref_root_xy|^2)
+ 0.2 mean_h exp(-|p_h - p_ref_h|^2 / s_hand^2)`` at the frame the env's reward used, where p_h is
hand h's planar offset from the root in the heading frame and height (``buddy_warp.rl.hands``) and
p_ref_h the retargeted demonstration's. The hand term pays for the hands where the partner needs
them, which a mean over every hinge's error barely notices for a body with many more hinges in its
legs and trunk than in its arms; its scale is wide enough that hands held at the neutral pose (a
humanoid's spread arms) still feel which way the reference is. (In a world that ends at this step
the env has already reset it, so that one reward reads the new episode's first state.)
"""

from __future__ import annotations

import torch

from buddy_warp.embodiments import ROOT_COORDS
from buddy_warp.env import InteractionEnv
from buddy_warp.quat import rotate_z, yaw_of
from buddy_warp.rl.hands import HandPoints, HandTargets


def proprioceptive_dims(env: InteractionEnv) -> tuple[int, int]:
    """Length of the own-body prefix of each agent's observation (``InteractionEnv.proprioceptive_dim``):
    root height (1), root rotation columns (6), root linear and angular velocity (6), joint positions
    and velocities (2 x joints) and, for a body with a gait generator, the stride's phase (2)."""
    return (env.proprioceptive_dim(0), env.proprioceptive_dim(1))


class MotionImitationTask:
    """Runner-compatible env: ``obs_dims``, ``action_dims``, ``critic_obs_dim``, ``reset``, ``step``.

    ``reference_q`` [2, T, coords]: each character's reference joint coordinates; ``reference_hands``
    [2, T, H, 3]: where the reference puts the hands of ``hands`` (``buddy_warp.rl.hands.reference_hand_points``)."""

    def __init__(
        self,
        env: InteractionEnv,
        reference_q: torch.Tensor,
        hands: HandTargets,
        reference_hands: torch.Tensor,
        future_frames: tuple[int, ...] = (1, 5, 10),
        w_joint: float = 4.0,
        w_root: float = 4.0,
        hand_scale: float = 0.5,
    ) -> None:
        if env.agent_names[0] != env.agent_names[1]:
            raise ValueError("the imitation task trains one body: both agents must share the embodiment")
        self.env = env
        self.num_worlds = env.num_worlds
        self.reference_q = reference_q.to(env.device, torch.float32)  # [2, T, coords]
        if self.reference_q.shape[1] != env.num_frames:
            raise ValueError(f"reference has {self.reference_q.shape[1]} frames, the clip {env.num_frames}")
        self.future = torch.as_tensor(future_frames, dtype=torch.int64, device=env.device)
        self.reference_hands = reference_hands.to(env.device, torch.float32)  # [2, T, H, 3]
        if self.reference_hands.shape[:3] != (2, env.num_frames, len(hands.bodies)):
            raise ValueError(f"reference hands {tuple(self.reference_hands.shape)}: expected (2, {env.num_frames}, "
                             f"{len(hands.bodies)}, 3)")
        self.hands = hands
        self.hand_points = HandPoints(env, hands)
        self.w_joint, self.w_root, self.hand_scale = w_joint, w_root, hand_scale
        self.proprio_dim = proprioceptive_dims(env)[0]
        self.reference_dim = len(future_frames) * (env.joint_dims[0] + 3 + 2)
        self.obs_dims = (self.proprio_dim + self.reference_dim,) * 2
        self.action_dims = env.action_dims
        self.critic_obs_dim = sum(self.obs_dims)
        self._position = env.position_driven(0)  # [A] 1 where the dof is position-driven
        self._neutral = env.neutral_joint_q(0)[ROOT_COORDS:]

    def _reference_joints(self, a: int, frames: torch.Tensor) -> torch.Tensor:
        """Target joint positions of character a at frames [W, F] -> [W, F, A] (0 for wheels)."""
        q = self.reference_q[a][frames]  # [W, F, coords]
        return (q[..., ROOT_COORDS:] - self._neutral) * self._position

    def _observe(self, obs: dict) -> dict:
        env = self.env
        frames = (env.frame.long()[:, None] + self.future).clamp_max(env.num_frames - 1)  # [W, F]
        out = []
        for a in range(2):
            agent_q = env.agent_joint_q(a)
            root_xy, root_yaw = agent_q[:, :2], yaw_of(agent_q[:, 3:7])
            ref = self.reference_q[a][frames]  # [W, F, coords]
            cos, sin = torch.cos(-root_yaw)[:, None], torch.sin(-root_yaw)[:, None]
            rel = torch.cat((ref[..., :2] - root_xy[:, None], ref[..., 2:3]), dim=-1)
            rel = rotate_z(rel, cos, sin)  # [W, F, 3] in the character's heading frame
            rel_yaw = yaw_of(ref[..., 3:7]) - root_yaw[:, None]
            privileged = torch.cat(
                (self._reference_joints(a, frames), rel, torch.cos(rel_yaw)[..., None], torch.sin(rel_yaw)[..., None]),
                dim=-1,
            )
            out.append(torch.cat((obs["agent"][a][:, : self.proprio_dim], privileged.flatten(1)), dim=1))
        return {"agent": out, "critic": torch.cat(out, dim=1)}

    def reset(self) -> dict:
        return self._observe(self.env.reset())

    def tracking_reward(self, frame: torch.Tensor) -> torch.Tensor:
        """Mean tracking reward of the two characters at reference ``frame`` [W] -> [W]."""
        rewards = []
        for a in range(2):
            q = self.env.agent_joint_q(a)
            ref = self.reference_q[a][frame.long()]  # [W, coords]
            joint_err = (((q[:, ROOT_COORDS:] - ref[:, ROOT_COORDS:]) * self._position) ** 2).mean(1)
            root_err = ((q[:, :2] - ref[:, :2]) ** 2).sum(1)
            hand_err = ((self.hand_points(a) - self.reference_hands[a][frame.long()]) ** 2).sum(-1)  # [W, H]
            rewards.append(
                0.5 * torch.exp(-self.w_joint * joint_err)
                + 0.3 * torch.exp(-self.w_root * root_err)
                + 0.2 * torch.exp(-hand_err / self.hand_scale**2).mean(1)
            )
        return 0.5 * (rewards[0] + rewards[1])

    def step(self, actions: list[torch.Tensor]):
        obs, _, done, info = self.env.step(actions)
        reward = self.tracking_reward(info["frame"])
        info = dict(info, tracking=reward)
        return self._observe(obs), reward, done, info


class FallTally:
    """Per-world bookkeeping of an evaluation's episode ends over ``steps`` policy steps: falls, time-outs
    and the step of each world's first fall."""

    def __init__(self, worlds: int, steps: int, device) -> None:
        self.steps = steps
        self.falls = torch.zeros(worlds, dtype=torch.long, device=device)
        self.time_outs = torch.zeros_like(self.falls)
        self.first_fall = torch.full((worlds,), steps, dtype=torch.long, device=device)

    def add(self, t: int, info: dict) -> None:
        """Count the episode ends of step ``t`` (the env's ``info``)."""
        fell = info["terminated"]
        self.first_fall = torch.where(fell & (self.first_fall == self.steps), torch.full_like(self.first_fall, t), self.first_fall)
        self.falls += fell.long()
        self.time_outs += info["time_out"].long()

    def summary(self, policy_dt: float) -> dict[str, int | float]:
        return {
            "worlds": int(self.falls.numel()),
            "steps": self.steps,
            "seconds": self.steps * policy_dt,
            "falls": int(self.falls.sum()),
            "time_outs": int(self.time_outs.sum()),
            "worlds_without_a_fall": int((self.falls == 0).sum()),
            "mean_time_to_first_fall_s": float(self.first_fall.float().mean()) * policy_dt,
        }


@torch.no_grad()
def evaluate_imitation(task: MotionImitationTask, policy, steps: int) -> dict[str, int | float]:
    """Play ``policy``'s mean action (deterministic) for ``steps`` policy steps in every world of
    ``task``, from a reset, episodes restarting as in training (a fall ends one, the clip's end or the
    episode cap times it out). Returns the worlds and steps played, the episodes that ended in a fall
    and by time-out, the worlds that never fell, the mean time to a world's first fall (s, a world
    that never fell counted at the whole playback) and the mean tracking reward per step."""
    obs = task.reset()
    tally = FallTally(task.num_worlds, steps, task.env.device)
    tracking = torch.zeros(task.num_worlds, device=task.env.device)
    for t in range(steps):
        actions = policy.act(torch.cat(obs["agent"], dim=1), deterministic=True)
        obs, reward, done, info = task.step(policy.split_actions(actions))
        tracking += reward
        tally.add(t, info)
    return {**tally.summary(task.env.policy_dt), "mean_tracking_reward": float(tracking.mean()) / steps}
