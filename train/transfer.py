"""Interaction transfer: PPO training of a pair of embodiments on a scene's embedded interaction graph.

``python -m train.transfer --scene circling`` takes the scene's EIG (shipped with the package for the
built-in scenes, else built once and cached; ``--rebuild-eig`` builds it anew), trains the scene's
default pair with the centralized hierarchical policy for a CPU-sized default budget, checkpoints
every iteration (``--resume`` continues a killed run with nothing lost), writes ``metrics.csv`` and
TensorBoard scalars (``tensorboard/``), then the evaluation (``evaluation.json``, learning curves) and
the exports (``export.usda``, ``export.rrd``). ``--eig FILE`` imitates a given graph (e.g. from
``train.embed``) instead of the scene's. ``--demo A.bvh,B.bvh`` (or ``clip.npz``, ``interhuman:DIR:ID``;
``scenes.demo``) trains on one's own demonstration instead of a scene, its graph built once and
cached by content; ``run.json`` records where it came from. Data-parallel with ``torchrun --nproc_per_node=2 -m
train.transfer ...`` (gloo on CPU, NCCL on GPUs); rank 0 writes. The run folder's contract is
``buddy_warp.pipeline``'s.

The training reward is the env's reward (r_ic plus its regularisers, early termination on falls)
plus, unless ``--shaping 0``, the dense shaping of ``buddy_warp.rl.shaping``; the logged and
evaluated r_ic is always the env's own. The low level of each body starts from
``runs/pretrain-<body>/low_level.pt`` (``train.pretrain``) where present, else from the one shipped
with the package as the body's default (the humanoid's, the child's), else from scratch (said so).
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace
from pathlib import Path

import torch

import scenes
from buddy_warp import pipeline
from buddy_warp.console import configure_output
from buddy_warp.embedding import graph_for_clip
from buddy_warp.env import EnvConfig
from buddy_warp.errors import BuddyError, report_errors
from buddy_warp.evaluation import evaluate_run, summary_table
from buddy_warp.mujoco_c import PHYSICS, resolve_physics
from buddy_warp.rl import OnPolicyRunner, PolicyConfig, PPOConfig, RunnerConfig
from buddy_warp.rl.runner import rank, world_size
from buddy_warp.rl.shaping import ShapedInteractionReward
from scenes.demo import DEMO_AGENTS, add_demo_arguments, demo_from_args, demo_report

EIG_EDGES = 4
DEFAULT_SHAPING = 0.1


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m train.transfer", description=__doc__.splitlines()[0])
    source = p.add_mutually_exclusive_group()
    source.add_argument("--scene", default="circling", help="scene name (python -m scenes list)")
    add_demo_arguments(p, source)
    p.add_argument("--agents", default=None, help="two embodiments 'A,B' (default: the scene's pair; "
                   f"{','.join(DEMO_AGENTS)} for a --demo)")
    p.add_argument("--worlds", type=int, default=None, help="parallel worlds per process (default "
                   f"{pipeline.DEFAULT_WORLDS['cpu']} on the CPU, {pipeline.DEFAULT_WORLDS['cuda']} on CUDA)")
    budget = p.add_mutually_exclusive_group()
    budget.add_argument("--minutes", type=float, default=None, help="training minutes (default on CUDA: what is left of "
                        f"{pipeline.DEFAULT_TOTAL_MINUTES:g} min for the whole command after building, at least "
                        f"{pipeline.MIN_DEFAULT_TRAINING_MINUTES:g})")
    budget.add_argument("--iterations", type=int, default=None, help="PPO iterations instead of minutes (default on the "
                        f"CPU: {pipeline.DEFAULT_CPU_ITERATIONS})")
    p.add_argument("--out", default=None, help="run folder (default runs/<scene>-<A>-<B>)")
    p.add_argument("--resume", action="store_true", help="continue the run in --out from its checkpoint")
    p.add_argument("--device", default="cpu", help="cpu or cuda")
    p.add_argument("--physics", default="auto", choices=PHYSICS,
                   help="mujoco_c: C MuJoCo's step on every core (CPU); mujoco_warp: its Warp kernels; "
                        "auto: mujoco_c on the CPU, mujoco_warp on cuda")
    p.add_argument("--no-graph", action="store_true",
                   help="on CUDA, launch the environment step kernel by kernel instead of replaying it as a CUDA graph")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--pretrained", default=None, help="pretrained low level(s), comma-separated, or none "
                   "(default runs/pretrain-<agent>/low_level.pt where present, else the body's shipped one)")
    p.add_argument("--gait-generator", action="store_true",
                   help="a body with a gait acts through its gait generator (buddy_warp.gait; on by itself where a pretrained "
                        "low level was trained through it; a resumed run keeps its own)")
    p.add_argument("--shaping", type=float, default=DEFAULT_SHAPING,
                   help="weight of the training-only dense shaping of r_ic (buddy_warp.rl.shaping; 0: off)")
    eig = p.add_mutually_exclusive_group()
    eig.add_argument("--eig", default=None, help="an EIG file (eig.npz of train.embed) to imitate instead of "
                     "the scene's; its scene must match --scene")
    eig.add_argument("--rebuild-eig", action="store_true", help="build the scene's EIG anew instead of using "
                     "the shipped or cached one")
    p.add_argument("--eval-episodes", type=int, default=16, help="episodes per evaluated controller")
    p.add_argument("--no-eval", action="store_true", help="skip the final evaluation and exports")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.add_argument("--verbose", action="store_true", help="show Warp's start-up and module-load messages")
    return p


def check_args(args: argparse.Namespace) -> None:
    if args.worlds is None:
        args.worlds = pipeline.default_worlds(args.device)
    if args.shaping < 0:
        raise BuddyError(f"--shaping {args.shaping}: must not be negative")
    pipeline.check_budget(args.worlds, args.minutes, args.iterations)
    if args.eval_episodes < 1:
        raise BuddyError(f"--eval-episodes {args.eval_episodes}: need at least one episode")
    pipeline.check_device(args.device)
    resolve_physics(args.physics, args.device)
    if args.demo is None and args.scene not in scenes.SCENE_NAMES:
        raise BuddyError(f"--scene: unknown scene {args.scene!r}; known: {', '.join(scenes.SCENE_NAMES)}")


def scene_graph(args: argparse.Namespace, clip):
    """(graph, where it came from): ``--eig FILE`` or the graph of ``clip``, the scene's or the
    demonstration's (rank 0 first; the others then read what it cached)."""
    if args.eig is not None:
        return pipeline.given_eig(Path(args.eig), clip.scene), f"file {args.eig}"

    def build(progress: bool):
        return graph_for_clip(clip, edges=EIG_EDGES, rebuild=args.rebuild_eig and rank() == 0, progress=progress)

    if world_size() == 1:
        return build(not args.no_progress)
    import torch.distributed as dist

    if rank() == 0:
        result = build(not args.no_progress)
    dist.barrier()
    if rank() != 0:
        result = build(False)
    return result


@report_errors
def main(argv: list[str] | None = None) -> None:
    started = time.monotonic()
    args = build_parser().parse_args(argv)
    configure_output(args.verbose)
    check_args(args)
    demo = demo_from_args(args)
    clip = demo if demo is not None else scenes.generate(args.scene, 0)
    scene = clip.scene
    agents = pipeline.parse_agents(args.agents, DEMO_AGENTS if demo is not None else scenes.default_agents(scene))
    folder = pipeline.RunFolder(Path(args.out or f"runs/{scene}-{agents[0]}-{agents[1]}"))
    resuming = args.resume and folder.checkpoint_path.is_file()
    if folder.checkpoint_path.is_file() and not args.resume:
        raise BuddyError(f"{folder.path}: already holds a run; pass --resume to continue it or choose another --out")
    previous = pipeline.resumed_run(folder, scene, agents) if resuming else None
    physics = resolve_physics(args.physics, args.device)
    torch.set_num_threads(pipeline.torch_threads(physics))
    device = pipeline.init_distributed(args.device)
    seed = pipeline.seed_this_rank(args.seed)

    if demo is not None and rank() == 0:
        print("\n".join(demo_report(demo)), file=sys.stderr)
    eig, eig_origin = scene_graph(args, clip)
    if previous is not None:
        env_config, policy_config = folder.env_config(previous), folder.policy_config(previous)
    else:
        pretrained = pipeline.pretrained_paths(args.pretrained, agents)
        generator, lines = pipeline.pretrained_gait_generator(pretrained, args.gait_generator)
        if rank() == 0:
            for line in lines:
                print(line, file=sys.stderr)
        env_config, policy_config = replace(EnvConfig(), physics=physics, gait_generator=generator), PolicyConfig()
    env = pipeline.make_env(agents, eig, args.worlds, device, seed, env_config, capture=False if args.no_graph else None)
    if args.shaping > 0:
        env = ShapedInteractionReward(env, args.shaping)
    policy = pipeline.make_policy(env, agents, policy_config)
    iterations, minutes = args.iterations, args.minutes
    if previous is not None and iterations is None and minutes is None:
        # a resumed run without a new budget finishes the budget it was started with
        iterations, minutes = previous["budget"].get("iterations"), previous["budget"].get("minutes")
    if iterations is None and minutes is None:
        iterations, minutes = pipeline.default_budget(device, (time.monotonic() - started) / 60.0)
    info = pipeline.run_info(
        scene, agents, eig_origin, env_config, policy_config, PPOConfig(),
        worlds_per_process=args.worlds, processes=world_size(), seed=args.seed, device=args.device,
        card=pipeline.device_card(args.device),
        physics=env.physics, budget={"iterations": iterations, "minutes": minutes}, shaping=args.shaping,
        **({"demo": demo.meta["demo"]} if demo is not None else {}),
    )  # fmt: skip
    runner = OnPolicyRunner(
        env, policy, PPOConfig(), RunnerConfig(iterations=iterations, minutes=minutes, seed=seed, extra=info),
        out_dir=folder.path if rank() == 0 else None, device=device,
    )
    if resuming:
        runner.load(folder.checkpoint_path)
        info["low_level"] = previous.get("low_level", [])
        info["fixed_low_levels"] = previous.get("fixed_low_levels", [])
        pipeline.keep_low_levels_fixed(policy, info["fixed_low_levels"])
        if rank() == 0:
            print(f"resuming {folder.path} at iteration {runner.iteration}", file=sys.stderr)
    else:
        if args.resume:
            print(f"note: {folder.path} holds no checkpoint; starting a new run", file=sys.stderr)
        info["low_level"] = pipeline.load_pretrained_low_levels(policy, pretrained, env, seed)
        info["fixed_low_levels"] = pipeline.fixed_low_levels(policy)
        if rank() == 0:
            for line in info["low_level"]:
                print(line, file=sys.stderr)
    if rank() == 0:
        folder.write(info, eig)
        print(f"training {agents[0]} + {agents[1]} on {scene} (EIG: {eig_origin}; {env.num_worlds} worlds x "
              f"{world_size()} process(es)) into {folder.path}", file=sys.stderr)
    runner.learn(progress=not args.no_progress)
    pipeline.finish_distributed()
    if rank() != 0 or args.no_eval:
        return
    report = evaluate_run(folder.path, episodes=args.eval_episodes, device=args.device)
    # imported here: the exports need USD and rerun, which a --no-eval run (a GPU image, say) may lack
    from buddy_warp.export.runs import export_run

    written = export_run(folder.path, device=args.device, progress=not args.no_progress)
    print(pipeline.finished_run_message(folder, report, summary_table(report), written))


if __name__ == "__main__":
    main()
