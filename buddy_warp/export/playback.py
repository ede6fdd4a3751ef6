"""Playing a pair of embodiments for an export: one world, one recorded body trajectory per agent.

Two sources of motion: ``record_env`` steps an environment (``buddy_warp.env.InteractionEnv``)
with any controller (the trained policy, the IK baseline tracked by the PD controllers) and keeps
world 0's bodies and reward terms; ``play_kinematic`` poses the model frame by frame from joint
coordinates (the IK-retargeting baseline without physics, for when no simulator playback exists).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from buddy_warp.embodiments import correspond
from buddy_warp.export.trajectory import AgentTrajectory, agent_trajectory_from_model


@dataclass(frozen=True)
class Playback:
    """What an export draws of the simulation: the agents, their graph vertices [T, 2, 22, 3] (world
    positions of the SMPL joints' counterparts, or None), reward terms [T] by name, and how the motion
    was made (``source``, e.g. ``"policy runs/x"``), plus free-form notes (a fall, a fallback)."""

    agents: list[AgentTrajectory]
    vertices: np.ndarray | None = None
    reward_terms: dict[str, np.ndarray] = field(default_factory=dict)
    source: str = ""
    notes: list[str] = field(default_factory=list)


def playback_of_world(
    world, body_q: np.ndarray, reward_terms: dict[str, np.ndarray], source: str, notes: list[str] | None = None
) -> Playback:
    """The playback of world 0 of a ``PairWorld`` from its body transforms [T, bodies, 7]: both
    agents and their graph vertices (through ``buddy_warp.embodiments.correspond``)."""
    return Playback(
        trajectories_from_pair_world(world, body_q),
        vertex_positions(np.asarray(body_q)[:, : world.bodies_per_world], *vertex_table(world)),
        reward_terms,
        source,
        list(notes or []),
    )


def vertex_table(world) -> tuple[np.ndarray, np.ndarray]:
    """World-local body index [2, 22] and body-frame offset [2, 22, 3] of each agent's graph vertex."""
    bodies, offsets = [], []
    for slot in world.agents:
        corr = correspond(slot.embodiment)
        bodies.append(slot.body_offset + np.asarray(corr.body_index, dtype=np.int64))
        offsets.append(np.asarray(corr.offset, dtype=np.float32))
    return np.stack(bodies), np.stack(offsets)


def vertex_positions(body_q: np.ndarray, vertex_body: np.ndarray, vertex_offset: np.ndarray) -> np.ndarray:
    """World positions of points fixed in bodies: body_q [T, bodies, 7] (position, quaternion xyzw),
    vertex_body [..., n] body indices, vertex_offset [..., n, 3] points in those bodies' frames ->
    [T, ..., n, 3]."""
    q = np.asarray(body_q, dtype=np.float64)[:, vertex_body]  # [T, ..., n, 7]
    xyz, w = q[..., 3:6], q[..., 6:7]
    v = np.broadcast_to(np.asarray(vertex_offset, dtype=np.float64), xyz.shape)
    # rotate v by the unit quaternion (xyz, w): v + 2w (xyz x v) + 2 xyz x (xyz x v)
    t = 2.0 * np.cross(xyz, v)
    return (q[..., :3] + v + w * t + np.cross(xyz, t)).astype(np.float32)


def agent_names(embodiments: Sequence[str]) -> list[str]:
    """Prim/entity names of the agents: ``agent0_<embodiment>``, ``agent1_<embodiment>``."""
    return [f"agent{i}_{name}" for i, name in enumerate(embodiments)]


def trajectories_from_pair_world(world, body_q: np.ndarray) -> list[AgentTrajectory]:
    """Both agents of world 0 of a ``buddy_warp.world.PairWorld``.

    body_q: [T, bodies, 7] with bodies = all bodies of the model or only world 0's (world-local
    order equals global order in world 0).
    """
    body_q = np.asarray(body_q)
    model = world.model
    if body_q.shape[1] != model.body_count:
        full = np.zeros((body_q.shape[0], model.body_count, 7), dtype=np.float32)
        full[..., 6] = 1.0
        full[:, : body_q.shape[1]] = body_q
        body_q = full
    names = agent_names([a.embodiment.name for a in world.agents])
    return [
        agent_trajectory_from_model(
            model, body_q, np.arange(a.body_offset, a.body_offset + a.body_count), name, a.embodiment.name
        )
        for a, name in zip(world.agents, names)
    ]


def play_kinematic(world, joint_q: np.ndarray, progress: bool = False) -> np.ndarray:
    """World-0 body transforms from joint coordinates by forward kinematics, no physics.

    world: a ``PairWorld``; joint_q: [T, coords_per_world] (agent 0's coordinates, then agent 1's).
    Returns [T, bodies_per_world, 7].
    """
    import newton
    import warp as wp

    model = world.model
    joint_q = np.asarray(joint_q, dtype=np.float32)
    state = model.state()
    q_all = model.joint_q.numpy().copy()
    qd = wp.zeros_like(model.joint_qd)
    q_dev = wp.array(q_all, dtype=wp.float32, device=model.device)
    out = np.empty((joint_q.shape[0], world.bodies_per_world, 7), dtype=np.float32)
    frames = range(joint_q.shape[0])
    if progress:
        from tqdm import tqdm

        frames = tqdm(frames, desc="kinematic playback", leave=False)
    for t in frames:
        q_all[: world.coords_per_world] = joint_q[t]
        q_dev.assign(q_all)
        newton.eval_fk(model, q_dev, qd, state)
        out[t] = state.body_q.numpy()[: world.bodies_per_world]
    return out


def record_env(
    env,
    advance: Callable[[dict, int], tuple],
    reset_joint_q: tuple | None = None,
    progress: bool = False,
) -> tuple[np.ndarray, dict[str, np.ndarray], int | None]:
    """Play world 0 of ``env`` (a ``buddy_warp.env.InteractionEnv``) through the whole clip and sample it
    at the clip's frames.

    The env is reset at frame 0 without noise (``reset_joint_q``: the agents' starting coordinates,
    else the aligned neutral pose), then ``advance(obs, step) -> (obs, reward, done, info)`` is
    called for every policy step until the clip's last frame (``env.step`` with a policy's actions,
    ``env.step_targets`` with an IK frame...). Returns world 0's body transforms [T, bodies, 7], every
    scalar-per-world ``info`` entry and the reward as series [T] (NaN at frame 0, the reset, and after
    an early end), and the frame at which world 0 fell before the clip's end (else None); from there
    on its last pose is held.
    """
    import torch

    T = env.num_frames
    steps_per_frame = 1.0 / (env.eig.fps * env.policy_dt)
    total = int(round((T - 1) * steps_per_frame))
    obs = env.reset_to(0, joint_q=reset_joint_q, noise=False)
    poses = [env.body_q[0].detach().cpu().numpy().copy()]  # one per policy step, index = step
    rows: list[dict[str, float]] = [{}]
    ended_step: int | None = None
    steps = range(1, total + 1)
    if progress:
        from tqdm import tqdm

        steps = tqdm(steps, desc="simulating", leave=False)
    with torch.no_grad():
        for s in steps:
            obs, reward, done, info = advance(obs, s)
            done0 = bool(done[0])
            # a done world is reset inside the step: its bodies show the new episode, not this one's end
            poses.append(poses[-1] if done0 else env.body_q[0].detach().cpu().numpy().copy())
            row = {"reward": float(reward[0])}
            for key, value in info.items():
                if torch.is_tensor(value) and value.ndim == 1 and value.dtype.is_floating_point:
                    row[key] = float(value[0])
            rows.append(row)
            if done0 and s < total:
                ended_step = s
                break
    keys = sorted({k for row in rows for k in row})
    body_q = np.empty((T,) + poses[0].shape, dtype=np.float32)
    terms = {k: np.full(T, np.nan) for k in keys}
    for f in range(T):
        s = int(round(f * steps_per_frame))
        body_q[f] = poses[min(s, len(poses) - 1)]
        if s < len(rows):
            for k, v in rows[s].items():
                terms[k][f] = v
    ended = None if ended_step is None else int(ended_step / steps_per_frame)
    return body_q, terms, ended
