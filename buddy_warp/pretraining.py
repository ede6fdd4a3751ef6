"""Low-level pretraining of one body on the scene library: the task, the kept low level, its evaluation.

A body's motion library is the scenes' clips joined end to end. Two pretraining tasks train the
body's ``LowLevelPolicy`` under a privileged encoder (``PrivilegedImitationPolicy``): ``commands``
(``buddy_warp.rl.commands``: root velocity, turning rate and hand targets of the retargeted
demonstrations) and ``imitation`` (``buddy_warp.rl.imitation``: the IK-retargeted joint
trajectories). Only the low level is kept (``save_low_level``); ``pipeline.load_pretrained_low_levels``
loads it into a transfer's hierarchy.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

import numpy as np
import torch

from buddy_warp import pipeline
from buddy_warp.atomic import atomic_path, write_text_atomic
from buddy_warp.clip import InteractionClip
from buddy_warp.embodiments import get_embodiment
from buddy_warp.env import EnvConfig
from buddy_warp.errors import BuddyError
from buddy_warp.retarget import body_scale, ik_retarget, retarget_targets
from buddy_warp.rl.commands import CommandNoise, CommandTrackingTask, evaluate_commands
from buddy_warp.rl.hands import hand_targets, reference_hand_points
from buddy_warp.rl.imitation import MotionImitationTask, evaluate_imitation
from buddy_warp.rl.modules import PolicyConfig, PrivilegedImitationPolicy
from buddy_warp.rl.rest import rest_state
from buddy_warp.rl.runner import CHECKPOINT_NAME

TASKS = ("commands", "imitation")
EVALUATION_NAME = "evaluation.json"


#: how far apart (m, in the body's own size, along y) the pretraining sets its two characters
#: beyond the demonstrators' spacing
SEPARATION = 4.0


def library_clip(clips: list[InteractionClip], agent: str | None = None) -> InteractionClip:
    """The scenes' clips joined end to end: the body's motion library. With ``agent``, the second
    person is moved ``SEPARATION`` m along y in that body's size (``retarget.body_scale``).

    Each character of a pretraining follows its own person; two bodies where the scaled
    demonstrators stand would collide instead (a go2ar pair stands inside each other there, and
    a trot that walks one go2ar alone barely moves the pair: docs/results.md). The tasks read
    only each person's own motion (velocities, heading-frame hand points, joint trajectories),
    which the translation leaves unchanged.

    Episodes that cross a junction see the reference jump once; they are a small share of the data.
    """
    positions = np.concatenate([c.positions for c in clips])
    if agent is not None:
        positions = positions.copy()
        positions[:, 1, :, 1] += SEPARATION / body_scale(get_embodiment(agent), positions[:, 1])
    return InteractionClip(
        positions=positions,
        fps=clips[0].fps,
        scene="library",
        meta={"scenes": [c.scene for c in clips]},
        source=f"scene library ({', '.join(c.scene for c in clips)})",
    )


def save_low_level(
    path: Path, policy: PrivilegedImitationPolicy, agent: str, iteration: int, tracking: float, gait_generator: bool = False,
    rest_command: torch.Tensor | None = None,
) -> None:  # fmt: skip
    """Write the policy's low level alone (parameters, action std, observation statistics) to ``path``,
    atomically, with whether it acts through its body's gait generator (``gait_generator``: its
    action space, which a transfer takes from it), the body's ``content_key`` and, given the task's
    ``rest_command``, the encoder held at it (``rl.rest``: where a transfer's high level starts)."""
    low = policy.low
    state = {
        "agent": agent,
        "body_key": get_embodiment(agent).content_key,
        "gait_generator": bool(gait_generator),
        "obs_dim": low.obs_dim,
        "action_dim": low.action_dim,
        "latent_dim": low.latent_dim,
        "low_level": low.state_dict(),
        "iteration": iteration,
        "tracking_reward": tracking,
    }
    if rest_command is not None:
        state["rest"] = rest_state(policy, rest_command, PolicyConfig().high_level_hidden)
    with atomic_path(path) as tmp:
        torch.save(state, tmp)


def low_level_from_checkpoint(out: Path, clips: list[InteractionClip], state: dict[str, Any] | None = None) -> Path:
    """Write ``out/low_level.pt`` anew from the run's last checkpoint (``save_low_level``, the rest
    command of a commands run included; ``clips``: its motion library; ``state``: the checkpoint,
    where already read) and return its path."""
    checkpoint = out / CHECKPOINT_NAME
    if state is None:
        if not checkpoint.is_file():
            raise BuddyError(f"{out}: no pretraining run ({CHECKPOINT_NAME} missing)")
        state = torch.load(checkpoint, map_location="cpu", weights_only=False)
    run = state.get("run", {})
    agent, task_name, generator = run.get("agent"), run.get("task"), bool(run.get("gait_generator", False))
    if task_name != "commands":
        raise BuddyError(f"{checkpoint}: only a commands run's low level is rebuilt from its checkpoint, not {task_name!r}")
    task, policy = make_task(agent, task_name, clips, 1, "cpu", 0, generator)
    policy.load_state_dict(state["policy"])
    last = (state.get("history") or [{}])[-1]
    save_low_level(out / "low_level.pt", policy, agent, int(state["iteration"]), float(last.get("mean_reward", float("nan"))),
                   generator, task.rest_command())  # fmt: skip
    return out / "low_level.pt"


def ship_run(out: Path, agent: str, clips: list[InteractionClip], default: bool = True) -> Path:
    """Ship the low level of the pretraining run in ``out`` (``ship_low_level``): a commands run's
    rebuilt from its last checkpoint first, so that it keeps its rest latent; any other as written."""
    checkpoint = out / CHECKPOINT_NAME
    if checkpoint.is_file():
        state = torch.load(checkpoint, map_location="cpu", weights_only=False)
        if state.get("run", {}).get("task") == "commands":
            low_level_from_checkpoint(out, clips, state)
    return ship_low_level(out / "low_level.pt", agent, default)


def ship_low_level(source: Path, agent: str, default: bool = True) -> Path:
    """Copy the low level ``source`` (``save_low_level``'s file) into the package as ``agent``'s
    shipped one (``pipeline.shipped_pretrained_path``), atomically, and return where it went: with
    ``default``, the low level a transfer takes where the user has pretrained none of their own,
    else one for ``--pretrained FILE`` alone. A file of another body, or of another version of this
    one, is a BuddyError."""
    if not source.is_file():
        raise BuddyError(f"{source}: no low level to ship (train.pretrain writes OUT/low_level.pt)")
    state = torch.load(source, map_location="cpu", weights_only=False)
    if state.get("agent") != agent:
        raise BuddyError(f"{source}: a low level of {state.get('agent')!r}, not of --agent {agent}")
    key = get_embodiment(agent).content_key
    if state.setdefault("body_key", key) != key:
        raise BuddyError(f"{source}: pretrained on another version of the {agent} body; it cannot ship as this one's")
    state["default"] = bool(default)
    target = pipeline.shipped_pretrained_path(agent)
    target.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(target) as tmp:
        torch.save(state, tmp)
    return target


def make_task(
    agent: str, task_name: str, clips: list[InteractionClip], worlds: int, device: str, seed: int, gait_generator: bool = False
):
    """The pretraining task ``task_name`` of ``agent`` on the motion library of ``clips`` (one per
    scene), in ``worlds`` worlds of two copies of the body (acting through its gait generator with
    ``gait_generator``, ``EnvConfig.gait_generator``), and its fresh ``PrivilegedImitationPolicy``."""
    if task_name not in TASKS:
        raise BuddyError(f"pretraining task {task_name!r}: known tasks are {', '.join(TASKS)}")
    clip = library_clip(clips, agent)
    # the env needs a graph for its own bookkeeping; pretraining rewards its task, not the graph
    config = EnvConfig(gait_generator=gait_generator)
    env = pipeline.make_env((agent, agent), pipeline.placeholder_graph(clip), worlds, device, seed, config)
    if task_name == "commands":
        print(f"commands from {clip.num_frames} library frames retargeted to {agent}", file=sys.stderr)
        spread = env.embodiments[0].command_spread
        task = CommandTrackingTask(env, clips, noise=None if spread is None else CommandNoise(*spread), seed=seed)
    else:
        print(f"retargeting {clip.num_frames} library frames to {agent} by IK", file=sys.stderr)
        reference = torch.as_tensor(np.stack([ik_retarget(clip, person, agent) for person in range(2)]))
        targets = [retarget_targets(clip, person, agent) for person in range(2)]
        hands = hand_targets(targets[0])
        reference_hands = torch.as_tensor(np.stack([reference_hand_points(t, hands) for t in targets]))
        task = MotionImitationTask(env, reference, hands, reference_hands)
    policy = PrivilegedImitationPolicy(
        agent, 2, task.proprio_dim, task.reference_dim, env.action_dims[0], task.critic_obs_dim,
        init_std=env.exploration_std(0),
    )
    return task, policy


def evaluate_pretraining(
    out: Path, agent: str, task_name: str, clips: list[InteractionClip], worlds: int, seconds: float, device: str, seed: int
) -> dict[str, Any]:
    """Play the last policy of the pretraining in ``out`` deterministically in ``worlds`` fresh worlds
    for ``seconds``: its falls and tracking reward (``evaluate_imitation``) and, for the commands task,
    how far it follows its commands, beside the zero action's figures (``evaluate_commands``). Write
    ``out/evaluation.json`` atomically and return it. The checkpoint must be a pretraining of
    ``agent`` on ``task_name``."""
    if worlds < 1 or not seconds > 0:
        raise BuddyError(f"--eval-worlds {worlds} / --eval-seconds {seconds}: both must be positive")
    checkpoint = out / CHECKPOINT_NAME
    if not checkpoint.is_file():
        raise BuddyError(f"{out}: no pretraining run to evaluate ({CHECKPOINT_NAME} missing)")
    state = torch.load(checkpoint, map_location=device, weights_only=False)
    trained = state.get("run", {})
    if (trained.get("agent"), trained.get("task")) != (agent, task_name):
        raise BuddyError(f"{checkpoint}: pretraining of {trained.get('agent')} on the {trained.get('task')} "
                         f"task, not of --agent {agent} on --task {task_name}")
    generator = bool(trained.get("gait_generator", False))
    task, policy = make_task(agent, task_name, clips, worlds, device, seed, generator)
    policy.load_state_dict(state["policy"])
    policy.to(device)
    steps = max(1, round(seconds / task.env.policy_dt))
    result = {"agent": agent, "task": task_name, "iteration": int(state["iteration"]), "device": device,
              "physics": task.env.physics}
    if task_name == "commands":
        result.update(evaluate_commands(task, policy, steps))
        # the same fresh worlds and command offsets for the zero action
        task, _ = make_task(agent, task_name, clips, worlds, device, seed, generator)
        result["zero_action"] = evaluate_commands(task, None, steps)
    else:
        result.update(evaluate_imitation(task, policy, steps))
    write_text_atomic(out / EVALUATION_NAME, json.dumps(result, indent=2) + "\n")
    return result
