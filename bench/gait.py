"""What a legged body's action space allows without learning: open-loop trots of its declared gait
(``buddy_warp.baselines.trot_actions``), one per world, played through the env's physics.

    python -m bench.gait --agent go2ar --frequencies 2 3 --seconds 4

Each world plays one (frequency, swing, lift) of the sweep, the swing and the knee lift of either
sign, on both agents of a pair of the body, each world starting from the same state: the neutral
pose, the two agents 3 m apart side by side, facing the same way. Per trot: the mean forward and sideways
speed of the roots in their heading frame after the first second, and the falls. A trot that walks
without falling shows the body can: what a low level lacks then is found by exploration.
"""

from __future__ import annotations

import argparse
import itertools
import json

import torch

import scenes
from buddy_warp import pipeline
from buddy_warp.atomic import write_text_atomic
from buddy_warp.baselines import trot_actions
from buddy_warp.embodiments import EMBODIMENT_NAMES, get_embodiment
from buddy_warp.env import ROOT_LINEAR_VELOCITY
from buddy_warp.errors import BuddyError, report_errors


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m bench.gait", description=__doc__.split("\n\n")[0])
    p.add_argument("--agent", default="go2ar", help="a body that declares a gait")
    p.add_argument("--frequencies", type=float, nargs="+", default=[2.0, 3.0], help="stride frequencies (Hz)")
    p.add_argument("--amplitude", type=float, default=1.0, help="swing and lift in action units")
    p.add_argument("--seconds", type=float, default=4.0)
    p.add_argument("--json", default=None, help="where the table goes (default bench/results/gait_<agent>_cpu.json)")
    return p


@report_errors
def main(argv: list[str] | None = None) -> None:
    args = build_parser().parse_args(argv)
    if args.agent not in EMBODIMENT_NAMES:
        raise BuddyError(f"--agent: unknown embodiment {args.agent!r}; known: {', '.join(EMBODIMENT_NAMES)}")
    body = get_embodiment(args.agent)
    if not body.gait:
        raise BuddyError(f"--agent {args.agent}: declares no gait to trot")
    if not args.seconds > 1.0 or not all(f > 0 for f in args.frequencies):
        raise BuddyError("--seconds must exceed 1 and every frequency be positive")
    a = args.amplitude
    trots = list(itertools.product(args.frequencies, (a, -a), (a, -a)))
    env = pipeline.make_env((args.agent, args.agent), pipeline.placeholder_graph(scenes.generate("circling", 0)), len(trots), "cpu", 0)
    apart = []
    for y in (-1.5, 1.5):
        q = torch.tensor(body.neutral_joint_q, dtype=torch.float32)
        q[1] = y
        apart.append(q)
    obs = env.reset_to(0, (apart[0], apart[1]))
    steps, warm = round(args.seconds / env.policy_dt), round(1.0 / env.policy_dt)
    velocity = torch.zeros(len(trots), 2, dtype=torch.float64)
    falls = torch.zeros(len(trots), dtype=torch.long)
    for t in range(steps):
        action = torch.stack([torch.as_tensor(trot_actions(body, t * env.policy_dt, *trot), dtype=torch.float32) for trot in trots])
        obs, _, _, info = env.step([action, action])
        falls += info["terminated"].long()
        if t >= warm:
            for agent in range(2):
                velocity += obs["agent"][agent][:, ROOT_LINEAR_VELOCITY.start : ROOT_LINEAR_VELOCITY.start + 2].double()
    velocity /= 2 * (steps - warm)
    rows = [{"frequency_hz": f, "swing": s, "lift": lift, "forward_m_s": float(v[0]), "sideways_m_s": float(v[1]), "falls": int(n)}
            for (f, s, lift), v, n in zip(trots, velocity, falls)]  # fmt: skip
    print(f"{args.agent}: open-loop trots, 2 agents x {args.seconds:g} s each (speeds after the first second)")
    print("| Hz | swing | lift | forward m/s | sideways m/s | falls |\n| --- | --- | --- | --- | --- | --- |")
    for r in rows:
        print(f"| {r['frequency_hz']:g} | {r['swing']:+g} | {r['lift']:+g} | {r['forward_m_s']:+.3f} | "
              f"{r['sideways_m_s']:+.3f} | {r['falls']} |")
    out = args.json or f"bench/results/gait_{args.agent}_cpu.json"
    write_text_atomic(out, json.dumps({"agent": args.agent, "seconds": args.seconds, "trots": rows}, indent=2) + "\n")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
