"""Evaluation of a transfer run: the interaction reward of the trained policy against two
baselines, and the semantic measures a person would judge (``buddy_warp.semantics``).

``evaluate_run(run_dir, episodes)`` rebuilds the run's env from its folder (``run.json``'s env
configuration and ``eig.npz``), loads the checkpoint and plays, each for the same episodes (the same
start frames and reset noise): the policy (mean action), the zero action, and the IK-retargeting
baseline (the demonstration retargeted kinematically to each body and tracked by the PD
controllers). It records each episode's bodies at the clip's frames, and plays each controller once
more over the whole clip from frame 0 in one world (the env rebuilt with an episode longer than
the clip). It writes ``evaluation.json``: mean r_ic per step, reward, falls, episode lengths of each
controller, and under ``"semantic"`` the semantic measures of the whole-clip playbacks (with the
demonstration measured against itself as the reference row) and of every episode (each and their
means); and the learning curves (``learning_curves.png`` from ``metrics.csv``).
"""

from __future__ import annotations

import csv
import json
from pathlib import Path
from typing import Any

import numpy as np
import torch

from buddy_warp.atomic import atomic_path, write_text_atomic
from buddy_warp.baselines import Controller, ik_controller, ik_trajectories, policy_controller, zero_controller
from buddy_warp.env import InteractionEnv
from buddy_warp.errors import BuddyError
from buddy_warp.export.playback import record_env, vertex_positions, vertex_table
from buddy_warp.pipeline import EVALUATION_NAME, RunFolder
from buddy_warp.quat import yaw_of
from buddy_warp.rl import evaluate_episodes
from buddy_warp.rl.runner import METRICS_NAME
from buddy_warp.semantics import (
    PairMotion,
    SemanticConfig,
    agent_motion,
    aggregate,
    demonstration_motion,
    graph_edges,
    interaction_measures,
)
from buddy_warp.touch import EndEffectorSurfaces

MAX_EVAL_WORLDS = 16
EVALUATION_SEED = 12345
CONTROLLERS = ("policy", "zero_action", "ik_retarget")
DEMONSTRATION = "demonstration"


def plot_learning_curves(metrics_csv: Path, png: Path) -> Path | None:
    """Mean reward, r_ic and episode length over environment steps, one panel each; None without data."""
    if not metrics_csv.is_file():
        return None
    with metrics_csv.open() as f:
        rows = list(csv.DictReader(f))
    if not rows:
        return None
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    steps = [float(r["total_steps"]) for r in rows]
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.6))
    panels = (("mean_reward", "reward per step"), ("r_ic", "r_ic per step"), ("episode_length", "episode length (steps)"))
    for ax, (key, label) in zip(axes, panels):
        ax.plot(steps, [float(r[key]) for r in rows])
        ax.set_xlabel("environment steps")
        ax.set_title(label)
        ax.grid(alpha=0.3)
    fig.tight_layout()
    with atomic_path(png) as tmp:
        fig.savefig(tmp, dpi=100)
    plt.close(fig)
    return png


class AgentBodies:
    """What the semantic measures read of an env's agents: the world-local graph-vertex table
    (``export.playback.vertex_table``), the root bodies, each body's size, fall height and neutral
    heading, and the end effectors' surfaces (``buddy_warp.touch``)."""

    def __init__(self, env: InteractionEnv) -> None:
        self.vertex_body, self.vertex_offset = vertex_table(env.world)
        self.surfaces = EndEffectorSurfaces(env.embodiments, self.vertex_body)
        self.root_body = np.array([slot.root_body for slot in env.slots])
        self.lengths = [e.morphology_length for e in env.embodiments]
        self.fall_height = [e.fall_height for e in env.embodiments]
        self.neutral_yaw = [float(yaw_of(np.asarray(e.neutral_joint_q[3:7], dtype=np.float64))) for e in env.embodiments]

    def motion(self, body_q: np.ndarray, valid: np.ndarray | None = None) -> PairMotion:
        """The pair of one world from its body transforms [T, bodies_per_world, 7]."""
        vertices = vertex_positions(body_q, self.vertex_body, self.vertex_offset)
        gaps = self.surfaces.gaps(body_q)
        return agent_motion(vertices, body_q[:, self.root_body], self.lengths, self.fall_height, self.neutral_yaw, valid, gaps)


class EpisodeRecorder:
    """A controller's ``step`` that also keeps every world's bodies at each clip frame of its
    episodes: before each step, a world's state is that of its current reference frame (its first
    step at that frame is kept); an episode closes when its world is done. ``episodes``: (start
    frame, body_q [T, bodies, 7] over the frames the episode was to cover, valid [T]) of each
    finished episode; frames after an early end hold the last pose and are not valid."""

    def __init__(self, env: InteractionEnv, step) -> None:
        self.env, self._step = env, step
        self._open: list[dict | None] = [None] * env.num_worlds
        self.episodes: list[tuple[int, np.ndarray, np.ndarray]] = []

    def __call__(self, commands: list[torch.Tensor]) -> tuple:
        env = self.env
        body_q = env.body_q.detach().cpu().numpy()
        frame = env.frame.cpu().numpy()
        fresh = (env.steps == 0).cpu().numpy()
        start = env.start_frame.cpu().numpy()
        last = env.frame_after(env.episode_length - 1).cpu().numpy()  # the last frame a pre-step state shows
        for w in range(env.num_worlds):
            if fresh[w] or self._open[w] is None:
                self._open[w] = {"start": int(start[w]), "last": int(last[w]), "poses": {}}
            self._open[w]["poses"].setdefault(int(frame[w]), body_q[w].copy())
        obs, reward, done, info = self._step(commands)
        for w in np.flatnonzero(done.cpu().numpy()):
            self._close(self._open[w])
            self._open[w] = None
        return obs, reward, done, info

    def _close(self, episode: dict) -> None:
        start, frames = episode["start"], episode["last"] - episode["start"] + 1
        poses = episode["poses"]
        if frames < 2 or start not in poses:
            return
        body_q = np.empty((frames,) + poses[start].shape, dtype=np.float32)
        for f in range(frames):
            pose = poses.get(start + f)
            body_q[f] = pose if pose is not None else body_q[f - 1]  # a frame no step showed holds the last pose
        self.episodes.append((start, body_q, np.arange(start, start + frames) <= max(poses)))


def whole_clip_motions(
    folder: RunFolder, device: str, trajectories: list[np.ndarray], overrides: dict[str, Any], bodies: AgentBodies
) -> tuple[dict[str, PairMotion], dict[str, float | None]]:
    """Each controller played over the whole clip from frame 0 in one world (the run's env rebuilt
    with an episode longer than the clip, reset without noise; the IK baseline starts in its
    trajectories' first pose): name -> the agents' ``PairMotion`` at the clip's frames, and name ->
    mean r_ic over the frames it was simulated. ``bodies``: the run's (one world's agents, the same
    in any env of the run)."""
    _, env, policy, _ = folder.rebuild(1, device, EVALUATION_SEED, whole_clip=True, **overrides)
    policy_act, _ = policy_controller(env, policy)
    zero_act, zero_step = zero_controller(env)
    ik_act, ik_step = ik_controller(env, trajectories)
    plays = {
        "policy": (lambda obs, s: env.step(policy_act(obs)), None),
        "zero_action": (lambda obs, s: zero_step(zero_act(obs)), None),
        "ik_retarget": (lambda obs, s: ik_step(ik_act(obs)), tuple(torch.as_tensor(t[0], device=device) for t in trajectories)),
    }
    motions, r_ic = {}, {}
    for name in CONTROLLERS:
        advance, start = plays[name]
        body_q, terms, fell = record_env(env, advance, start)
        valid = None if fell is None else np.arange(len(body_q)) < fell
        motions[name] = bodies.motion(body_q, valid)
        values = terms.get("r_ic", np.array([]))
        values = values[np.isfinite(values)]
        r_ic[name] = float(values.mean()) if values.size else None
    return motions, r_ic


def semantic_report(
    env: InteractionEnv, bodies: AgentBodies, episodes: dict[str, list], whole_clip: dict[str, PairMotion], whole_clip_r_ic: dict
) -> dict[str, Any]:
    """The ``"semantic"`` part of ``evaluation.json``: the whole-clip measures of each controller and
    of the demonstration against itself, and each controller's per-episode measures and means."""
    config = SemanticConfig()
    fps = env.eig.fps
    demo = demonstration_motion(env.eig.clip.positions, config)
    edges = graph_edges(env.eig.edge_index)
    clip = {DEMONSTRATION: interaction_measures(demo, demo, edges, fps, config)}
    for name, motion in whole_clip.items():
        clip[name] = {**interaction_measures(demo, motion, edges, fps, config), "r_ic_mean": whole_clip_r_ic[name]}
    per_episode = {}
    for name, recorded in episodes.items():
        measures = [
            interaction_measures(demo.frames(start, start + len(body_q)), bodies.motion(body_q, valid), edges, fps, config)
            for start, body_q, valid in recorded
        ]
        rows = [{"start_frame": start, **m} for (start, _, _), m in zip(recorded, measures)]
        per_episode[name] = {"mean": aggregate(measures), "episodes": rows}
    return {
        "config": config.to_dict(),
        "edges": edges.tolist(),
        "fps": fps,
        "whole_clip": clip,
        "episodes": per_episode,
    }


def evaluate_run(
    run_dir: str | Path,
    episodes: int = 16,
    json_path: str | Path | None = None,
    device: str = "cpu",
    physics: str | None = None,
) -> dict[str, Any]:
    """Evaluate the run in ``run_dir``; writes ``json_path`` (default ``run_dir/evaluation.json``)
    and returns the report. ``physics`` replaces the run's own (e.g. mujoco_c on a CPU for a run
    trained on a GPU's mujoco_warp: the same model and step)."""
    overrides = {} if physics is None else {"physics": physics}
    if episodes < 1:
        raise BuddyError(f"--episodes {episodes}: need at least one episode")
    folder = RunFolder(Path(run_dir))
    worlds = min(episodes, MAX_EVAL_WORLDS)
    info, env, policy, state = folder.rebuild(worlds, device, EVALUATION_SEED, **overrides)
    trajectories = ik_trajectories(env.eig.clip, env.embodiments)
    controllers: dict[str, Controller] = {
        "policy": policy_controller(env, policy),
        "zero_action": zero_controller(env),
        "ik_retarget": ik_controller(env, trajectories),
    }
    results: dict[str, dict[str, float]] = {}
    recorded: dict[str, list] = {}
    with torch.no_grad():
        for name in CONTROLLERS:
            act, step = controllers[name]
            env.seed(EVALUATION_SEED)  # every controller starts from the same start frames and reset noise
            recorder = EpisodeRecorder(env, step)
            results[name] = evaluate_episodes(env, act, episodes, step=recorder)
            recorded[name] = recorder.episodes
        bodies = AgentBodies(env)
        whole_clip, whole_clip_r_ic = whole_clip_motions(folder, device, trajectories, overrides, bodies)
    ratio = results["policy"]["r_ic_per_step"]
    report = {
        "run": str(folder.path),
        "scene": info["scene"],
        "agents": info["agents"],
        "eig": info.get("eig"),
        "iteration": int(state["iteration"]),
        "total_steps": int(state["total_steps"]),
        "training_s": float(state["elapsed_s"]),
        "episodes": episodes,
        "interaction_reward": {k: v["r_ic_per_step"] for k, v in results.items()},
        "reward": {k: v["reward_per_step"] for k, v in results.items()},
        "fall_fraction": {k: v["fall_fraction"] for k, v in results.items()},
        "episode_length": {k: v["mean_episode_length"] for k, v in results.items()},
        "policy_over_zero_action": ratio / max(results["zero_action"]["r_ic_per_step"], 1e-9),
        "policy_over_ik_retarget": ratio / max(results["ik_retarget"]["r_ic_per_step"], 1e-9),
        "semantic": semantic_report(env, bodies, recorded, whole_clip, whole_clip_r_ic),
    }
    png = plot_learning_curves(folder.path / METRICS_NAME, folder.path / "learning_curves.png")
    report["learning_curves"] = str(png) if png else None
    json_path = Path(json_path) if json_path is not None else folder.path / EVALUATION_NAME
    write_text_atomic(json_path, json.dumps(report, indent=2) + "\n")
    return report


def _cell(value: Any, width: int, fmt: str = ".2f") -> str:
    return f"{'-' if value is None else format(value, fmt):>{width}}"


def semantic_table(semantic: dict[str, Any]) -> str:
    """The whole-clip semantic measures as a short text table: one row per controller, then the
    demonstration (its own reference)."""
    fps = semantic["fps"]
    head = ("contact", "false", "gap m", "dist.err", "head.err", "swept°", "lag s", "corr", "concord", "fell at s", "upright")
    lines = ["whole clip from frame 0 (distance error in body lengths, heading error in degrees; gap: how near the end "
             "effectors that touch in the demonstration come)"]
    lines.append(f"{'':<14}" + "".join(f"{h:>10}" for h in head))
    for name in (*CONTROLLERS, DEMONSTRATION):
        m = semantic["whole_clip"][name]
        fall = None if m["fall_frame"] is None else m["fall_frame"] / fps
        heading = None if m["heading_error_mean"] is None else np.degrees(m["heading_error_mean"])
        swept = None if m["swept_angle"] is None else np.degrees(m["swept_angle"])
        lines.append(
            f"{name:<14}{_cell(m['contact_recall'], 10)}{_cell(m['false_contact'], 10)}{_cell(m.get('contact_gap'), 10)}"
            f"{_cell(m['distance_error_mean'], 10, '.3f')}{_cell(heading, 10, '.1f')}{_cell(swept, 10, '.0f')}"
            f"{_cell(m['lag_s'], 10)}{_cell(m['correlation'], 10)}{_cell(m['concordance'], 10)}"
            f"{_cell(fall, 10, '.1f')}{_cell(m['upright_fraction'], 10)}"
        )
    return "\n".join(lines)


def summary_table(report: dict[str, Any]) -> str:
    """The evaluation as short text tables: r_ic per controller over the episodes, then the
    semantic measures of the whole clip (where the report holds them)."""
    lines = [f"{'controller':<14}{'r_ic/step':>11}{'policy/it':>10}{'falls':>8}{'ep. length':>12}"]
    policy = report["interaction_reward"]["policy"]
    for name in CONTROLLERS:
        r = report["interaction_reward"][name]
        lines.append(
            f"{name:<14}{r:>11.4f}{policy / max(r, 1e-9):>10.2f}{report['fall_fraction'][name]:>8.2f}"
            f"{report['episode_length'][name]:>12.1f}"
        )
    if "semantic" in report:
        lines += ["", semantic_table(report["semantic"])]
    return "\n".join(lines)
