"""Evaluation of a transfer run: interaction reward of the trained policy against two baselines.

``python -m train.evaluate --run DIR --episodes N --json FILE`` rebuilds the run's env from
``DIR/run.json`` and ``DIR/eig.npz``, loads ``DIR/checkpoint.pt`` and plays, each for N episodes:
the policy (mean action), the zero action, and the IK-retargeting baseline (the demonstration
retargeted kinematically to each body and tracked by the PD controllers). It writes
``interaction_reward`` (mean r_ic per step) for each, falls and episode lengths, and learning curves
(``DIR/learning_curves.png`` from ``DIR/metrics.csv``).
"""

from __future__ import annotations

import argparse
import csv
import importlib.util
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np
import torch

from buddy_warp.atomic import atomic_path, write_text_atomic
from buddy_warp.eig import load_eig
from buddy_warp.errors import BuddyError, report_errors
from buddy_warp.rl import evaluate_episodes
from buddy_warp.rl.runner import CHECKPOINT_NAME, METRICS_NAME

MAX_EVAL_WORLDS = 16
EVALUATION_SEED = 12345


def load_run(run_dir: Path, worlds: int, device: str = "cpu", seed: int = EVALUATION_SEED):
    """(run info, env, policy with the checkpoint's parameters, checkpoint state) of a run folder."""
    from train.transfer import RUN_NAME, make_env, make_policy

    for name in (RUN_NAME, "eig.npz", CHECKPOINT_NAME):
        if not (run_dir / name).is_file():
            raise BuddyError(f"{run_dir}: not a transfer run (no {name})")
    info = json.loads((run_dir / RUN_NAME).read_text())
    agents = tuple(info["agents"])
    env = make_env(agents, load_eig(run_dir / "eig.npz"), worlds, device, seed)
    policy = make_policy(env, agents).to(device)
    state = torch.load(run_dir / CHECKPOINT_NAME, map_location=device, weights_only=False)
    policy.load_state_dict(state["policy"])
    policy.eval()
    return info, env, policy, state


def plot_learning_curves(metrics_csv: Path, png: Path) -> Path | None:
    """Mean reward, r_ic and episode length over environment steps, one panel each."""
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
    for ax, key, label in zip(axes, ("mean_reward", "r_ic", "episode_length"), ("reward per step", "r_ic per step", "episode length (steps)")):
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
    """Evaluate the run in ``run_dir``; writes ``json_path`` (default ``run_dir/evaluation.json``)."""
    run_dir = Path(run_dir)
    if episodes < 1:
        raise BuddyError(f"--episodes {episodes}: need at least one episode")
    worlds = min(episodes, MAX_EVAL_WORLDS)
    info, env, policy, state = load_run(run_dir, worlds, device)

    def policy_actions(obs: dict) -> list[torch.Tensor]:
        mean = policy.act(torch.cat(obs["agent"], dim=-1), deterministic=True)
        return [a.clamp(-1.0, 1.0) for a in policy.split_actions(mean)]

    def zero_actions(obs: dict) -> list[torch.Tensor]:
        return [torch.zeros(worlds, d, device=device) for d in env.action_dims]

    def same_starts() -> None:
        # every controller starts from the same random start frames and reset noise
        env.seed(EVALUATION_SEED)

    same_starts()
    results: dict[str, dict[str, float]] = {"policy": evaluate_episodes(env, policy_actions, episodes)}
    same_starts()
    results["zero_action"] = evaluate_episodes(env, zero_actions, episodes)
    ik = ik_retarget_baseline(env, device)
    if ik is not None:
        same_starts()
        results["ik_retarget"] = evaluate_episodes(env, ik[0], episodes, step=ik[1])
    report = {
        "run": str(run_dir),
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
        "policy_over_zero_action": results["policy"]["r_ic_per_step"] / max(results["zero_action"]["r_ic_per_step"], 1e-9),
        "policy_over_ik_retarget": (
            results["policy"]["r_ic_per_step"] / max(results["ik_retarget"]["r_ic_per_step"], 1e-9) if ik else None
        ),
    }
    if ik is None:
        report["ik_retarget_missing"] = "buddy_warp.retarget is not available"
        print("note: buddy_warp.retarget is not available; no IK-retargeting baseline", file=sys.stderr)
    png = plot_learning_curves(run_dir / METRICS_NAME, run_dir / "learning_curves.png")
    report["learning_curves"] = str(png) if png else None
    json_path = Path(json_path) if json_path is not None else run_dir / "evaluation.json"
    write_text_atomic(json_path, json.dumps(report, indent=2) + "\n")
    ir = report["interaction_reward"]
    print("interaction reward (mean r_ic per step): " + ", ".join(f"{k} {v:.4f}" for k, v in ir.items()), file=sys.stderr)
    return report


def ik_retarget_baseline(env, device: str):
    """(targets(obs), env.step_targets) playing the IK-retargeted demonstration through the PD
    controllers: each world tracks the retargeted pose of the reference frame its next step ends at.
    None where ``buddy_warp.retarget`` is missing."""
    try:
        from buddy_warp.retarget import ik_retarget
    except ImportError:
        return None
    clip = env.eig.clip
    joint_q = [
        torch.as_tensor(np.asarray(ik_retarget(clip, person, env.embodiments[person]), dtype=np.float32), device=device)
        for person in range(2)
    ]  # [T, coords_a] each
    step_frames = max(1, int(round(clip.fps * env.policy_dt)))

    def targets(obs: dict) -> list[torch.Tensor]:
        frame = (env.frame.long() + step_frames).clamp_max(clip.num_frames - 1)
        return [joint_q[0][frame], joint_q[1][frame]]

    return targets, env.step_targets


def export_run(run_dir: str | Path) -> None:
    """Call ``train.export``'s library function on the run where that module exists."""
    if importlib.util.find_spec("train.export") is None:
        print("note: train/export.py is not there; no exports written", file=sys.stderr)
        return
    import train.export as export

    fn = getattr(export, "export_run", None)
    if fn is None:
        print("note: train.export has no export_run(run_dir); no exports written", file=sys.stderr)
        return
    fn(Path(run_dir))


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m train.evaluate", description=__doc__.splitlines()[0])
    p.add_argument("--run", required=True, help="run folder written by train.transfer")
    p.add_argument("--episodes", type=int, default=16, help="episodes per controller")
    p.add_argument("--json", default=None, help="output JSON (default RUN/evaluation.json)")
    p.add_argument("--device", default="cpu")
    return p


@report_errors
def main(argv: list[str] | None = None) -> None:
    args = build_parser().parse_args(argv)
    torch.set_num_threads(1)
    run_dir = Path(args.run)
    if not run_dir.is_dir():
        raise BuddyError(f"--run {run_dir}: no such folder")
    report = evaluate_run(run_dir, args.episodes, args.json, args.device)
    print(json.dumps(report["interaction_reward"]))


if __name__ == "__main__":
    main()
