"""Low-level pretraining of one body: the motor skills of its motion library, through a privileged encoder.

``python -m train.pretrain --agent go2ar`` trains, with PPO in a world of two copies of the body
(each following one person of the scene library: one clip per scene, joined end to end), the
body's ``LowLevelPolicy`` under a privileged encoder that sees the task's command. ``--task
commands`` (the default, ``buddy_warp.rl.commands``): the root velocity, turning rate and hand
targets of the retargeted demonstrations, randomised per episode; ``--task imitation``
(``buddy_warp.rl.imitation``): the IK-retargeted joint trajectories. The encoder is discarded:
``OUT/low_level.pt`` holds the low level alone (parameters, action std, observation statistics),
which ``train.transfer`` loads and fine-tunes. Checkpoints every iteration, ``--resume`` continues.
An imitation pretraining ends with an evaluation (``--evaluate`` runs it alone on a finished run, e.g.
one trained on a GPU, here): the mean action played in fresh worlds, its falls written to
``OUT/evaluation.json``.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import torch

import scenes
from buddy_warp import pipeline
from buddy_warp.atomic import atomic_path, write_text_atomic
from buddy_warp.clip import InteractionClip
from buddy_warp.console import configure_output
from buddy_warp.embodiments import EMBODIMENT_NAMES
from buddy_warp.errors import BuddyError, report_errors
from buddy_warp.mujoco_c import resolve_physics
from buddy_warp.retarget import ik_retarget
from buddy_warp.rl import OnPolicyRunner, PPOConfig, RunnerConfig
from buddy_warp.rl.commands import CommandTrackingTask
from buddy_warp.rl.imitation import MotionImitationTask, evaluate_imitation
from buddy_warp.rl.modules import PrivilegedImitationPolicy
from buddy_warp.rl.runner import CHECKPOINT_NAME

DEFAULT_WORLDS = 32
DEFAULT_MINUTES = 3.0
TASKS = ("commands", "imitation")


def library_clip(clips: list[InteractionClip]) -> InteractionClip:
    """The scenes' clips joined end to end: the body's motion library.

    Episodes that cross a junction see the reference jump once; they are a small share of the data.
    """
    return InteractionClip(
        positions=np.concatenate([c.positions for c in clips]),
        fps=clips[0].fps,
        scene="library",
        meta={"scenes": [c.scene for c in clips]},
        source=f"scene library ({', '.join(c.scene for c in clips)})",
    )


def save_low_level(path: Path, policy: PrivilegedImitationPolicy, agent: str, iteration: int, tracking: float) -> None:
    low = policy.low
    state = {
        "agent": agent,
        "obs_dim": low.obs_dim,
        "action_dim": low.action_dim,
        "latent_dim": low.latent_dim,
        "low_level": low.state_dict(),
        "iteration": iteration,
        "tracking_reward": tracking,
    }
    with atomic_path(path) as tmp:
        torch.save(state, tmp)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m train.pretrain", description=__doc__.splitlines()[0])
    p.add_argument("--agent", required=True, help="embodiment name")
    p.add_argument("--task", choices=TASKS, default="commands",
                   help="commands: follow the demonstrations' root velocity, turning rate and hand targets "
                        "(default); imitation: track the IK-retargeted joint trajectories")
    p.add_argument("--scenes", default=None, help="comma-separated scenes of the motion library (default all)")
    p.add_argument("--worlds", type=int, default=DEFAULT_WORLDS)
    budget = p.add_mutually_exclusive_group()
    budget.add_argument("--minutes", type=float, default=None, help=f"training time (default {DEFAULT_MINUTES:g})")
    budget.add_argument("--iterations", type=int, default=None)
    p.add_argument("--out", default=None, help="output folder (default runs/pretrain-<agent>)")
    p.add_argument("--resume", action="store_true")
    p.add_argument("--device", default="cpu")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--eval-worlds", type=int, default=16, help="worlds of the evaluation after training (imitation task)")
    p.add_argument("--eval-seconds", type=float, default=20.0, help="seconds each evaluation world plays")
    p.add_argument("--no-eval", action="store_true", help="skip the evaluation after training")
    p.add_argument("--evaluate", action="store_true",
                   help="only evaluate the run in --out (its last checkpoint), on --device, and write evaluation.json")
    p.add_argument("--no-progress", action="store_true")
    p.add_argument("--verbose", action="store_true", help="show Warp's start-up and module-load messages")
    return p


@report_errors
def main(argv: list[str] | None = None) -> None:
    args = build_parser().parse_args(argv)
    configure_output(args.verbose)
    pipeline.check_device(args.device)
    pipeline.check_budget(args.worlds, args.minutes, args.iterations)
    if args.agent not in EMBODIMENT_NAMES:
        raise BuddyError(f"--agent: unknown embodiment {args.agent!r}; known: {', '.join(EMBODIMENT_NAMES)}")
    scene_names = list(scenes.SCENE_NAMES) if args.scenes is None else [s.strip() for s in args.scenes.split(",")]
    for name in scene_names:
        if name not in scenes.SCENE_NAMES:
            raise BuddyError(f"--scenes: unknown scene {name!r}; known: {', '.join(scenes.SCENE_NAMES)}")
    out = Path(args.out or f"runs/pretrain-{args.agent}")
    checkpoint = out / CHECKPOINT_NAME
    if checkpoint.is_file() and not args.resume and not args.evaluate:
        raise BuddyError(f"{out}: already holds a pretraining run; pass --resume or choose another --out")
    torch.set_num_threads(pipeline.torch_threads(resolve_physics("auto", args.device)))
    torch.manual_seed(args.seed)
    if args.evaluate:
        if not checkpoint.is_file():
            raise BuddyError(f"{out}: no pretraining run to evaluate ({CHECKPOINT_NAME} missing)")
        evaluate_run(args, scene_names, out)
        return

    task, policy = make_task(args.agent, args.task, scene_names, args.worlds, args.device, args.seed)
    minutes = args.minutes if args.minutes is not None or args.iterations is not None else DEFAULT_MINUTES
    runner = OnPolicyRunner(
        task, policy, PPOConfig(),
        RunnerConfig(iterations=args.iterations, minutes=None if args.iterations is not None else minutes, seed=args.seed,
                     extra={"agent": args.agent, "task": args.task, "scenes": scene_names, "worlds": args.worlds}),
        out_dir=out, device=args.device,
    )
    if args.resume and checkpoint.is_file():
        runner.load(checkpoint)
        print(f"resuming {out} at iteration {runner.iteration}", file=sys.stderr)

    def write_low_level(r: OnPolicyRunner) -> None:
        save_low_level(out / "low_level.pt", policy, args.agent, r.iteration, r.history[-1]["mean_reward"])

    runner.learn(progress=not args.no_progress, on_iteration=write_low_level)
    last = runner.history[-1] if runner.history else {}
    print(f"wrote {out / 'low_level.pt'} (iteration {runner.iteration}, tracking reward "
          f"{last.get('mean_reward', float('nan')):.3f})",
          file=sys.stderr)
    if args.task == "imitation" and not args.no_eval:
        evaluate_run(args, scene_names, out)


def make_task(agent: str, task_name: str, scene_names: list[str], worlds: int, device: str, seed: int):
    """The pretraining task of ``agent`` on the scenes' motion library and its fresh policy."""
    clips = [scenes.generate(name, 0) for name in scene_names]
    clip = library_clip(clips)
    # the env needs a graph for its own bookkeeping; pretraining rewards its task, not the graph
    env = pipeline.make_env((agent, agent), pipeline.placeholder_graph(clip), worlds, device, seed)
    if task_name == "commands":
        print(f"commands from {clip.num_frames} library frames retargeted to {agent}", file=sys.stderr)
        task = CommandTrackingTask(env, clips, seed=seed)
    else:
        print(f"retargeting {clip.num_frames} library frames to {agent} by IK", file=sys.stderr)
        reference = torch.as_tensor(np.stack([ik_retarget(clip, person, agent) for person in range(2)]))
        task = MotionImitationTask(env, reference)
    policy = PrivilegedImitationPolicy(
        agent, 2, task.proprio_dim, task.reference_dim, env.action_dims[0], task.critic_obs_dim,
        init_std=env.embodiments[0].exploration_std,
    )
    return task, policy


def evaluate_run(args: argparse.Namespace, scene_names: list[str], out: Path) -> None:
    """Play the run's last policy deterministically in ``--eval-worlds`` worlds for ``--eval-seconds``
    (``evaluate_imitation``); print the falls and write ``out/evaluation.json``."""
    if args.task != "imitation":
        raise BuddyError("--evaluate: only the imitation task has an evaluation")
    if args.eval_worlds < 1 or not args.eval_seconds > 0:
        raise BuddyError(f"--eval-worlds {args.eval_worlds} / --eval-seconds {args.eval_seconds}: both must be positive")
    state = torch.load(out / CHECKPOINT_NAME, map_location=args.device, weights_only=False)
    trained = state.get("run", {})
    if (trained.get("agent"), trained.get("task")) != (args.agent, args.task):
        raise BuddyError(f"{out / CHECKPOINT_NAME}: pretraining of {trained.get('agent')} on the {trained.get('task')} "
                         f"task, not of --agent {args.agent} on --task {args.task}")
    task, policy = make_task(args.agent, args.task, scene_names, args.eval_worlds, args.device, args.seed + 1)
    policy.load_state_dict(state["policy"])
    policy.to(args.device)
    steps = max(1, round(args.eval_seconds / task.env.policy_dt))
    result = {"agent": args.agent, "iteration": int(state["iteration"]), "device": args.device,
              "physics": task.env.physics, **evaluate_imitation(task, policy, steps)}
    write_text_atomic(out / "evaluation.json", json.dumps(result, indent=2) + "\n")
    print(f"evaluation, {result['worlds']} worlds x {result['seconds']:g} s on {args.device} ({result['physics']}): "
          f"{result['falls']} falls, {result['worlds_without_a_fall']} worlds without one, mean time to the first "
          f"fall {result['mean_time_to_first_fall_s']:.1f} s, tracking reward {result['mean_tracking_reward']:.3f}"
          f" -> {out / 'evaluation.json'}")


if __name__ == "__main__":
    main()
