"""Interaction transfer: PPO training of a pair of embodiments on a scene's embedded interaction graph.

``python -m train.transfer --scene circling`` builds what it lacks (the scene's EIG, cached by the
clip's content and the settings), trains the scene's default pair with the centralized hierarchical
policy for a CPU-sized default budget, checkpoints every iteration (``--resume`` continues a killed
run with nothing lost), writes ``metrics.csv`` and TensorBoard scalars (``tensorboard/``), then the
evaluation (``evaluation.json``, learning curves) and the exports (``export.usda``, ``export.rrd``).
``--eig FILE`` imitates a given graph (e.g. from ``train.embed``) instead of the scene's. Data-parallel with
``torchrun --nproc_per_node=2 -m train.transfer ...`` (gloo on CPU, NCCL on GPUs); rank 0 writes.

The training reward is the env's reward (r_ic plus its regularisers, early termination on falls)
plus, unless ``--shaping 0``, the dense shaping of ``buddy_warp.rl.shaping``; the logged and
evaluated r_ic is always the env's own. The low level of each body starts from
``runs/pretrain-<body>/low_level.pt`` (``train.pretrain``) where present, else from scratch (said so).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import sys
import time
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np
import torch

from buddy_warp.atomic import write_text_atomic
from buddy_warp.eig import EmbeddedGraph, load_eig
from buddy_warp.errors import BuddyError, report_errors
from buddy_warp.mujoco_c import PHYSICS, default_threads, resolve_physics
from buddy_warp.rl import HierarchicalActorCritic, OnPolicyRunner, PolicyConfig, PPOConfig, RunnerConfig
from buddy_warp.rl.runner import CHECKPOINT_NAME, rank, world_size
from buddy_warp.rl.shaping import ShapedInteractionReward

DEFAULT_WORLDS = 512  # the CPU step cost is mostly per launch: 512 worlds step 3.7x faster per world than 64
# Without --minutes/--iterations the whole command (EIG build where not cached, env build, training,
# evaluation, exports) aims to finish in DEFAULT_TOTAL_MINUTES; training gets what the rest leaves.
DEFAULT_TOTAL_MINUTES = 20.0
EVALUATION_RESERVE_MINUTES = 3.0
MIN_DEFAULT_TRAINING_MINUTES = 4.0
EIG_EDGES = 4
DEFAULT_SHAPING = 0.1
RUN_NAME = "run.json"
PRETRAINED_NAME = "low_level.pt"
L_WRIST, R_WRIST = 20, 21


def cache_dir() -> Path:
    """``$BUDDY_WARP_CACHE`` or ``~/.cache/buddy_warp`` (shared with the embedding's cache)."""
    return Path(os.environ.get("BUDDY_WARP_CACHE", Path.home() / ".cache" / "buddy_warp"))


def parse_agents(text: str | None, scene: str) -> tuple[str, str]:
    """``"A,B"`` -> two known embodiment names; ``None`` -> the scene's default pair."""
    import scenes
    from buddy_warp.embodiments import EMBODIMENT_NAMES

    if text is None:
        return tuple(scenes.default_agents(scene))  # type: ignore[return-value]
    names = [n.strip() for n in text.split(",")]
    if len(names) != 2 or not all(names):
        raise BuddyError(f"--agents {text!r}: expected two embodiment names, e.g. stretch,stretch")
    for name in names:
        if name not in EMBODIMENT_NAMES:
            raise BuddyError(f"--agents: unknown embodiment {name!r}; known: {', '.join(EMBODIMENT_NAMES)}")
    return names[0], names[1]


def check_scene(scene: str) -> None:
    import scenes

    if scene not in scenes.SCENE_NAMES:
        raise BuddyError(f"--scene: unknown scene {scene!r}; known: {', '.join(scenes.SCENE_NAMES)}")


def fallback_eig(clip) -> EmbeddedGraph:
    """FALLBACK graph for when the embedding module is missing: the root edge plus, per frame, the
    closest pair of wrists (one of each person). Not the learned EIG."""
    pos = clip.positions
    wrists = (L_WRIST, R_WRIST)
    pairs = np.array([(i, j) for i in wrists for j in wrists], dtype=np.int32)  # [4, 2]
    dist = np.linalg.norm(pos[:, 1, pairs[:, 1]] - pos[:, 0, pairs[:, 0]], axis=-1)  # [T, 4]
    closest = pairs[dist.argmin(axis=1)]  # [T, 2]
    edge_index = np.stack([np.zeros_like(closest), closest], axis=1)  # [T, 2, 2], edge 0 = root
    return EmbeddedGraph.from_edges(clip, edge_index)


def scene_eig(scene: str, seed: int = 0, progress: bool = True) -> tuple[EmbeddedGraph, str]:
    """The scene's EIG, built once and cached by the clip's content hash and the settings.

    Returns the graph and how it was made (``"build_eig"`` or ``"fallback-root-closest-wrists"``).
    """
    import scenes

    clip = scenes.generate(scene, seed)
    try:
        from buddy_warp.embedding import EmbedConfig, build_eig
    except ImportError:
        build_eig = None
    method = "build_eig" if build_eig is not None else "fallback-root-closest-wrists"
    settings = {"fps": clip.fps, "scene": clip.scene, "edges": EIG_EDGES, "method": method}
    if build_eig is not None:
        settings["embed_config"] = repr(EmbedConfig())  # a changed embedding configuration rebuilds
    digest = hashlib.sha1(np.ascontiguousarray(clip.positions).tobytes())
    digest.update(json.dumps(settings, sort_keys=True).encode())
    path = cache_dir() / f"eig-{scene}-{digest.hexdigest()[:16]}.npz"
    if path.is_file():
        return load_eig(path), method
    if build_eig is not None:
        print(f"building the {scene} EIG (once; cached in {path})", file=sys.stderr)
        eig = build_eig(clip, edges=EIG_EDGES, progress=progress and rank() == 0)
    else:
        print(
            "note: buddy_warp.embedding.build_eig is not available; using the FALLBACK graph "
            "(root edge + closest wrist pair per frame)",
            file=sys.stderr,
        )
        eig = fallback_eig(clip)
    if rank() == 0:
        eig.save(path)
    return eig, method


def given_eig(path: Path, scene: str) -> EmbeddedGraph:
    """An EIG file given by the user, checked to be of ``scene``."""
    if not path.is_file():
        raise BuddyError(f"--eig {path}: no such file")
    eig = load_eig(path)
    if eig.clip.scene != scene:
        raise BuddyError(f"--eig {path}: holds scene {eig.clip.scene!r}, not --scene {scene!r}")
    return eig


def torch_threads(physics: str) -> int:
    """Torch threads of a training process: with mujoco_c, this process's share of the cores (the
    physics and the PPO update take turns, and the update runs 1.4x faster on two cores); with
    mujoco_warp one (Warp runs a CPU kernel on one thread; a second torch thread only contends)."""
    return default_threads() if physics == "mujoco_c" else 1


def make_env(agents: tuple[str, str], eig: EmbeddedGraph, worlds: int, device: str, seed: int, **kwargs: Any):
    from buddy_warp.env import InteractionEnv

    return InteractionEnv(agents=agents, eig=eig, num_worlds=worlds, device=device, seed=seed, **kwargs)


def make_policy(env, agents: tuple[str, str], config: PolicyConfig | None = None) -> HierarchicalActorCritic:
    """The hierarchy for ``env``: each low level reads its own body's proprioceptive prefix."""
    from buddy_warp.rl.imitation import proprioceptive_dims

    return HierarchicalActorCritic(
        agents, env.obs_dims, env.action_dims, env.critic_obs_dim, config or PolicyConfig(), proprioceptive_dims(env)
    )


def default_pretrained_path(agent: str) -> Path:
    return Path("runs") / f"pretrain-{agent}" / PRETRAINED_NAME


def load_pretrained_low_levels(policy: HierarchicalActorCritic, paths: dict[str, Path]) -> list[str]:
    """Load each morphology's pretrained low level (parameters, log-std, observation statistics)
    where its file exists; returns one line per morphology saying what happened."""
    lines = []
    for name, low in policy.low_level.items():
        path = paths.get(name)
        if path is None or not path.is_file():
            lines.append(f"{name}: no pretrained low level ({path}); training it from scratch")
            continue
        state = torch.load(path, map_location="cpu", weights_only=False)
        if (state["obs_dim"], state["action_dim"], state["latent_dim"]) != (low.obs_dim, low.action_dim, low.latent_dim):
            raise BuddyError(f"{path}: pretrained low level does not fit {name} (observation/action/latent sizes differ)")
        low.load_state_dict(state["low_level"])
        lines.append(f"{name}: loaded pretrained low level {path}")
    return lines


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m train.transfer", description=__doc__.splitlines()[0])
    p.add_argument("--scene", default="circling", help="scene name (python -m scenes list)")
    p.add_argument("--agents", default=None, help="two embodiments 'A,B' (default: the scene's pair)")
    p.add_argument("--worlds", type=int, default=DEFAULT_WORLDS, help="parallel worlds per process")
    budget = p.add_mutually_exclusive_group()
    budget.add_argument("--minutes", type=float, default=None, help="training minutes (default: what is left of "
                        f"{DEFAULT_TOTAL_MINUTES:g} min for the whole command after building, at least "
                        f"{MIN_DEFAULT_TRAINING_MINUTES:g})")
    budget.add_argument("--iterations", type=int, default=None, help="PPO iterations instead of minutes")
    p.add_argument("--out", default=None, help="run folder (default runs/<scene>-<A>-<B>)")
    p.add_argument("--resume", action="store_true", help="continue the run in --out from its checkpoint")
    p.add_argument("--device", default="cpu", help="cpu or cuda")
    p.add_argument("--physics", default="auto", choices=PHYSICS,
                   help="mujoco_c: C MuJoCo's step on every core (CPU); mujoco_warp: its Warp kernels; "
                        "auto: mujoco_c on the CPU, mujoco_warp on cuda")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--pretrained", default=None, help="pretrained low level(s), comma-separated "
                   "(default runs/pretrain-<agent>/low_level.pt where present)")
    p.add_argument("--shaping", type=float, default=DEFAULT_SHAPING,
                   help="weight of the training-only dense shaping of r_ic (buddy_warp.rl.shaping; 0: off)")
    p.add_argument("--eig", default=None, help="an EIG file (eig.npz of train.embed) to imitate instead of "
                   "building the scene's; its scene must match --scene")
    p.add_argument("--eval-episodes", type=int, default=16, help="episodes per evaluated controller")
    p.add_argument("--no-eval", action="store_true", help="skip the final evaluation and exports")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p


def check_args(args: argparse.Namespace) -> None:
    if getattr(args, "shaping", 0.0) < 0:
        raise BuddyError(f"--shaping {args.shaping}: must not be negative")
    if args.worlds < 1:
        raise BuddyError(f"--worlds {args.worlds}: need at least one world")
    if args.minutes is not None and not args.minutes > 0:
        raise BuddyError(f"--minutes {args.minutes}: must be positive")
    if args.iterations is not None and args.iterations < 1:
        raise BuddyError(f"--iterations {args.iterations}: must be at least 1")
    if args.device not in ("cpu", "cuda") and not args.device.startswith("cuda:"):
        raise BuddyError(f"--device {args.device!r}: expected cpu or cuda")
    if args.device.startswith("cuda") and not torch.cuda.is_available():
        raise BuddyError(f"--device {args.device}: CUDA is not available on this machine")
    resolve_physics(getattr(args, "physics", "auto"), args.device)


def init_distributed(device: str) -> str:
    """Join the torchrun process group when launched by torchrun; returns this rank's device."""
    if int(os.environ.get("WORLD_SIZE", "1")) <= 1:
        return device
    import torch.distributed as dist

    backend = "nccl" if device.startswith("cuda") else "gloo"
    dist.init_process_group(backend=backend)
    if device.startswith("cuda"):
        local = int(os.environ.get("LOCAL_RANK", "0"))
        torch.cuda.set_device(local)
        return f"cuda:{local}"
    return device


@report_errors
def main(argv: list[str] | None = None) -> None:
    started = time.monotonic()
    args = build_parser().parse_args(argv)
    check_args(args)
    check_scene(args.scene)
    agents = parse_agents(args.agents, args.scene)
    out = Path(args.out or f"runs/{args.scene}-{agents[0]}-{agents[1]}")
    checkpoint = out / CHECKPOINT_NAME
    if checkpoint.is_file() and not args.resume:
        raise BuddyError(f"{out}: already holds a run; pass --resume to continue it or choose another --out")
    physics = resolve_physics(args.physics, args.device)
    torch.set_num_threads(torch_threads(physics))
    device = init_distributed(args.device)
    torch.manual_seed(args.seed)  # the same initial parameters on every rank (rank 0's are broadcast anyway)
    seed = args.seed + 1000 * rank()

    if args.eig is not None:
        eig, eig_method = given_eig(Path(args.eig), args.scene), f"file {args.eig}"
    elif world_size() > 1:
        import torch.distributed as dist

        # rank 0 builds (or reads) the cached EIG first; the others then read the cache
        if rank() == 0:
            eig, eig_method = scene_eig(args.scene)
        dist.barrier()
        if rank() != 0:
            eig, eig_method = scene_eig(args.scene, progress=False)
    else:
        eig, eig_method = scene_eig(args.scene)
    env = make_env(agents, eig, args.worlds, device, seed, physics=physics)
    if args.shaping > 0:
        env = ShapedInteractionReward(env, args.shaping)
    policy = make_policy(env, agents)
    iterations, minutes = args.iterations, args.minutes
    if args.resume and checkpoint.is_file() and iterations is None and minutes is None:
        # a resumed run without a new budget finishes the budget it was started with
        budget = torch.load(checkpoint, map_location="cpu", weights_only=False)["run"].get("budget", {})
        iterations, minutes = budget.get("iterations"), budget.get("minutes")
    if iterations is None and minutes is None:
        spent = (time.monotonic() - started) / 60.0
        minutes = round(max(MIN_DEFAULT_TRAINING_MINUTES, DEFAULT_TOTAL_MINUTES - EVALUATION_RESERVE_MINUTES - spent), 2)
        if world_size() > 1:
            import torch.distributed as dist

            agreed = torch.tensor(minutes, device=device)
            dist.broadcast(agreed, src=0)  # every rank must stop at the same iteration
            minutes = float(agreed)
    run_info = {
        "scene": args.scene,
        "agents": list(agents),
        "worlds_per_process": args.worlds,
        "processes": world_size(),
        "seed": args.seed,
        "device": args.device,
        "physics": env.physics,
        "eig": eig_method,
        "budget": {"iterations": iterations, "minutes": minutes},
        "shaping": args.shaping,
        "policy_config": asdict(PolicyConfig()),
        "ppo_config": asdict(PPOConfig()),
        "metrics": "metrics.csv and TensorBoard scalars in tensorboard/",
    }
    runner = OnPolicyRunner(
        env, policy, PPOConfig(), RunnerConfig(iterations=iterations, minutes=minutes, seed=seed, extra=run_info),
        out_dir=out if rank() == 0 else None, device=device,
    )
    if args.resume and checkpoint.is_file():
        previous = torch.load(checkpoint, map_location="cpu", weights_only=False)["run"]
        if previous.get("scene") != args.scene or previous.get("agents") != list(agents):
            raise BuddyError(
                f"{checkpoint}: holds {previous.get('scene')} with {previous.get('agents')}, not {args.scene} "
                f"with {list(agents)}; choose another --out"
            )
        runner.load(checkpoint)
        print(f"resuming {out} at iteration {runner.iteration}", file=sys.stderr)
    else:
        if args.resume:
            print(f"note: {out} holds no checkpoint; starting a new run", file=sys.stderr)
        if args.pretrained:
            files = [Path(p) for p in args.pretrained.split(",")]
            paths = {}
            for path in files:
                if not path.is_file():
                    raise BuddyError(f"--pretrained {path}: no such file")
                paths[torch.load(path, map_location="cpu", weights_only=False)["agent"]] = path
        else:
            paths = {name: default_pretrained_path(name) for name in set(agents)}
        run_info["low_level"] = load_pretrained_low_levels(policy, paths)
        if rank() == 0:
            for line in run_info["low_level"]:
                print(line, file=sys.stderr)
    if rank() == 0:
        out.mkdir(parents=True, exist_ok=True)
        write_text_atomic(out / RUN_NAME, json.dumps(run_info, indent=2) + "\n")
        eig.save(out / "eig.npz")
        print(f"training {agents[0]} + {agents[1]} on {args.scene} ({eig_method} EIG, {env.num_worlds} worlds x "
              f"{world_size()} process(es)); metrics: {out / 'metrics.csv'}, tensorboard --logdir {out}", file=sys.stderr)
    runner.learn(progress=not args.no_progress)
    if world_size() > 1:
        import torch.distributed as dist

        dist.barrier()
        dist.destroy_process_group()
    if rank() != 0 or args.no_eval:
        return
    from train.evaluate import evaluate_run, export_run

    evaluate_run(out, episodes=args.eval_episodes, json_path=out / "evaluation.json", device=args.device)
    export_run(out)


if __name__ == "__main__":
    main()
