"""Policy steps/s of the whole environment step (physics, EIG reward, observations, resets).

    python -m bench.env --device cuda --agents humanoid,humanoid stretch,stretch --worlds 64 1024 4096 --json FILE

Each pair runs ``InteractionEnv.step`` with zero actions on the circling scene, imitating a fixed
four-edge graph (the root edge, both wrists, the head): 5 warm-up steps, then ``--steps`` timed
policy steps (each ``decimation`` sim steps). Each row also times the physics alone (the
``decimation`` solver steps of a policy step; on CUDA captured as Newton's examples capture them)
and gives the step's fraction of that physics-only rate; on CUDA also the step launched kernel by
kernel (``uncaptured``; the default replays it as a CUDA graph). ``torch ops/step``: the torch
operations one step runs besides the physics and the Warp kernels (views left out), each a kernel
launch on a GPU, counted on the uncaptured step. A size that fails (out of memory, say)
is reported as an error row and the others still run. ``bench.sim`` times the bare physics batch.
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np

from bench.sim import DEFAULT_PAIR, time_env_steps
from buddy_warp.atomic import write_text_atomic
from buddy_warp.errors import BuddyError, report_errors
from buddy_warp.pipeline import device_card, parse_agents


def four_edge_graph():
    """The circling clip with the root edge, both wrists and the head as its edges in every frame."""
    import scenes
    from buddy_warp import skeleton
    from buddy_warp.eig import EmbeddedGraph

    clip = scenes.generate("circling", 0)
    j = skeleton.JOINT_INDEX
    edges = np.array([(0, 0), (j["r_wrist"], j["r_wrist"]), (j["l_wrist"], j["l_wrist"]), (j["head"], j["head"])], np.int32)
    return EmbeddedGraph.from_edges(clip, np.broadcast_to(edges, (clip.num_frames, 4, 2)).copy())


def physics_only_seconds(env, warmup: int, steps: int) -> float:
    """Seconds of ``steps`` policy steps' worth of solver steps alone (captured on CUDA)."""
    import time

    import warp as wp

    from buddy_warp.capture import is_cuda

    sim_steps = 2 * ((env.decimation + 1) // 2)  # even: the captured graph ends in its buffers

    def simulate() -> None:
        for _ in range(sim_steps):
            env.solver.step(env.state_0, env.state_1, env.control, None, env.sim_dt)
            env.state_0, env.state_1 = env.state_1, env.state_0

    graph = None
    if is_cuda(env.device):
        simulate()
        with wp.ScopedCapture(device=env.device) as capture:
            simulate()
        graph = capture.graph
    run = (lambda: wp.capture_launch(graph)) if graph is not None else simulate
    for _ in range(warmup):
        run()
    wp.synchronize()
    start = time.perf_counter()
    for _ in range(steps):
        run()
    wp.synchronize()
    return (time.perf_counter() - start) * env.decimation / sim_steps


def torch_ops_per_step(env, steps: int = 3) -> float:
    """Mean number of torch operations (views left out) in one uncaptured ``env.step``."""
    import torch
    from torch.utils._python_dispatch import TorchDispatchMode

    class Count(TorchDispatchMode):
        ops = 0

        def __torch_dispatch__(self, func, types, args=(), kwargs=None):
            view = any(r.alias_info is not None and not r.alias_info.is_write for r in func._schema.returns)
            self.ops += not view
            return func(*args, **(kwargs or {}))

    zero = [torch.zeros(env.num_worlds, n, device=env.device) for n in env.action_dims]
    with Count() as count:
        for _ in range(steps):
            env.step(zero)
    return count.ops / steps


def env_rate(agents: tuple[str, str], eig, worlds: int, steps: int, device: str) -> dict:
    from buddy_warp.env import InteractionEnv

    env = InteractionEnv(agents=agents, eig=eig, num_worlds=worlds, device=device)
    env.reset()
    elapsed = time_env_steps(env, 5, steps)
    row = {
        "policy_steps_per_s": worlds * steps / elapsed,
        "world_sim_steps_per_s": worlds * steps * env.decimation / elapsed,
        "physics": env.physics,
        "captured": env.captured,
    }
    plain = env
    if env.captured:
        plain = InteractionEnv(agents=agents, eig=eig, num_worlds=worlds, device=device, capture=False)
        plain.reset()
        row["uncaptured_policy_steps_per_s"] = worlds * steps / time_env_steps(plain, 5, steps)
    row["torch_ops_per_step"] = torch_ops_per_step(plain)
    physics = worlds * steps / physics_only_seconds(plain, 5, steps)
    row["physics_only_policy_steps_per_s"] = physics
    row["fraction_of_physics_only"] = row["policy_steps_per_s"] / physics
    return row


@report_errors
def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench.env", description=__doc__.split("\n\n")[0])
    parser.add_argument("--agents", nargs="+", default=["humanoid,humanoid", "stretch,stretch"], help="pairs 'A,B'")
    parser.add_argument("--worlds", nargs="+", type=int, default=[64, 1024], help="batch sizes")
    parser.add_argument("--steps", type=int, default=60, help="timed policy steps per size")
    parser.add_argument("--device", default="cpu", help="cpu or cuda")
    parser.add_argument("--json", help="write the rows to this file")
    args = parser.parse_args(argv)
    pairs = [parse_agents(a, DEFAULT_PAIR) for a in args.agents]
    if any(n < 1 for n in args.worlds) or args.steps < 1:
        raise BuddyError("--worlds and --steps must be positive")
    eig = four_edge_graph()
    head = {"device": args.device, "card": device_card(args.device), "steps": args.steps}
    rows = []
    columns = (("uncaptured_policy_steps_per_s", "uncaptured", 11), ("physics_only_policy_steps_per_s", "physics only", 13),
               ("torch_ops_per_step", "torch ops/step", 15))
    print(f"{'agents':<22} {'N':>6} {'policy steps/s':>15} {'sim world-steps/s':>18}" + "".join(f" {t:>{w}}" for _, t, w in columns))
    for agents in pairs:
        for n in args.worlds:
            row = {"agents": list(agents), "worlds": n, "device": args.device}
            try:
                row.update(env_rate(agents, eig, n, args.steps, args.device))
                extra = "".join(
                    f" {row[k]:>{w}.0f}" if k in row else f" {'-':>{w}}"
                    for k, _, w in columns
                )
                print(f"{','.join(agents):<22} {n:>6} {row['policy_steps_per_s']:>15.0f} {row['world_sim_steps_per_s']:>18.0f}{extra}", flush=True)
            except (RuntimeError, MemoryError) as e:  # one size failing leaves the others
                row["error"] = f"{type(e).__name__}: {e}"[:500]
                print(f"{','.join(agents):<22} {n:>6} failed: {row['error']}", flush=True)
            rows.append(row)
            if args.json:  # after every row: a run cut short keeps what it measured
                write_text_atomic(args.json, json.dumps({**head, "rows": rows}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
