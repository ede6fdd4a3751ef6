"""The interaction environment: N Newton worlds, each a pair of agents imitating one demonstration.

Every world holds two agents (any two embodiments) on a ground plane, PD position control, simulated
by SolverMuJoCo (the Newton solver that tracks both hinge and ball-joint PD targets) every
``sim_dt`` (default 1/120 s), the policy acting every ``decimation`` sim steps (default 2). The reward is the
interaction-consistency reward of ``kernels.rewards`` computed on ``state.body_q`` through the vertex
correspondence, plus the root-height, tilt and torque regularisers.

Episodes: each world starts at a random frame of the demonstration, both agents placed where their
demonstrator's pelvis is (xy, scaled to the body's size), facing the demonstrator's heading
(``buddy_warp.quat.person_heading``), in their neutral pose plus noise; two bodies that would start
inside or against each other, arms included, are moved apart along the line between them
(``retarget.separate_pair``). An
episode ends by termination (an agent's root below its fall height, or a non-finite value in the
world's state: that world is reset, never an exception) or by time-out (``episode_seconds`` or the
rest of the clip, whichever is shorter; by default the rest of the clip). Done worlds are reset inside ``step``; the observation
returned is the first of the new episode.

All state stays in Warp/torch arrays on the env's device; the step loop makes no host copies (views
through ``wp.to_torch``; resets are masked on the device).

The options live in one ``EnvConfig`` (defaults that work; ``to_dict``/``from_dict`` for a run
folder). The batch and its solver come from ``buddy_warp.world.build_world_batch``. Physics
(``EnvConfig.physics``): "mujoco_c" advances SolverMuJoCo's worlds in C MuJoCo on the CPU's cores
(``buddy_warp.mujoco_c``: the same model and conversions, each world stepped as MuJoCo steps it);
"mujoco_warp" runs mujoco_warp's kernels (on a CPU too: the GPU's code path). "auto", the default:
mujoco_c on a CPU, mujoco_warp on a GPU.

Besides ``reset()`` / ``step(actions)``: ``reset(mask)`` resets some worlds, ``reset_to(frame, joint_q)``
starts every world at one frame (optionally in given coordinates), and ``step_targets(joint_q)``
steps with PD targets given as joint coordinates (``buddy_warp.baselines`` plays the IK-retargeting
baseline through it).

Observation of agent a (all in its heading frame: the yaw of its root, z up):
  root height (1), root rotation as its body x and z axes (6), root linear and angular velocity (6),
  joint positions relative to neutral (action_dim; 0 for velocity-driven wheels), joint velocities
  (action_dim), for a body with a gait generator its stride's phase (cos, sin) (2), partner root
  position (3), partner heading (cos, sin) (2), partner root velocity (3),
  the reference EIG features at ``future_frames`` ahead (len(future_frames) * k * 6: the relative
  vector / L_ref and the midpoint / L_ref relative to own root xy / L_sim, i.e. in the normalised
  units the reward compares in), the agents' own current EIG features (relative vector and midpoint
  relative to own root xy, / L_sim; k * 6), and the fraction of the episode left (1).
The critic observes both agents' observations concatenated.

Actions of agent a: one per actuated joint in [-1, 1] (the target's offset from neutral over the
joint's action scale, or a wheel's speed); a body that declares a gait has, with
``EnvConfig.gait_generator`` (``--gait-generator``), its gait generator's amplitudes after them
(``buddy_warp.gait``), whose trot is added to the joint actions.

Reward normalisers: L_sim of a world is the mean of its two embodiments' morphology lengths; L_ref the
mean of the two demonstrators' (``retarget.human_morphology_length``: the rest pelvis height scaled
by their bone lengths, the human counterpart of a body's L).
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field, fields

import newton
import numpy as np
import torch
import warp as wp

from buddy_warp.capture import StepGraph, torch_stream
from buddy_warp.eig import EmbeddedGraph
from buddy_warp.embodiments import ROOT_COORDS, Embodiment, correspond, get_embodiment
from buddy_warp.errors import BuddyError
from buddy_warp.gait import GAIT_COLUMNS, PHASE_DIM, GaitGenerator
from buddy_warp.mujoco_c import PHYSICS
from buddy_warp.quat import person_heading, quat_rotate, yaw_of, yaw_rotate
from buddy_warp.retarget import body_scale, human_morphology_length, separate_pair, standing_distance
from buddy_warp.skeleton import JOINT_INDEX, NUM_JOINTS
from buddy_warp.solver_buffers import BufferMonitor
from buddy_warp.world import AgentSlot, PairWorld, build_world_batch, check_solver_options
from kernels.interaction_graph import embedded_graph_features_from_body_q
from kernels.rewards import FusedInteractionReward, RewardWeights, root_regularisers, torque_penalty

#: the shortest episode a random start leaves before the clip's end (s)
MIN_EPISODE_SECONDS = 1.0
#: policy steps between buffer checks on a GPU (each reads two counters back to the host)
BUFFER_CHECK_INTERVAL = 100

Obs = dict  # {"agent": [Tensor [W, obs_dims[0]], Tensor [W, obs_dims[1]]], "critic": Tensor [W, critic_obs_dim]}


# The root state that opens every agent's observation (see the module docstring), in the heading
# frame, part by part in order with its width; the joint positions and velocities follow it.
ROOT_STATE_PARTS: tuple[tuple[str, int], ...] = (
    ("height", 1), ("x_axis", 3), ("z_axis", 3), ("linear_velocity", 3), ("angular_velocity", 3),
)  # fmt: skip
_ROOT_COLUMNS = {name: slice(sum(w for _, w in ROOT_STATE_PARTS[:k]), sum(w for _, w in ROOT_STATE_PARTS[: k + 1]))
                 for k, (name, _) in enumerate(ROOT_STATE_PARTS)}  # fmt: skip
ROOT_HEIGHT = _ROOT_COLUMNS["height"]
ROOT_X_AXIS = _ROOT_COLUMNS["x_axis"]
ROOT_Z_AXIS = _ROOT_COLUMNS["z_axis"]
ROOT_LINEAR_VELOCITY = _ROOT_COLUMNS["linear_velocity"]
ROOT_ANGULAR_VELOCITY = _ROOT_COLUMNS["angular_velocity"]
ROOT_STATE_DIM = sum(w for _, w in ROOT_STATE_PARTS)


@dataclass(frozen=True)
class RegulariserWeights:
    """Weights of the regularising rewards added to the interaction reward.

    reward = w_ic * r_ic + w_height * exp(-(dh / height_scale)^2) + w_tilt * exp(-tilt / tilt_scale)
             - w_torque * torque, each regulariser averaged over the two agents; dh is the root height
    error relative to the agent's height, tilt = 1 - up_z of the root.
    """

    w_ic: float = 1.0
    w_height: float = 0.1
    w_tilt: float = 0.1
    w_torque: float = 0.05
    height_scale: float = 0.15
    tilt_scale: float = 0.2


@dataclass(frozen=True)
class ResetNoise:
    """Noise of the per-world reset: joint coordinates (rad or m, uniform +-), root yaw (rad), root xy (m)."""

    joint: float = 0.05
    yaw: float = 0.1
    xy: float = 0.03


#: the weight dataclasses of an EnvConfig, by field
_WEIGHTS = {"reward_weights": RewardWeights, "regulariser_weights": RegulariserWeights, "reset_noise": ResetNoise}


def _check_number(key: str, value, minimum: float | None = None, strictly: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise BuddyError(f"{key}: expected a finite number, got {value!r}")
    if minimum is not None and (value <= minimum if strictly else value < minimum):
        raise BuddyError(f"{key}: must be {'>' if strictly else '>='} {minimum}, got {value!r}")
    return float(value)


@dataclass(frozen=True)
class EnvConfig:
    """The options of an ``InteractionEnv``; the defaults work. Written into a run folder
    (``to_dict``) and read back (``from_dict``), so a run is rebuilt as it was trained.

    episode_seconds: longest episode (s; the rest of the clip cuts it shorter: by default an episode
    runs from its random start frame to the clip's end, so the policy keeps the interaction going).
    first_frame_starts: the fraction of resets that start at the clip's first frame, the others at a
    uniformly random frame. Episodes that run to the clip's end visit a late frame more often than an
    early one (every episode started before it reaches it); starting some at frame 0 evens that out,
    and frame 0 is where the whole-clip evaluation and the export start. sim_dt: sim step
    (s). decimation: sim steps per policy step. future_frames: reference frames ahead observed.
    reward_weights, regulariser_weights, reset_noise: the weights and noise dataclasses.
    solver_options: SolverMuJoCo keyword arguments over ``pair_solver_options`` (JSON values; None
    is no options).
    physics: "auto", "mujoco_c" or "mujoco_warp" (module docstring).
    gait_generator: a body that declares a gait acts through its gait generator (``buddy_warp.gait``;
    off by default: in 30 CPU minutes of the go2ar's commands pretraining it did not follow its
    commands better than its joints alone, docs/results.md).
    """

    episode_seconds: float = 20.0
    first_frame_starts: float = 0.5
    sim_dt: float = 1.0 / 120.0
    decimation: int = 2
    future_frames: tuple[int, ...] = (0, 3, 6, 10)
    reward_weights: RewardWeights = RewardWeights()
    regulariser_weights: RegulariserWeights = RegulariserWeights()
    reset_noise: ResetNoise = ResetNoise()
    solver_options: dict = field(default_factory=dict)
    physics: str = "auto"
    gait_generator: bool = False

    def __post_init__(self) -> None:
        set_ = object.__setattr__  # frozen: normalise the values once, here
        set_(self, "episode_seconds", _check_number("EnvConfig.episode_seconds", self.episode_seconds, 0.0, strictly=True))
        set_(self, "sim_dt", _check_number("EnvConfig.sim_dt", self.sim_dt, 0.0, strictly=True))
        fraction = _check_number("EnvConfig.first_frame_starts", self.first_frame_starts, 0.0)
        if fraction > 1.0:
            raise BuddyError(f"EnvConfig.first_frame_starts: must be <= 1, got {fraction!r}")
        set_(self, "first_frame_starts", fraction)
        if isinstance(self.decimation, bool) or not isinstance(self.decimation, int) or self.decimation < 1:
            raise BuddyError(f"EnvConfig.decimation: expected an integer >= 1, got {self.decimation!r}")
        frames = self.future_frames
        if (
            not isinstance(frames, (tuple, list))
            or not frames
            or any(isinstance(f, bool) or not isinstance(f, int) or f < 0 for f in frames)
        ):
            raise BuddyError(f"EnvConfig.future_frames: expected a non-empty list of integers >= 0, got {frames!r}")
        set_(self, "future_frames", tuple(frames))
        for key, kind in _WEIGHTS.items():
            weights = getattr(self, key)
            if not isinstance(weights, kind):
                raise BuddyError(f"EnvConfig.{key}: expected a {kind.__name__}, got {weights!r}")
            for f in fields(kind):
                # noise amplitudes are >= 0, the regularisers' scales > 0, weights any finite number
                minimum = 0.0 if kind is ResetNoise or f.name.endswith("_scale") else None
                _check_number(f"EnvConfig.{key}.{f.name}", getattr(weights, f.name), minimum, f.name.endswith("_scale"))
        if self.solver_options is None:
            set_(self, "solver_options", {})
        check_solver_options(self.solver_options, "EnvConfig.solver_options")
        try:
            options = json.loads(json.dumps(self.solver_options))
        except (TypeError, ValueError):
            raise BuddyError(f"EnvConfig.solver_options: values must be JSON values, got {self.solver_options!r}") from None
        set_(self, "solver_options", options)  # a copy: the caller's dict may change
        if not isinstance(self.gait_generator, bool):
            raise BuddyError(f"EnvConfig.gait_generator: expected true or false, got {self.gait_generator!r}")
        if self.physics not in PHYSICS:
            raise BuddyError(f"EnvConfig.physics: {self.physics!r}, expected one of {', '.join(PHYSICS)}")

    def to_dict(self) -> dict:
        """JSON-safe nested dict of every option (``from_dict`` reads it back)."""
        out = asdict(self)
        out["future_frames"] = list(self.future_frames)
        return out

    @classmethod
    def from_dict(cls, d: dict, source: str | None = None) -> EnvConfig:
        """The config of ``d`` (as ``to_dict`` writes it); missing keys, nested ones too, take the
        defaults, so configs written before an option existed still load. An unknown key or a bad
        value is a BuddyError naming the key (prefixed with ``source``, e.g. the run.json path)."""
        try:
            return cls._from_dict(d)
        except BuddyError as e:
            if source is None:
                raise
            raise BuddyError(f"{source}: {e}") from None

    @classmethod
    def _from_dict(cls, d: dict) -> EnvConfig:
        if not isinstance(d, dict):
            raise BuddyError(f"EnvConfig: expected an object of options, got {d!r}")
        known = {f.name for f in fields(cls)}
        unknown = sorted(str(k) for k in set(d) - known)
        if unknown:
            raise BuddyError(f"EnvConfig: unknown key(s) {unknown}; known: {sorted(known)}")
        values = dict(d)
        for key, kind in _WEIGHTS.items():
            if key not in values:
                continue
            part = values[key]
            if not isinstance(part, dict):
                raise BuddyError(f"EnvConfig.{key}: expected an object, got {part!r}")
            names = {f.name for f in fields(kind)}
            extra = sorted(str(k) for k in set(part) - names)
            if extra:
                raise BuddyError(f"EnvConfig.{key}: unknown key(s) {extra}; known: {sorted(names)}")
            values[key] = kind(**{k: _check_number(f"EnvConfig.{key}.{k}", v) for k, v in part.items()})
        return cls(**values)


# ----------------------------------------------------------------------------- the environment


class InteractionEnv:
    """N worlds of two agents imitating one embedded interaction graph (see the module docstring)."""

    def __init__(
        self,
        agents: tuple[str, str],
        eig: EmbeddedGraph,
        num_worlds: int = 16,
        device: str = "cpu",
        seed: int = 0,
        config: EnvConfig = EnvConfig(),
        physics_threads: int | None = None,
        capture: bool | None = None,
    ) -> None:
        """``num_worlds`` worlds of the two embodiments named by ``agents`` imitating ``eig`` on
        ``device``; ``seed`` seeds start frames and reset noise; ``physics_threads``: threads of
        mujoco_c (default: this process's share of the cores); ``capture``: replay each step as a
        CUDA graph (``buddy_warp.capture``; default: on CUDA with mujoco_warp)."""
        if len(agents) != 2:
            raise BuddyError(f"agents must name two embodiments, got {agents!r}")
        self.config = config
        self.device = str(device)
        self.num_worlds = int(num_worlds)
        self.sim_dt = config.sim_dt
        self.decimation = config.decimation
        self.policy_dt = self.sim_dt * self.decimation
        self.eig = eig
        self.future_frames = config.future_frames
        self.regulariser_weights = config.regulariser_weights
        self.reset_noise = config.reset_noise
        self._generator = torch.Generator(device=self.device).manual_seed(int(seed))

        self.embodiments: tuple[Embodiment, Embodiment] = (get_embodiment(agents[0]), get_embodiment(agents[1]))
        self.agent_names = tuple(agents)
        batch = build_world_batch(
            self.embodiments, self.num_worlds, self.device, config.physics, config.solver_options, physics_threads
        )
        self.world: PairWorld = batch.world
        self.model = batch.model
        self.slots: tuple[AgentSlot, AgentSlot] = self.world.agents
        self.state_0, self.state_1, self.control = batch.state_0, batch.state_1, batch.control
        self.solver = batch.solver
        self.physics, self.physics_core = batch.physics, batch.physics_core
        self._on_cpu = not wp.get_device(self.device).is_cuda
        #: the solver's buffer usage (``buffer_peak``, ``buffer_usage()``), checked every sim step on
        #: the CPU, every BUFFER_CHECK_INTERVAL policy steps on a GPU (a check reads back to the host)
        self.buffers = BufferMonitor(self.solver, self.physics_core, "+".join(self.agent_names))

        W, dev = self.num_worlds, self.device
        self._setup_views()
        self._setup_reference()
        self._setup_reward(config.reward_weights)

        self.episode_steps = max(1, int(round(config.episode_seconds / self.policy_dt)))
        self._frames_per_step = self.eig.fps * self.policy_dt
        self.start_frame = torch.zeros(W, dtype=torch.int64, device=dev)
        self.episode_length = torch.full((W,), self.episode_steps, dtype=torch.int64, device=dev)
        self.steps = torch.zeros(W, dtype=torch.int64, device=dev)
        self.frame = torch.zeros(W, dtype=torch.int32, device=dev)  # advanced in place: the reward kernel holds it
        self._policy_steps = 0

        #: each agent's gait generator (``buddy_warp.gait``), or None
        self.gaits = tuple(
            GaitGenerator(slot.embodiment, self.policy_dt, W, dev) if config.gait_generator and slot.embodiment.gait else None
            for slot in self.slots
        )
        #: each agent's joint actions; its actions are these, then its gait generator's amplitudes
        self.joint_dims = (self.slots[0].action_dim, self.slots[1].action_dim)
        self.action_dims = tuple(n + (0 if g is None else g.dims) for n, g in zip(self.joint_dims, self.gaits))
        self.obs_dims = (self._agent_obs_dim(0), self._agent_obs_dim(1))
        self.critic_obs_dim = self.obs_dims[0] + self.obs_dims[1]

        # the step's inputs, updated in place before each (possibly captured) step: actions, PD
        # targets as joint coordinates, and the uniform noise in [-1, 1] its resets draw from
        self._actions_in = [torch.zeros(W, n, device=dev) for n in self.action_dims]
        self._targets_in = [torch.zeros(W, slot.coord_count, device=dev) for slot in self.slots]
        self._noise_columns = self._noise_layout()
        self._noise = torch.zeros(W, self._noise_columns[-1][1], device=dev)
        if capture is None:
            capture = not self._on_cpu and self.physics == "mujoco_warp"
        self._steps = {
            "actions": StepGraph(self._step_actions, dev, capture),
            "targets": StepGraph(self._step_targets, dev, capture),
        }
        self.captured = bool(capture)

    # ------------------------------------------------------------------ setup

    def _tensor(self, x: np.ndarray | list, dtype: torch.dtype = torch.float32) -> torch.Tensor:
        return torch.as_tensor(np.array(x), dtype=dtype, device=self.device)  # a copy: sources may be read-only

    def _setup_views(self) -> None:
        W, w = self.num_worlds, self.world
        self._views = {}
        for name in ("state_0", "state_1"):
            s = getattr(self, name)
            self._views[name] = (
                wp.to_torch(s.body_q).view(W, w.bodies_per_world, 7),
                wp.to_torch(s.body_qd).view(W, w.bodies_per_world, 6),
                wp.to_torch(s.joint_q).view(W, w.coords_per_world),
                wp.to_torch(s.joint_qd).view(W, w.dofs_per_world),
            )
        self.target_q = wp.to_torch(self.control.joint_target_q).view(W, w.coords_per_world)
        self.target_qd = wp.to_torch(self.control.joint_target_qd).view(W, w.dofs_per_world)
        self._per_agent = []
        for slot in self.slots:
            emb = slot.embodiment
            joints = emb.actuated_joints
            self._per_agent.append(
                {
                    "neutral_q": self._tensor(emb.neutral_joint_q),  # [coord_count], root at the origin
                    "position": self._tensor(~emb.velocity_controlled),  # [A] 1 where the target is a position
                    "velocity": self._tensor(emb.velocity_controlled),  # [A] 1 where it is a velocity
                    "offset": self._tensor(emb.action_offset),
                    "scale": self._tensor(emb.action_scale_array),
                    "ke": self._tensor([j.kp for j in joints]),
                    "kd": self._tensor([j.kd for j in joints]),
                    "effort": self._tensor([j.effort_limit for j in joints]),
                    "lower": self._tensor([j.lower for j in joints]),
                    "upper": self._tensor([j.upper for j in joints]),
                    "height": emb.neutral_root_height,
                    "fall_height": float(emb.fall_height),
                }
            )
        self._effort_limit = torch.cat([p["effort"] for p in self._per_agent])
        self._torque = torch.zeros(W, self._effort_limit.shape[0], device=self.device)
        self._fk_mask = torch.zeros(2 * W, dtype=torch.bool, device=self.device)
        self._solver_mask = torch.zeros(W + 1, dtype=torch.bool, device=self.device)
        self._fk_mask_wp = wp.from_torch(self._fk_mask, dtype=wp.bool)
        self._root_axes = torch.tensor([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0]], device=self.device).expand(W, 2, 3)  # body x, z
        self._zero_w = torch.zeros(W, device=self.device)
        self._one_w = torch.ones(W, device=self.device)
        # built once: indexing with a Python list inside the step would copy it to the device there
        self._root_index = torch.tensor([slot.root_body for slot in self.slots], device=self.device)
        self._solver_mask_wp = wp.from_torch(self._solver_mask, dtype=wp.bool)

    def _setup_reference(self) -> None:
        positions = self.eig.clip.positions.astype(np.float64)  # [T, 2, 22, 3]
        self.num_frames = self.eig.num_frames
        self.ref_positions = self._tensor(positions)
        self.ref_heading = self._tensor(person_heading(positions))  # [T, 2]
        self.ref_features = self._tensor(self.eig.features)  # [T, k, 6]
        self.ref_edge_index = self._tensor(self.eig.edge_index, torch.int32)  # [T, k, 2]
        human_lengths = [human_morphology_length(positions[:, a]) for a in range(2)]
        human_length = 0.5 * (human_lengths[0] + human_lengths[1])
        if not min(human_lengths) > 0:
            raise BuddyError(f"{self.eig.clip.source}: the demonstrators' morphology length is not positive ({human_lengths})")
        self.L_ref = torch.full((self.num_worlds,), human_length, device=self.device)
        L_sim = 0.5 * sum(float(e.morphology_length) for e in self.embodiments)
        self.L_sim = torch.full((self.num_worlds,), L_sim, device=self.device)
        # resets place agent a at its demonstrator's pelvis scaled by L_a / L_human_a about the
        # world origin (as the IK baseline does), so a smaller body starts at the normalised spacing,
        # unless the two would start inside or against each other there: the footprints would
        # overlap, or an arm held out in the neutral pose (a go2ar's, forward at its partner's
        # height) would reach the partner
        self.align_scale = tuple(body_scale(e, positions[:, a]) for a, e in enumerate(self.embodiments))
        self._footprints = tuple(self._tensor(e.neutral.footprint) for e in self.embodiments)
        self._shapes = tuple((self._tensor(e.neutral.shape_outlines), self._tensor(e.neutral.shape_heights)) for e in self.embodiments)
        self.root_edge_stretch = self._stretch_root_edge(human_length / L_sim)
        self._future = self._tensor(self.future_frames, torch.int64)

    def _stretch_root_edge(self, ref_over_sim: float) -> torch.Tensor:
        """Lengthen the reference root edge, in place in ``ref_features``, where it is shorter than the
        pair can stand (``retarget.standing_distance`` along it, the agents facing their
        demonstrators' headings, in normalised units): a reward for a spacing the bodies cannot reach
        pays nothing for every other edge (its d_l is summed with theirs). The footprints, not the
        reset's spacing with the arms held out: that one would also pay the idle pair for standing
        where it starts, a baseline the policy must first climb back above. The edge keeps its
        direction, height and midpoint. Returns the factor applied to its xy per frame [T] (1: as
        demonstrated). ``ref_over_sim``: L_ref / L_sim."""
        root_xy = self.ref_features[:, 0, :2]
        length = torch.linalg.vector_norm(root_xy, dim=-1).clamp_min(1e-6)
        closest = standing_distance(root_xy / length[:, None], self.ref_heading, self._footprints)  # [T] m
        stretch = (closest * ref_over_sim / length).clamp_min(1.0)
        self.ref_features[:, 0, :2] *= stretch[:, None]
        return stretch

    def _vertex_table(self) -> tuple[np.ndarray, np.ndarray]:
        """Global body [W, 2, 22] and local offset [W, 2, 22, 3] of every SMPL graph vertex of each agent."""
        W, B = self.num_worlds, self.world.bodies_per_world
        body = np.zeros((2, NUM_JOINTS), dtype=np.int32)
        offset = np.zeros((2, NUM_JOINTS, 3), dtype=np.float32)
        for a, slot in enumerate(self.slots):
            corr = correspond(slot.embodiment)
            body[a] = slot.body_offset + np.asarray(corr.body_index, dtype=np.int32)
            offset[a] = corr.offset
        world_base = (np.arange(W, dtype=np.int32) * B)[:, None, None]
        return body[None] + world_base, np.broadcast_to(offset, (W, 2, NUM_JOINTS, 3)).copy()

    def _setup_reward(self, weights: RewardWeights) -> None:
        W = self.num_worlds
        vertex_body, vertex_offset = self._vertex_table()
        self.vertex_body = self._tensor(vertex_body, torch.int32)
        self.vertex_offset = self._tensor(vertex_offset)
        self.reward_weights = weights
        self._reward = FusedInteractionReward(
            self.vertex_body, self.vertex_offset, self.ref_edge_index, self.ref_features, self.L_sim, self.L_ref, weights
        )
        base = torch.arange(W, dtype=torch.int32, device=self.device) * self.world.bodies_per_world
        self.root_body = torch.stack([base + slot.root_body for slot in self.slots], dim=1).contiguous()  # [W, 2]
        self.target_height = torch.tensor(
            [[p["height"] for p in self._per_agent]] * W, dtype=torch.float32, device=self.device
        )
        self._regs = torch.zeros(W, 2, 2, device=self.device)
        self._torque_pen = torch.zeros(W, device=self.device)
        k = self.eig.num_edges
        self._sim_features = torch.zeros(W, k, 6, device=self.device)

    def proprioceptive_dim(self, a: int) -> int:
        """Width of the own-body prefix of agent a's observation: the root state, the joint positions
        and velocities and, with a gait generator, the stride's phase."""
        return ROOT_STATE_DIM + 2 * self.joint_dims[a] + (0 if self.gaits[a] is None else PHASE_DIM)

    def _agent_obs_dim(self, a: int) -> int:
        k = self.eig.num_edges
        return self.proprioceptive_dim(a) + 8 + len(self.future_frames) * k * 6 + k * 6 + 1

    def action_columns(self, a: int) -> list[str]:
        """Names of agent a's action columns, in the policy's order: its actuated joints, then its gait
        generator's columns (``gait.GAIT_COLUMNS``) where it has one."""
        names = [j.name for j in self.embodiments[a].actuated_joints]
        return names + list(GAIT_COLUMNS) if self.gaits[a] is not None else names

    def exploration_std(self, a: int) -> np.ndarray | None:
        """[action_dims[a]] initial action std of agent a as its body declares it, column by column
        (``action_columns``; a column it does not name at its ``default``), or None (the policy's
        default)."""
        declared = self.embodiments[a].exploration_std
        if declared is None:
            return None
        return np.array([declared.get(column, declared["default"]) for column in self.action_columns(a)])

    # ------------------------------------------------------------------ views of the current state

    @property
    def body_q(self) -> torch.Tensor:
        """[W, bodies_per_world, 7] view of the current ``state.body_q`` (position, quaternion xyzw)."""
        return self._views["state_0"][0]

    @property
    def joint_q(self) -> torch.Tensor:
        """[W, coords_per_world] view of the current ``state.joint_q``."""
        return self._views["state_0"][2]

    @property
    def joint_qd(self) -> torch.Tensor:
        """[W, dofs_per_world] view of the current ``state.joint_qd``."""
        return self._views["state_0"][3]

    def agent_joint_q(self, a: int) -> torch.Tensor:
        """[W, coords of agent a] view of agent a's joint coordinates (free root first)."""
        slot = self.slots[a]
        return self.joint_q[:, slot.coord_offset : slot.coord_offset + slot.coord_count]

    def position_driven(self, a: int) -> torch.Tensor:
        """[joint_dims[a]] float: 1 where agent a's dof tracks a position target, 0 for a wheel."""
        return self._per_agent[a]["position"]

    def neutral_joint_q(self, a: int) -> torch.Tensor:
        """[coords of agent a] agent a's neutral coordinates (root at the origin facing +X)."""
        return self._per_agent[a]["neutral_q"]

    # ------------------------------------------------------------------ reset

    def reset(self, mask: torch.Tensor | None = None) -> Obs:
        """Reset the worlds where ``mask`` [W] bool is true (all if None) to a random start frame; the
        others keep their state. Returns the observation of every world."""
        if mask is None:
            mask = torch.ones(self.num_worlds, dtype=torch.bool, device=self.device)
        with torch_stream(self.device):
            self._draw_noise()
            self._reset_worlds(mask.to(self.device, torch.bool))
            return self._observe()

    def reset_to(self, frame: int, joint_q: tuple[torch.Tensor, torch.Tensor] | None = None, noise: bool = False) -> Obs:
        """Reset every world at demonstration frame ``frame``; ``joint_q`` (agent 0 [coords_0], agent 1
        [coords_1], free root included) replaces the aligned neutral pose when given."""
        if not 0 <= frame < self.num_frames - 1:
            raise BuddyError(f"start frame must lie in [0, {self.num_frames - 2}], got {frame}")
        mask = torch.ones(self.num_worlds, dtype=torch.bool, device=self.device)
        start = torch.full((self.num_worlds,), int(frame), dtype=torch.int64, device=self.device)
        with torch_stream(self.device):
            self._draw_noise()
            self._reset_worlds(mask, start, joint_q, noise)
            return self._observe()

    def seed(self, seed: int) -> None:
        """Reseed the generator of start frames and reset noise (e.g. for a reproducible evaluation)."""
        self._generator.manual_seed(int(seed))

    def stagger_episodes(self) -> None:
        """Cut each world's current episode at a uniformly random length (at most its own), so that
        worlds reset all at once (at the start of training) then spread over the episode and not
        time out in lockstep. Changes no state: only when the current episodes end."""
        cut = torch.randint(1, self.episode_steps + 1, (self.num_worlds,), generator=self._generator, device=self.device)
        self.episode_length.copy_(torch.minimum(self.episode_length, torch.maximum(cut, self.steps + 1)))

    def _noise_layout(self) -> list[tuple[int, int]]:
        """Column ranges of the reset noise: the start frame (2: at frame 0 or not, which frame), then
        per agent xy (2), yaw (1) and joints."""
        columns, first = [], 0
        for width in [2] + [n for slot in self.slots for n in (2, 1, slot.action_dim)]:
            columns.append((first, first + width))
            first += width
        return columns

    def _draw_noise(self) -> None:
        self._noise.uniform_(-1.0, 1.0, generator=self._generator)

    def _uniform(self, part: int, scale: float) -> torch.Tensor:
        """Noise part ``part`` of ``_noise_layout`` [W, width], uniform in [-scale, scale]."""
        a, b = self._noise_columns[part]
        return self._noise[:, a:b] * scale

    def _reset_worlds(
        self,
        mask: torch.Tensor,
        start: torch.Tensor | None = None,
        joint_q: tuple[torch.Tensor, torch.Tensor] | None = None,
        noise: bool = True,
    ) -> None:
        """Reset the worlds where ``mask`` [W] is true (on the device, no host round trip; random
        values from ``_noise``, drawn before; state tensors updated in place: capturable)."""
        W = self.num_worlds
        last = self.num_frames - 1
        if start is None:
            # an episode shorter than the clip has room to run whole; a longer one starts anywhere
            # but in the clip's last MIN_EPISODE_SECONDS and runs to its end
            tail = self.episode_steps * self._frames_per_step
            if tail >= last:
                tail = MIN_EPISODE_SECONDS * self.eig.fps
            span = max(1, last - int(round(tail)))
            u = self._uniform(0, 0.5) + 0.5  # [W, 2] in [0, 1]
            start = (u[:, 1] * span).to(torch.int64).clamp(0, span - 1)
            start = torch.where(u[:, 0] < self.config.first_frame_starts, torch.zeros_like(start), start)
        steps_left = torch.floor((last - start).to(torch.float32) / self._frames_per_step).to(torch.int64)
        self.start_frame.copy_(torch.where(mask, start, self.start_frame))
        self.episode_length.copy_(torch.where(mask, steps_left.clamp(1, self.episode_steps), self.episode_length))
        self.steps.masked_fill_(mask, 0)
        self.frame.copy_(torch.where(mask, start.to(torch.int32), self.frame))

        body_q, body_qd, q, qd = self._views["state_0"]
        noise_scale = self.reset_noise if noise else ResetNoise(0.0, 0.0, 0.0)
        if joint_q is None:
            # each agent at its demonstrator's scaled pelvis and heading, the two then moved apart
            # where their bodies, arms included, would start inside or against each other
            xy = torch.stack([self.ref_positions[start, a, JOINT_INDEX["pelvis"], :2] * self.align_scale[a]
                              + self._uniform(1 + 3 * a, noise_scale.xy) for a in range(2)], 1)  # [W, 2, 2]
            yaw = torch.stack([self.ref_heading[start, a] + self._uniform(2 + 3 * a, noise_scale.yaw)[:, 0] for a in range(2)], 1)
            xy = separate_pair(xy, yaw, self._footprints, shapes=self._shapes)
        for a, slot in enumerate(self.slots):
            p = self._per_agent[a]
            c0, c1 = slot.coord_offset, slot.coord_offset + slot.coord_count
            if joint_q is not None:
                new_q = joint_q[a].to(self.device, torch.float32).expand(W, -1).clone()
            else:
                new_q = p["neutral_q"].expand(W, -1).clone()
                new_q[:, 0:2] = xy[:, a]
                new_q[:, 3:7] = yaw_rotate(new_q[:, 3:7], yaw[:, a])
            if noise_scale.joint > 0:
                jitter = self._uniform(3 + 3 * a, noise_scale.joint) * p["position"]
                new_q[:, ROOT_COORDS:] = torch.clamp(new_q[:, ROOT_COORDS:] + jitter, p["lower"], p["upper"])
            q[:, c0:c1] = torch.where(mask[:, None], new_q, q[:, c0:c1])
            qd[:, slot.dof_offset : slot.dof_offset + slot.dof_count].masked_fill_(mask[:, None], 0.0)
        # a fresh episode starts from zero action: targets at the neutral pose, wheels still
        for a, slot in enumerate(self.slots):
            zero_action_q = self._per_agent[a]["offset"]
            self.target_q[:, slot.joint_coords] = torch.where(mask[:, None], zero_action_q, self.target_q[:, slot.joint_coords])
            self.target_qd[:, slot.joint_dofs] = self.target_qd[:, slot.joint_dofs].masked_fill(mask[:, None], 0.0)
        self._fk_mask.copy_(mask[:, None].expand(W, 2).reshape(-1))
        self._solver_mask[:W].copy_(mask)
        newton.eval_fk(self.model, self.state_0.joint_q, self.state_0.joint_qd, self.state_0, mask=self._fk_mask_wp)
        body_qd.masked_fill_(mask[:, None, None], 0.0)
        self.solver.reset(self.state_0, world_mask=self._solver_mask_wp, flags=0)

    # ------------------------------------------------------------------ stepping

    def _apply_actions(self, actions: list[torch.Tensor]) -> None:
        """Map actions in [-1, 1] (agent a: [W, action_dims[a]]) to PD targets."""
        for a, slot in enumerate(self.slots):
            p = self._per_agent[a]
            act = actions[a].to(self.device, torch.float32)
            if self.gaits[a] is not None:
                act = self.gaits[a].joint_actions(act, self.steps)
            act = act.clamp(-1.0, 1.0) * p["scale"]
            self.target_q[:, slot.joint_coords] = p["offset"] + act * p["position"]
            self.target_qd[:, slot.joint_dofs] = act * p["velocity"]

    def _apply_joint_targets(self, targets: list[torch.Tensor]) -> None:
        """Set PD targets from full joint coordinates (agent a: [W, coords_a], free root ignored). A
        velocity-driven dof (a wheel) gets the speed that reaches its target angle within one policy
        step, limited to its full-action speed."""
        for a, slot in enumerate(self.slots):
            p = self._per_agent[a]
            joints = targets[a][:, ROOT_COORDS:].to(self.device, torch.float32)
            self.target_q[:, slot.joint_coords] = joints
            speed = (joints - self.joint_q[:, slot.joint_coords]) / self.policy_dt
            self.target_qd[:, slot.joint_dofs] = torch.clamp(speed, -p["scale"], p["scale"]) * p["velocity"]

    def step(self, actions: list[torch.Tensor]) -> tuple[Obs, torch.Tensor, torch.Tensor, dict]:
        """Advance every world one policy step (``decimation`` sim steps).

        actions: [Tensor [W, action_dims[0]], Tensor [W, action_dims[1]]] in [-1, 1] ->
        (obs, reward [W], done [W] bool (terminated or timed out), info) with info "time_out" [W] bool,
        "terminated" [W] bool, "r_ic" [W], "d_l", "d_ed", "d_cp", "d_far" [W], "height_error" [W, 2],
        "tilt" [W, 2], "torque" [W], "frame" [W] (the reference frame the reward used).
        """
        for given, static in zip(actions, self._actions_in):
            static.copy_(given)
        return self._step("actions")

    def _step_actions(self) -> tuple[Obs, torch.Tensor, torch.Tensor, dict]:
        self._apply_actions(self._actions_in)
        return self._advance()

    def _step_targets(self) -> tuple[Obs, torch.Tensor, torch.Tensor, dict]:
        self._apply_joint_targets(self._targets_in)
        return self._advance()

    def _step(self, kind: str) -> tuple[Obs, torch.Tensor, torch.Tensor, dict]:
        """One policy step of the (captured) step function ``kind``; the buffer checks that read
        back to the host run outside it. With capture, the returned tensors are overwritten by the
        next step."""
        with torch_stream(self.device):
            self._draw_noise()
            out = self._steps[kind]()
            self._policy_steps += 1
            if not self._on_cpu and self._policy_steps % BUFFER_CHECK_INTERVAL == 0:
                self.buffers.check()
        return out

    def step_targets(self, targets: list[torch.Tensor]) -> tuple[Obs, torch.Tensor, torch.Tensor, dict]:
        """Like ``step`` but with PD targets given as full joint coordinates per agent, [W, coords_a]
        (the free root part is ignored): plays a kinematic trajectory through the physics."""
        for given, static in zip(targets, self._targets_in):
            static.copy_(given)
        return self._step("targets")

    def frame_after(self, steps: torch.Tensor) -> torch.Tensor:
        """Reference frame [W] int32 of each world after ``steps`` [W] policy steps of its episode
        (``frame_after(steps + 1)``: the frame the next step's reward reads)."""
        frame = self.start_frame + torch.floor(steps * self._frames_per_step + 1e-6).to(torch.int64)
        return frame.clamp_max(self.num_frames - 1).to(torch.int32)

    @property
    def buffer_peak(self) -> dict:
        """The most contacts (all worlds) and constraint rows (one world) a checked sim step needed."""
        return self.buffers.peak

    def buffer_usage(self) -> dict:
        """Contacts and constraint rows of the last sim step against the solver's capacities
        (``buddy_warp.solver_buffers.buffer_usage``)."""
        return self.buffers.usage()

    def _advance(self) -> tuple[Obs, torch.Tensor, torch.Tensor, dict]:
        for _ in range(self.decimation):
            self.solver.step(self.state_0, self.state_1, self.control, None, self.sim_dt)
            self.state_0, self.state_1 = self.state_1, self.state_0
            self._views["state_0"], self._views["state_1"] = self._views["state_1"], self._views["state_0"]
            if self._on_cpu:
                self.buffers.check()
        if self.decimation % 2 and self.captured:
            # a replayed graph reads the buffers it was captured with: end in them
            self._copy_state(self.state_0, self.state_1)
            self.state_0, self.state_1 = self.state_1, self.state_0
            self._views["state_0"], self._views["state_1"] = self._views["state_1"], self._views["state_0"]
        self.steps += 1
        self.frame.copy_(self.frame_after(self.steps))

        body_q, body_qd, q, qd = self._views["state_0"]
        finite = (
            torch.isfinite(body_q).flatten(1).all(1)
            & torch.isfinite(body_qd).flatten(1).all(1)
            & torch.isfinite(q).all(1)
            & torch.isfinite(qd).all(1)
        )
        # a diverged world is reset below; zero it first so no kernel reads NaN
        for view in (body_q, body_qd, q, qd):
            view.nan_to_num_(0.0, 0.0, 0.0)

        r_ic, terms = self._reward(self.state_0.body_q, self.frame)
        r_ic, terms = r_ic.clone(), terms.clone()
        root_regularisers(self.state_0.body_q, self.root_body, self.target_height, out=self._regs)
        self._compute_torque()
        torque_penalty(self._torque, self._effort_limit, out=self._torque_pen)
        height_error, tilt = self._regs[..., 0].clone(), self._regs[..., 1].clone()
        rw = self.regulariser_weights
        heights = self.target_height
        reward = (
            rw.w_ic * r_ic
            + rw.w_height * torch.exp(-((height_error / heights / rw.height_scale) ** 2)).mean(1)
            + rw.w_tilt * torch.exp(-tilt.clamp_min(0.0) / rw.tilt_scale).mean(1)
            - rw.w_torque * self._torque_pen
        )
        fallen = torch.zeros_like(finite)
        for a, slot in enumerate(self.slots):
            fallen |= body_q[:, slot.root_body, 2] < self._per_agent[a]["fall_height"]
        terminated = fallen | ~finite
        reward = torch.where(finite, reward, torch.zeros_like(reward))
        time_out = (self.steps >= self.episode_length) & ~terminated
        done = terminated | time_out
        info = {
            "time_out": time_out,
            "terminated": terminated,
            "r_ic": torch.where(finite, r_ic, torch.zeros_like(r_ic)),
            "d_l": terms[:, 0],
            "d_ed": terms[:, 1],
            "d_cp": terms[:, 2],
            "d_far": terms[:, 3],
            "height_error": height_error,
            "tilt": tilt,
            "torque": self._torque_pen.clone(),
            "frame": self.frame.clone(),
        }
        self._reset_worlds(done)
        return self._observe(), reward, done, info

    @staticmethod
    def _copy_state(source: newton.State, target: newton.State) -> None:
        for name in ("body_q", "body_qd", "joint_q", "joint_qd"):
            wp.copy(getattr(target, name), getattr(source, name))

    def _compute_torque(self) -> None:
        """PD torque of every actuated dof [W, action_0 + action_1], clamped to the effort limits:
        ke (q_target - q) + kd (qd_target - qd), the drive law of both position and velocity dofs."""
        _, _, q, qd = self._views["state_0"]
        column = 0
        for a, slot in enumerate(self.slots):
            p = self._per_agent[a]
            tau = p["ke"] * (self.target_q[:, slot.joint_coords] - q[:, slot.joint_coords]) + p["kd"] * (
                self.target_qd[:, slot.joint_dofs] - qd[:, slot.joint_dofs]
            )
            self._torque[:, column : column + slot.action_dim] = torch.clamp(tau, -p["effort"], p["effort"])
            column += slot.action_dim

    # ------------------------------------------------------------------ observation

    def _mid_offset(self, xy: torch.Tensor) -> torch.Tensor:
        """[W, 3] -> [W, 6]: zero for an edge feature's relative part, ``xy`` for its midpoint."""
        return torch.cat((torch.zeros_like(xy), xy), dim=1)

    def _observe(self) -> Obs:
        body_q, body_qd, q, qd = self._views["state_0"]
        W = self.num_worlds
        embedded_graph_features_from_body_q(
            self.state_0.body_q,
            self.vertex_body,
            self.vertex_offset,
            self.ref_edge_index[self.frame.long()].contiguous(),
            out=self._sim_features,
        )
        future = (self.frame.long()[:, None] + self._future).clamp_max(self.num_frames - 1)  # [W, F]
        ref = self.ref_features[future]  # [W, F, k, 6]
        roots = [slot.root_body for slot in self.slots]
        root_pos = [body_q[:, r, :3] for r in roots]
        yaw = yaw_of(body_q[:, self._root_index, 3:7]).unbind(1)  # both roots' headings in one pass
        remaining = (1.0 - self.steps.to(torch.float32) / self.episode_length.to(torch.float32))[:, None]
        inv_ref, inv_sim = 1.0 / self.L_ref, 1.0 / self.L_sim
        n_ref = ref.shape[1] * ref.shape[2] * 2  # vectors of the reference features: (relative, midpoint) per edge
        obs = []
        for a, slot in enumerate(self.slots):
            p = self._per_agent[a]
            b = 1 - a
            own_xy = torch.cat((root_pos[a][:, :2], self._zero_w[:, None]), dim=1)
            # every vector the agent sees in its heading frame, rotated by one batched product with
            # Rz(-yaw) (transposed, for row vectors): the root's world x and z axes, its linear and
            # angular velocity, the partner's root relative to the own xy (z: the partner's height)
            # and velocity, then the reference's and the simulation's edge features; the reference in
            # its own units (/ L_ref), its midpoint relative to the own root in ours (/ L_sim): both
            # then in the normalised frame the reward compares them in
            vectors = torch.cat(
                (
                    quat_rotate(body_q[:, roots[a], None, 3:7].expand(W, 2, 4), self._root_axes),
                    body_qd[:, roots[a], :6].reshape(W, 2, 3),
                    torch.stack((root_pos[b] - own_xy, body_qd[:, roots[b], :3]), dim=1),
                    (ref * inv_ref[:, None, None, None] - self._mid_offset(own_xy * inv_sim[:, None])[:, None, None]).reshape(W, n_ref, 3),
                    (self._sim_features - self._mid_offset(own_xy)[:, None]).reshape(W, -1, 3),
                ),
                dim=1,
            )
            c, s = torch.cos(yaw[a]), torch.sin(yaw[a])  # Rz(-yaw)^T = [[c, -s, 0], [s, c, 0], [0, 0, 1]]
            zero, one = self._zero_w, self._one_w
            rotation_t = torch.stack((c, -s, zero, s, c, zero, zero, zero, one), dim=1).view(W, 3, 3)
            local = torch.bmm(vectors, rotation_t)
            x_axis, z_axis, lin, ang, partner_pos, partner_vel = local[:, :6].unbind(1)
            ref_obs = local[:, 6 : 6 + n_ref].reshape(W, -1)
            sim_obs = local[:, 6 + n_ref :].reshape(W, -1) * inv_sim[:, None]
            joint_pos = (q[:, slot.joint_coords] - p["neutral_q"][ROOT_COORDS:]) * p["position"]
            joint_vel = qd[:, slot.joint_dofs]
            rel_yaw = yaw[b] - yaw[a]
            root_state = {"height": root_pos[a][:, 2:3], "x_axis": x_axis, "z_axis": z_axis, "linear_velocity": lin,
                          "angular_velocity": ang}  # fmt: skip
            obs.append(
                torch.cat(
                    (
                        *(root_state[name] for name, _ in ROOT_STATE_PARTS),
                        joint_pos,
                        joint_vel,
                        *(() if self.gaits[a] is None else (self.gaits[a].phase(self.steps),)),
                        partner_pos,
                        torch.stack((torch.cos(rel_yaw), torch.sin(rel_yaw)), dim=1),
                        partner_vel,
                        ref_obs,
                        sim_obs,
                        remaining,
                    ),
                    dim=1,
                )
            )
        return {"agent": obs, "critic": torch.cat(obs, dim=1)}
