"""Policy steps/s of whole PPO iterations (rollout through the env, then the update) of the
transfer job, per pair and batch size.

    python -m bench.train --device cuda --agents humanoid,humanoid stretch,stretch --worlds 256 1024 4096 --json FILE

Each row builds the transfer job's env (the scene's shipped graph, the default ``EnvConfig``, the
shaping wrapper) and hierarchy exactly as ``train.transfer`` does, runs one untimed iteration (the
compiles, the first resets), then ``--iterations`` timed ones, and reports policy steps/s of the
whole loop and the share of it spent in the rollout. A size that fails (out of memory, say) is
reported as an error row and the others still run.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import torch

import scenes
from buddy_warp import pipeline
from buddy_warp.atomic import write_text_atomic
from buddy_warp.embedding import graph_for_clip
from buddy_warp.env import EnvConfig
from buddy_warp.errors import BuddyError, report_errors
from buddy_warp.mujoco_c import resolve_physics
from buddy_warp.rl import OnPolicyRunner, PPOConfig, RunnerConfig
from buddy_warp.rl.shaping import ShapedInteractionReward

SHAPING = 0.1


def _synchronize(device: str) -> None:
    if device.startswith("cuda"):
        torch.cuda.synchronize()


def train_rate(scene: str, agents: tuple[str, str], worlds: int, iterations: int, device: str) -> dict:
    """Policy steps/s of ``iterations`` whole PPO iterations after one untimed one."""
    from dataclasses import replace

    eig, _ = graph_for_clip(scenes.generate(scene, 0), progress=False)
    physics = resolve_physics("auto", device)
    env = pipeline.make_env(agents, eig, worlds, device, 0, replace(EnvConfig(), physics=physics))
    env = ShapedInteractionReward(env, SHAPING)
    policy = pipeline.make_policy(env, agents)
    runner = OnPolicyRunner(env, policy, PPOConfig(), RunnerConfig(iterations=1, seed=0), out_dir=None, device=device)
    rollout_s = 0.0
    collect = runner.collect

    def timed_collect(*args, **kwargs):
        nonlocal rollout_s
        _synchronize(device)
        start = time.perf_counter()
        result = collect(*args, **kwargs)
        _synchronize(device)
        rollout_s += time.perf_counter() - start
        return result

    runner.collect = timed_collect
    runner.learn(progress=False)
    rollout_s = 0.0
    runner.config.iterations = 1 + iterations
    _synchronize(device)
    start = time.perf_counter()
    runner.learn(progress=False)
    _synchronize(device)
    elapsed = time.perf_counter() - start
    steps = worlds * runner.ppo.config.steps_per_iteration * iterations
    return {
        "policy_steps_per_s": steps / elapsed,
        "rollout_fraction": rollout_s / elapsed,
        "seconds_per_iteration": elapsed / iterations,
        "physics": env.physics,
        "r_ic_last": runner.history[-1]["r_ic"],
    }


@report_errors
def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench.train", description=__doc__.split("\n\n")[0])
    parser.add_argument("--scene", default="circling", help="scene whose shipped graph is imitated")
    parser.add_argument("--agents", nargs="+", default=["stretch,stretch"], help="pairs 'A,B'")
    parser.add_argument("--worlds", nargs="+", type=int, default=[64, 512], help="batch sizes")
    parser.add_argument("--iterations", type=int, default=3, help="timed PPO iterations per size")
    parser.add_argument("--device", default="cpu", help="cpu or cuda")
    parser.add_argument("--json", help="write the rows to this file")
    args = parser.parse_args(argv)
    if args.scene not in scenes.SCENE_NAMES:
        raise BuddyError(f"--scene: unknown scene {args.scene!r}; known: {', '.join(scenes.SCENE_NAMES)}")
    pairs = [pipeline.parse_agents(a, scenes.default_agents(args.scene)) for a in args.agents]
    if any(n < 1 for n in args.worlds) or args.iterations < 1:
        raise BuddyError("--worlds and --iterations must be positive")
    pipeline.check_device(args.device)
    card = pipeline.device_card(args.device)
    head = {"device": args.device, "card": card, "iterations": args.iterations}
    torch.set_num_threads(pipeline.torch_threads(resolve_physics("auto", args.device)))
    rows = []
    print(f"{'agents':<20} {'N':>6} {'policy steps/s':>15} {'rollout share':>14} {'s/iteration':>12}")
    for agents in pairs:
        for n in args.worlds:
            row = {"scene": args.scene, "agents": list(agents), "worlds": n, "device": args.device, "card": card}
            try:
                row.update(train_rate(args.scene, agents, n, args.iterations, args.device))
                print(f"{','.join(agents):<20} {n:>6} {row['policy_steps_per_s']:>15.0f} {row['rollout_fraction']:>14.2f} "
                      f"{row['seconds_per_iteration']:>12.2f}", flush=True)
            except (RuntimeError, MemoryError) as e:  # one size failing leaves the others
                row["error"] = f"{type(e).__name__}: {e}"[:500]
                print(f"{','.join(agents):<20} {n:>6} failed: {row['error']}", flush=True)
            rows.append(row)
            if args.json:  # after every row: a run cut short keeps what it measured
                write_text_atomic(args.json, json.dumps({**head, "rows": rows}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
