"""Evaluation of a transfer run: the interaction reward of the trained policy against two baselines.

``evaluate_run(run_dir, episodes)`` rebuilds the run's env from its folder (``run.json``'s env
configuration and ``eig.npz``), loads the checkpoint and plays, each for the same episodes (the same
start frames and reset noise): the policy (mean action), the zero action, and the IK-retargeting
baseline (the demonstration retargeted kinematically to each body and tracked by the PD
controllers). It writes ``evaluation.json`` (mean r_ic per step, reward, falls, episode lengths of
each) and the learning curves (``learning_curves.png`` from ``metrics.csv``).
"""

from __future__ import annotations

import csv
import json
from pathlib import Path
from typing import Any

import torch

from buddy_warp.atomic import atomic_path, write_text_atomic
from buddy_warp.baselines import ik_controller, ik_trajectories, zero_controller
from buddy_warp.errors import BuddyError
from buddy_warp.pipeline import EVALUATION_NAME, RunFolder
from buddy_warp.rl import evaluate_episodes
from buddy_warp.rl.runner import METRICS_NAME

MAX_EVAL_WORLDS = 16
EVALUATION_SEED = 12345
CONTROLLERS = ("policy", "zero_action", "ik_retarget")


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


def evaluate_run(
    run_dir: str | Path, episodes: int = 16, json_path: str | Path | None = None, device: str = "cpu"
) -> dict[str, Any]:
    """Evaluate the run in ``run_dir``; writes ``json_path`` (default ``run_dir/evaluation.json``)
    and returns the report."""
    if episodes < 1:
        raise BuddyError(f"--episodes {episodes}: need at least one episode")
    folder = RunFolder(Path(run_dir))
    worlds = min(episodes, MAX_EVAL_WORLDS)
    info, env, policy, state = folder.rebuild(worlds, device, EVALUATION_SEED)

    def policy_actions(obs: dict) -> list[torch.Tensor]:
        mean = policy.act(torch.cat(obs["agent"], dim=-1), deterministic=True)
        return [a.clamp(-1.0, 1.0) for a in policy.split_actions(mean)]

    controllers = {
        "policy": (policy_actions, env.step),
        "zero_action": zero_controller(env),
        "ik_retarget": ik_controller(env, ik_trajectories(env.eig.clip, env.embodiments)),
    }
    results: dict[str, dict[str, float]] = {}
    with torch.no_grad():
        for name in CONTROLLERS:
            act, step = controllers[name]
            env.seed(EVALUATION_SEED)  # every controller starts from the same start frames and reset noise
            results[name] = evaluate_episodes(env, act, episodes, step=step)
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
    }
    png = plot_learning_curves(folder.path / METRICS_NAME, folder.path / "learning_curves.png")
    report["learning_curves"] = str(png) if png else None
    json_path = Path(json_path) if json_path is not None else folder.path / EVALUATION_NAME
    write_text_atomic(json_path, json.dumps(report, indent=2) + "\n")
    return report


def summary_table(report: dict[str, Any]) -> str:
    """The evaluation as a short text table: one row per controller."""
    lines = [f"{'controller':<14}{'r_ic/step':>11}{'policy/it':>10}{'falls':>8}{'ep. length':>12}"]
    policy = report["interaction_reward"]["policy"]
    for name in CONTROLLERS:
        r = report["interaction_reward"][name]
        lines.append(
            f"{name:<14}{r:>11.4f}{policy / max(r, 1e-9):>10.2f}{report['fall_fraction'][name]:>8.2f}"
            f"{report['episode_length'][name]:>12.1f}"
        )
    return "\n".join(lines)
