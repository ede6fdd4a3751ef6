"""Low-level pretraining task: each character of a same-body pair follows commands drawn from the
body's retargeted demonstrations: a root velocity and turning rate in its heading frame, and a
target for each hand.

The commands come from the IK retargeting's targets (``retarget.retarget_targets``: the
demonstrator's root and wrists scaled to the body) of the motion library, frame by frame: the root's
planar velocity and yaw rate over ``horizon`` frames, in the reference heading frame, and each
distinct hand body's target (the mean of the wrists it stands for: the go2ar's and the Stretch's
single gripper stand for both) as planar offset from the root in the heading frame and height above
the floor. Each episode adds its own Gaussian offset (``CommandNoise``), so the low level learns a
neighbourhood of the demonstrated commands rather than their replay. The interactions need exactly
these skills: walk or drive where the partner is, turn with them, put the hand where the contact is.

Observation per character: ``[own proprioception (proprio_dim), command (command_dim)]``; the command
feeds the privileged encoder of ``PrivilegedImitationPolicy``, which is discarded after pretraining,
so the latent space is what the transfer's high level steers.

Reward per world, the mean over both characters of
``w_velocity exp(-|v_xy - c_v|^2 / s_v^2) + w_yaw exp(-(w_z - c_w)^2 / s_w^2)
+ mean_h (w_hand exp(-|p_h - c_h|^2 / s_h^2) + w_reach exp(-|p_h - c_h|^2 / s_r^2)) + w_upright max(0, z_z)
- w_action_rate mean((a_t - a_{t-1})^2) + [|c_v| > v_air] (w_air sum_f [touchdown_f] (t_air,f - t_target)
+ w_gait g)``,
where z_z is the vertical component of the root's up axis. The hand is paid at two scales: the
fine one (s_h, about a gripper's size) says where the target is only within a few of its widths, and
the targets the motion library draws start half a metre or more from where a standing body holds its
hand, where exp(-d^2 / s_h^2) and its gradient vanish; the coarse one (s_r, about an arm's reach)
leads the hand there from anywhere in reach. The last term, for a body with feet,
pays each foot at the step it touches down for the time it was in the air beyond ``t_target``
(and charges a shorter swing), while the command asks for motion: without it, shuffling or
standing earns the velocity terms' partial credit, and the swing of a walking gait is rare under
random exploration. A foot touches the floor when its end-effector vertex is lower than in the
neutral pose standing, plus ``contact_margin``. For a body that declares a gait (``Embodiment.gait``:
groups of feet that step together, in turn), g = (mean_G [the feet of G all touch or none does] +
[not every group in the same state]) / 2 rewards it: 1 for a trot of the go2ar's diagonals, 1/2 for
standing or pronking. A body that acts through a gait generator (``buddy_warp.gait``) has no
air-time term: its strides are the generator's, whose swings last half a stride (1/6 s at 3 Hz),
shorter than the target that pays a free gait's; the gait term stays (the trot's contacts as the
generator intends them). Falls end the episode (the env's termination),
which forfeits the reward still to come.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from buddy_warp.clip import InteractionClip
from buddy_warp.env import ROOT_ANGULAR_VELOCITY, ROOT_LINEAR_VELOCITY, ROOT_Z_AXIS, InteractionEnv
from buddy_warp.quat import quat_rotate, rotate_z, yaw_of
from buddy_warp.retarget import retarget_targets
from buddy_warp.rl.hands import HandPoints, HandTargets, hand_targets, reference_hand_points
from buddy_warp.rl.imitation import FallTally, proprioceptive_dims

# the observation columns the command reward reads, all in the heading frame
UP_Z = ROOT_Z_AXIS.start + 2
PLANAR_VELOCITY = slice(ROOT_LINEAR_VELOCITY.start, ROOT_LINEAR_VELOCITY.start + 2)
YAW_RATE = ROOT_ANGULAR_VELOCITY.start + 2


@dataclass(frozen=True)
class CommandNoise:
    """Standard deviations of the per-episode command offsets: planar velocity (m/s), yaw rate
    (rad/s), hand target (m)."""

    velocity: float = 0.15
    yaw_rate: float = 0.3
    hand: float = 0.05


@dataclass(frozen=True)
class CommandReward:
    """Weights and scales of the tracking reward (see the module docstring)."""

    w_velocity: float = 0.4
    w_yaw: float = 0.2
    w_hand: float = 0.2
    w_reach: float = 0.15
    w_upright: float = 0.1
    w_action_rate: float = 0.05
    w_air: float = 0.5
    w_gait: float = 0.2
    velocity_scale: float = 0.3  # m/s
    yaw_scale: float = 0.6  # rad/s
    hand_scale: float = 0.12  # m
    reach_scale: float = 0.4  # m
    air_target: float = 0.3  # s
    air_command_speed: float = 0.1  # m/s
    contact_margin: float = 0.02  # m


class FootContacts:
    """The feet of each character of ``env`` (its body's end effectors of role ``"foot"``): whether
    each touches the floor, and how long each has been in the air."""

    def __init__(self, env: InteractionEnv, margin: float) -> None:
        self.env = env
        body = env.embodiments[0]
        feet = [body.vertex(e.vertex) for e in body.end_effectors if e.role == "foot"]
        self.count = len(feet)
        standing = [body.neutral.vertex_positions[v.name][2] - body.neutral.lowest for v in feet]
        self._threshold = torch.tensor([h + margin for h in standing], device=env.device)  # [F]
        self._offsets = torch.tensor([v.offset for v in feet], dtype=torch.float32, device=env.device).reshape(-1, 3)
        self._bodies = [torch.tensor([slot.body_offset + body.body_index(v.body) for v in feet], device=env.device,
                                     dtype=torch.long) for slot in env.slots]  # fmt: skip
        self.air = torch.zeros(2, env.num_worlds, self.count, device=env.device)  # s
        self.touching = torch.ones(2, env.num_worlds, self.count, dtype=torch.bool, device=env.device)
        names = [e.vertex for e in body.end_effectors if e.role == "foot"]
        self.gait = []
        for group in body.gait or ():
            unknown = [f for f in group if f not in names]
            if unknown:
                raise ValueError(f"{body.name}: gait foot {unknown[0]!r} is not one of its feet ({', '.join(names)})")
            self.gait.append([names.index(f) for f in group])

    def heights(self, a: int) -> torch.Tensor:
        """Character a's feet's heights above the floor [W, F] (their vertices' z)."""
        feet = self.env.body_q[:, self._bodies[a]]  # [W, F, 7]
        return (feet[..., :3] + quat_rotate(feet[..., 3:7], self._offsets.expand_as(feet[..., :3])))[..., 2]

    def touchdowns(self, a: int, dt: float, target: float) -> torch.Tensor:
        """Advance character a's air times by one step of ``dt`` s and return, per world [W], the sum
        over its feet that touch down at this step of (air time, this step included, - ``target``);
        a foot on the floor has no air time."""
        touching = self.heights(a) < self._threshold
        self.touching[a] = touching
        air = self.air[a]
        landing = touching & (air > 0)
        air.add_(dt)
        paid = ((air - target) * landing).sum(1)
        air.masked_fill_(touching, 0.0)
        return paid

    def gait_score(self, a: int) -> torch.Tensor:
        """How far character a's feet, as ``touchdowns`` last saw them, keep the body's gait, per world
        [W] in [0, 1] (the module docstring's g); zero for a body without a gait."""
        if not self.gait:
            return torch.zeros(self.env.num_worlds, device=self.env.device)
        touching = self.touching[a].float()
        groups = [touching[:, g] for g in self.gait]
        unison = torch.stack([(t.amin(1) == t.amax(1)).float() for t in groups]).mean(0)
        first = torch.stack([t[:, 0] for t in groups])  # [G, W]
        alternate = (first.amin(0) != first.amax(0)).float()
        return 0.5 * (unison + alternate)

    def clear(self, mask: torch.Tensor) -> None:
        """No air time in the worlds of ``mask`` [W] (a new episode): every foot on the floor."""
        self.air.masked_fill_(mask[None, :, None], 0.0)
        self.touching.masked_fill_(mask[None, :, None], True)


def library_commands(clip: InteractionClip, person: int, agent: str, horizon: int = 10) -> tuple[np.ndarray, HandTargets]:
    """Commands of ``person`` of ``clip`` for body ``agent``, per frame: ``[T, 3 + 3 H]`` float64 of
    (v_x, v_y, yaw rate, then per hand: x, y in the heading frame relative to the root, height), the
    velocities differenced over ``horizon`` frames ahead (fewer at the clip's end; the last frame
    repeats the one before), and the hands they are for."""
    targets = retarget_targets(clip, person, agent)
    hands = hand_targets(targets)
    root = targets.points[:, 0]  # [T, 3]
    yaw = yaw_of(targets.root_rotation)  # [T]
    T = root.shape[0]
    if T < 2:
        raise ValueError(f"{clip.source}: commands need at least 2 frames")
    origin = np.minimum(np.arange(T), T - 2)  # the last frame repeats the one before
    ahead = np.minimum(origin + horizon, T - 1)
    dt = (ahead - origin) / clip.fps
    velocity = (root[ahead, :2] - root[origin, :2]) / dt[:, None]
    turn = np.angle(np.exp(1j * (yaw[ahead] - yaw[origin]))) / dt
    cos, sin = np.cos(-yaw), np.sin(-yaw)
    velocity = rotate_z(velocity, cos, sin)
    hand_points = reference_hand_points(targets, hands)  # [T, H, 3]
    columns = [velocity, turn[:, None], hand_points.reshape(T, -1)]
    return np.concatenate(columns, axis=1), hands


class CommandTrackingTask:
    """Runner-compatible env (``obs_dims``, ``action_dims``, ``critic_obs_dim``, ``reset``, ``step``)
    over an ``InteractionEnv`` of one body twice whose clip is the motion library, ``clips`` joined
    end to end: character a follows the commands of person a (see the module docstring). In a world
    that ends at a step the env has already reset it, so that one reward reads the new episode's
    first state."""

    def __init__(
        self,
        env: InteractionEnv,
        clips: list[InteractionClip],
        noise: CommandNoise | None = None,
        reward: CommandReward | None = None,
        seed: int = 0,
    ) -> None:
        if env.agent_names[0] != env.agent_names[1]:
            raise ValueError("the command task trains one body: both agents must share the embodiment")
        frames = sum(c.num_frames for c in clips)
        if frames != env.num_frames:
            raise ValueError(f"the library's clips have {frames} frames, the env's clip {env.num_frames}")
        self.env = env
        self.num_worlds = env.num_worlds
        self.noise, self.weights = noise or CommandNoise(), reward or CommandReward()
        agent = env.agent_names[0]
        # each clip on its own, so no command differences across the junction of two clips
        parts = [[library_commands(clip, a, agent) for clip in clips] for a in range(2)]
        self.hands = parts[0][0][1]
        commands = np.stack([np.concatenate([c for c, _ in person]) for person in parts])  # [2, T, C]
        self.commands = torch.as_tensor(commands, dtype=torch.float32, device=env.device)
        self.command_dim = self.commands.shape[-1]
        self.proprio_dim = proprioceptive_dims(env)[0]
        self.obs_dims = (self.proprio_dim + self.command_dim,) * 2
        self.action_dims = env.action_dims
        self.critic_obs_dim = sum(self.obs_dims)
        self.reference_dim = self.command_dim
        n_hands = len(self.hands.bodies)
        scales = [self.noise.velocity] * 2 + [self.noise.yaw_rate] + [self.noise.hand] * (3 * n_hands)
        self._noise_scale = torch.tensor(scales, device=env.device)
        self._generator = torch.Generator(device=env.device).manual_seed(seed)
        self._offsets = torch.zeros(2, env.num_worlds, self.command_dim, device=env.device)
        self._previous = [torch.zeros(env.num_worlds, d, device=env.device) for d in env.action_dims]
        self.hand_positions = HandPoints(env, self.hands)
        self.feet = FootContacts(env, self.weights.contact_margin)

    def _redraw(self, mask: torch.Tensor) -> None:
        """New per-episode command offsets and no previous action in the worlds of ``mask`` [W]."""
        fresh = torch.randn(self._offsets.shape, generator=self._generator, device=self.env.device) * self._noise_scale
        self._offsets = torch.where(mask[None, :, None], fresh, self._offsets)
        for prev in self._previous:
            prev.masked_fill_(mask[:, None], 0.0)

    def rest_command(self) -> torch.Tensor:
        """[command_dim] standing still: no velocity, no turning, the hands at the library's mean
        targets (both persons', every frame)."""
        rest = self.commands.mean(dim=(0, 1))
        rest[:3] = 0.0
        return rest

    def command(self, a: int, frame: torch.Tensor) -> torch.Tensor:
        """Character a's command at reference ``frame`` [W] -> [W, command_dim] (offsets included)."""
        return self.commands[a][frame.long()] + self._offsets[a]

    def _observe(self, obs: dict) -> dict:
        frame = self.env.frame
        out = [torch.cat((obs["agent"][a][:, : self.proprio_dim], self.command(a, frame)), dim=1) for a in range(2)]
        return {"agent": out, "critic": torch.cat(out, dim=1)}

    def reset(self) -> dict:
        obs = self.env.reset()
        everywhere = torch.ones(self.num_worlds, dtype=torch.bool, device=self.env.device)
        self._redraw(everywhere)
        self.feet.clear(everywhere)
        return self._observe(obs)

    def tracking_reward(self, obs: dict, frame: torch.Tensor, actions: list[torch.Tensor]) -> torch.Tensor:
        """Mean reward of the two characters for the state ``obs`` (the env's) at reference ``frame`` [W]
        after ``actions`` -> [W]. Advances the feet's air times: once per step."""
        w = self.weights
        total = torch.zeros(self.num_worlds, device=self.env.device)
        for a in range(2):
            own = obs["agent"][a]
            cmd = self.command(a, frame)
            velocity_err = ((own[:, PLANAR_VELOCITY] - cmd[:, :2]) ** 2).sum(1)
            yaw_err = (own[:, YAW_RATE] - cmd[:, 2]) ** 2
            hand_err = ((self.hand_positions(a) - cmd[:, 3:].reshape(self.num_worlds, -1, 3)) ** 2).sum(-1)
            rate = ((actions[a].clamp(-1.0, 1.0) - self._previous[a]) ** 2).mean(1)
            total += (
                w.w_velocity * torch.exp(-velocity_err / w.velocity_scale**2)
                + w.w_yaw * torch.exp(-yaw_err / w.yaw_scale**2)
                + (w.w_hand * torch.exp(-hand_err / w.hand_scale**2) + w.w_reach * torch.exp(-hand_err / w.reach_scale**2)).mean(1)
                + w.w_upright * own[:, UP_Z].clamp_min(0.0)
                - w.w_action_rate * rate
            )
            if self.feet.count:
                moving = (cmd[:, :2] ** 2).sum(1) > w.air_command_speed**2
                air = self.feet.touchdowns(a, self.env.policy_dt, w.air_target)  # advances the contacts too
                if self.env.gaits[a] is None:
                    total += w.w_air * air * moving
                total += w.w_gait * self.feet.gait_score(a) * moving
        return 0.5 * total

    def step(self, actions: list[torch.Tensor]):
        obs, _, done, info = self.env.step(actions)
        # a world the env has reset starts its feet on the floor, not in a swing of the last episode
        self.feet.clear(done)
        reward = self.tracking_reward(obs, info["frame"], actions)
        for prev, act in zip(self._previous, actions):
            prev.copy_(act.clamp(-1.0, 1.0))
        self._redraw(done)
        info = dict(info, tracking=reward)
        return self._observe(obs), reward, done, info


@torch.no_grad()
def evaluate_commands(task: CommandTrackingTask, policy, steps: int) -> dict[str, int | float | None]:
    """Play ``policy``'s mean action (or, with ``policy`` None, the zero action: the neutral pose
    held) for ``steps`` policy steps in every world of ``task`` from a reset, episodes restarting as
    in training. Returns ``FallTally``'s figures, the mean tracking reward per step and, over the
    characters and the steps that did not end an episode, the means of: the planar speed and the
    commanded one (m/s), the planar velocity error and the turning-rate error (their norms, m/s and
    rad/s), the hand targets' distance (m) and, for a body with a gait, its score (``gait_score``, 1
    for the gait kept, 1/2 for standing). Then the same two errors of the motion over whole strides
    (``stride_velocity_error_m_s``, ``stride_yaw_rate_error_rad_s``): per character, the mean velocity
    and turning rate over consecutive windows of one stride (``stride_steps``) against the mean
    command over the same window, windows cut by an episode end dropped. A trot sways and yaws
    within each stride, so its step-by-step errors stay large where it goes and turns as commanded;
    a stride's mean is where a person sees it go. A figure with no step (window) to average is None."""
    env = task.env
    obs = task.reset()
    tally = FallTally(task.num_worlds, steps, env.device)
    tracking = torch.zeros(task.num_worlds, device=env.device)
    names = ("speed_m_s", "commanded_speed_m_s", "velocity_error_m_s", "yaw_rate_error_rad_s", "hand_error_m", "gait_score")
    sums = torch.zeros(len(names), dtype=torch.float64, device=env.device)
    counted = 0
    zero = [torch.zeros(task.num_worlds, d, device=env.device) for d in task.action_dims]
    window = stride_steps(env)
    motion = torch.zeros(2, task.num_worlds, 2, 3, device=env.device)  # per character: sums of (v_x, v_y, w_z) and of its command
    in_window = torch.zeros(task.num_worlds, dtype=torch.long, device=env.device)
    stride_sums = torch.zeros(2, dtype=torch.float64, device=env.device)
    strides = 0
    for t in range(steps):
        if policy is None:
            actions = zero
        else:
            actions = policy.split_actions(policy.act(torch.cat(obs["agent"], dim=1), deterministic=True))
        obs, reward, done, info = task.step(actions)
        tracking += reward
        tally.add(t, info)
        kept = ~done  # a world reset at this step shows its next episode's first state
        for a in range(2):
            own = obs["agent"][a][kept]
            command = task.command(a, info["frame"])
            cmd = command[kept]
            hands = task.hand_positions(a)[kept] - cmd[:, 3:].reshape(-1, len(task.hands.bodies), 3)
            columns = (
                own[:, PLANAR_VELOCITY].norm(dim=1),
                cmd[:, :2].norm(dim=1),
                (own[:, PLANAR_VELOCITY] - cmd[:, :2]).norm(dim=1),
                (own[:, YAW_RATE] - cmd[:, 2]).abs(),
                hands.norm(dim=-1).mean(1),
                task.feet.gait_score(a)[kept],
            )
            sums += torch.stack([c.double().sum() for c in columns])
            motion[a] += torch.stack((own_motion(obs["agent"][a]), command[:, :3]), dim=1)
        counted += 2 * int(kept.sum())
        in_window = torch.where(kept, in_window + 1, 0)
        motion *= kept[None, :, None, None]  # an episode end cuts its world's window
        closed = in_window == window
        if bool(closed.any()):
            mean = motion[:, closed] / window  # [2, n, 2, 3]
            error = mean[:, :, 0] - mean[:, :, 1]
            stride_sums += torch.stack((error[..., :2].norm(dim=-1).double().sum(), error[..., 2].abs().double().sum()))
            strides += 2 * int(closed.sum())
            motion[:, closed] = 0.0
            in_window = torch.where(closed, 0, in_window)
    means = (sums / counted).tolist() if counted else [None] * len(names)
    if not task.feet.gait:
        means[-1] = None
    stride_means = (stride_sums / strides).tolist() if strides else [None, None]
    return {**tally.summary(env.policy_dt), "mean_tracking_reward": float(tracking.mean()) / steps, **dict(zip(names, means)),
            "stride_steps": window, **dict(zip(("stride_velocity_error_m_s", "stride_yaw_rate_error_rad_s"), stride_means))}


def own_motion(obs: torch.Tensor) -> torch.Tensor:
    """A character's planar velocity and turning rate in its heading frame, [W, 3] (v_x, v_y, w_z),
    read off its observation ``obs`` [W, ...]: the command's first three columns' counterpart."""
    return torch.cat((obs[:, PLANAR_VELOCITY], obs[:, YAW_RATE, None]), dim=1)


def stride_steps(env: InteractionEnv) -> int:
    """Policy steps of one stride of the env's first body: its gait generator's, else a third of a
    second (the go2ar's stride at 3 Hz)."""
    gait = env.gaits[0]
    cycles_per_step = gait.cycles_per_step if gait is not None else env.policy_dt * 3.0
    return max(1, round(1.0 / cycles_per_step))
