"""What a legged body's action space allows without learning: open-loop trots of its declared gait,
one per world, played through the env's physics.

    python -m bench.gait --agent go2ar --frequencies 2 3 --seconds 4
    python -m bench.gait --agent go2ar --generator

By default each world plays one (frequency, swing, lift) of the sweep in the joints' own action space
(``buddy_warp.gait.trot_actions``: the swing and the knee lift of either sign). With ``--generator``
each world holds one set of the gait generator's amplitudes (``buddy_warp.gait``: swing, turn, lateral,
lift, at the body's stride frequency) on its action columns: the map from those columns to the root's
motion that a low level built on them has to learn. Both agents of a pair of the body play it, each
world starting from the same state: the neutral pose, the two agents 3 m apart side by side, facing
the same way. Per trot: the mean forward and sideways speed and turning rate of the roots in their
heading frame after the first second, and the falls. A trot that walks without falling shows the
body can: what a low level lacks then is found by exploration.
"""

from __future__ import annotations

import argparse
import itertools
import json

import torch

import scenes
from buddy_warp import pipeline
from buddy_warp.atomic import write_text_atomic
from buddy_warp.embodiments import EMBODIMENT_NAMES, get_embodiment
from buddy_warp.env import ROOT_ANGULAR_VELOCITY, ROOT_LINEAR_VELOCITY, EnvConfig, InteractionEnv
from buddy_warp.errors import BuddyError, report_errors
from buddy_warp.gait import GAIT_COLUMNS, trot_actions

#: the generator's amplitude sets of ``--generator`` (swing, turn, lateral, lift), each a motion
GENERATOR_SWEEP: tuple[tuple[float, float, float, float], ...] = (
    (0.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0),
    (0.3, 0.0, 0.0, 0.3), (0.6, 0.0, 0.0, 0.6), (1.0, 0.0, 0.0, 1.0), (-1.0, 0.0, 0.0, 1.0),
    (0.0, 0.5, 0.0, 1.0), (0.0, -0.5, 0.0, 1.0),
    (0.0, 0.0, 0.3, 1.0), (0.0, 0.0, -0.3, 1.0), (0.0, 0.0, 0.5, 1.0), (0.0, 0.0, -0.5, 1.0),
    (0.5, 0.3, 0.0, 1.0),
)  # fmt: skip


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m bench.gait", description=__doc__.split("\n\n")[0])
    p.add_argument("--agent", default="go2ar", help="a body that declares a gait")
    p.add_argument("--generator", action="store_true", help="play the gait generator's amplitudes instead of joint trots")
    p.add_argument("--frequencies", type=float, nargs="+", default=[2.0, 3.0], help="stride frequencies of the joint trots (Hz)")
    p.add_argument("--amplitude", type=float, default=1.0, help="swing and lift of the joint trots in action units")
    p.add_argument("--seconds", type=float, default=4.0)
    p.add_argument("--json", default=None,
                   help="where the table goes (default bench/results/gait_<agent>_cpu.json, gait_generator_<agent>_cpu.json)")
    return p


def play(env: InteractionEnv, actions, seconds: float) -> tuple[torch.Tensor, torch.Tensor]:
    """Play ``actions(t)`` -> [W, action_dim] on both agents from 3 m apart: per world the mean
    (forward, sideways, turning rate) of the two roots after the first second [W, 3] and the falls [W]."""
    body = env.embodiments[0]
    apart = []
    for y in (-1.5, 1.5):
        q = torch.tensor(body.neutral_joint_q, dtype=torch.float32)
        q[1] = y
        apart.append(q)
    obs = env.reset_to(0, (apart[0], apart[1]))
    steps, warm = round(seconds / env.policy_dt), round(1.0 / env.policy_dt)
    motion = torch.zeros(env.num_worlds, 3, dtype=torch.float64)
    falls = torch.zeros(env.num_worlds, dtype=torch.long)
    for t in range(steps):
        action = actions(t)
        obs, _, _, info = env.step([action, action])
        falls += info["terminated"].long()
        if t >= warm:
            for agent in range(2):
                own = obs["agent"][agent]
                motion[:, :2] += own[:, ROOT_LINEAR_VELOCITY.start : ROOT_LINEAR_VELOCITY.start + 2].double()
                motion[:, 2] += own[:, ROOT_ANGULAR_VELOCITY.start + 2].double()
    return motion / (2 * (steps - warm)), falls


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
    graph = pipeline.placeholder_graph(scenes.generate("circling", 0))
    if args.generator:
        sets = torch.tensor(GENERATOR_SWEEP)
        env = pipeline.make_env((args.agent, args.agent), graph, len(sets), "cpu", 0, EnvConfig(gait_generator=True))
        action = torch.cat((torch.zeros(len(sets), env.joint_dims[0]), sets), dim=1)
        motion, falls = play(env, lambda t: action, args.seconds)
        keys = [dict(zip(GAIT_COLUMNS, row)) for row in GENERATOR_SWEEP]
        title = f"{args.agent}: the gait generator's amplitudes held at {body.gait_frequency:g} Hz"
        out = args.json or f"bench/results/gait_generator_{args.agent}_cpu.json"
    else:
        a = args.amplitude
        trots = list(itertools.product(args.frequencies, (a, -a), (a, -a)))
        # the joints' own action space: the sweep's frequencies are not the gait generator's
        env = pipeline.make_env((args.agent, args.agent), graph, len(trots), "cpu", 0, EnvConfig(gait_generator=False))

        def joint_trots(t: int) -> torch.Tensor:
            return torch.stack([torch.as_tensor(trot_actions(body, t * env.policy_dt, *trot), dtype=torch.float32) for trot in trots])

        motion, falls = play(env, joint_trots, args.seconds)
        keys = [{"frequency_hz": f, "swing": s, "lift": lift} for f, s, lift in trots]
        title = "open-loop joint trots"
        out = args.json or f"bench/results/gait_{args.agent}_cpu.json"
    rows = [{**k, "forward_m_s": float(m[0]), "sideways_m_s": float(m[1]), "turn_rad_s": float(m[2]), "falls": int(n)}
            for k, m, n in zip(keys, motion, falls)]  # fmt: skip
    names = list(keys[0])
    print(f"{title}, 2 agents x {args.seconds:g} s each (motion after the first second)")
    print("| " + " | ".join(names) + " | forward m/s | sideways m/s | turn rad/s | falls |")
    print("|" + " --- |" * (len(names) + 4))
    for r in rows:
        print("| " + " | ".join(f"{r[n]:+g}" if n != "frequency_hz" else f"{r[n]:g}" for n in names)
              + f" | {r['forward_m_s']:+.3f} | {r['sideways_m_s']:+.3f} | {r['turn_rad_s']:+.3f} | {r['falls']} |")  # fmt: skip
    write_text_atomic(out, json.dumps({"agent": args.agent, "seconds": args.seconds, "generator": args.generator,
                                       "trots": rows}, indent=2) + "\n")  # fmt: skip
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
