"""Low-level pretraining of one body: the motor skills of its motion library, through a privileged encoder.

``python -m train.pretrain --agent go2ar`` trains, with PPO in a world of two copies of the body
(each following one person of the scene library: one clip per scene, joined end to end), the
body's ``LowLevelPolicy`` under a privileged encoder that sees the task's command. ``--task
commands`` (the default, ``buddy_warp.rl.commands``): the root velocity, turning rate and hand
targets of the retargeted demonstrations, randomised per episode; ``--task imitation``
(``buddy_warp.rl.imitation``): the IK-retargeted joint trajectories. The encoder is discarded:
``OUT/low_level.pt`` holds the low level alone (parameters, action std, observation statistics),
which ``train.transfer`` loads and fine-tunes. Checkpoints every iteration, ``--resume`` continues.
The defaults are the recipe measured to work: 20 minutes at the device's worlds, and for a body with
a gait (the go2ar) the commands task through its gait generator after a hindsight warm start.
A pretraining ends with an evaluation (``--evaluate`` runs it alone on a finished run, e.g. one
trained on a GPU, here): the mean action played in fresh worlds, its falls and, for the commands
task, how far it follows its commands beside the zero action, written to ``OUT/evaluation.json``.
``--ship`` copies a run's low level into the package, where a transfer finds it when the user has
pretrained none of their own (``--ship explicit``: for ``--pretrained FILE`` alone). The humanoid's
and the child's shipped low levels were made this way from GPU runs, and the go2ar's, which ships
explicit: transfers from it do not pay yet (``docs/results.md``).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import torch

import scenes
from buddy_warp import pipeline, pretraining
from buddy_warp.clip import InteractionClip
from buddy_warp.console import configure_output
from buddy_warp.embodiments import EMBODIMENT_NAMES, get_embodiment
from buddy_warp.errors import BuddyError, report_errors
from buddy_warp.mujoco_c import resolve_physics
from buddy_warp.rl import OnPolicyRunner, PPOConfig, RunnerConfig, hindsight
from buddy_warp.rl.runner import CHECKPOINT_NAME

DEFAULT_MINUTES = 20.0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m train.pretrain", description=__doc__.splitlines()[0])
    p.add_argument("--agent", required=True, help="embodiment name")
    p.add_argument("--task", choices=pretraining.TASKS, default="commands",
                   help="commands: follow the demonstrations' root velocity, turning rate and hand targets "
                        "(default); imitation: track the IK-retargeted joint trajectories")
    p.add_argument("--scenes", default=None, help="comma-separated scenes of the motion library (default all)")
    p.add_argument("--worlds", type=int, default=None, help="parallel worlds (default "
                   f"{pipeline.DEFAULT_WORLDS['cpu']} on the CPU, {pipeline.DEFAULT_WORLDS['cuda']} on CUDA)")
    budget = p.add_mutually_exclusive_group()
    budget.add_argument("--minutes", type=float, default=None, help=f"training time (default {DEFAULT_MINUTES:g})")
    budget.add_argument("--iterations", type=int, default=None)
    p.add_argument("--out", default=None, help="output folder (default runs/pretrain-<agent>)")
    p.add_argument("--resume", action="store_true")
    p.add_argument("--device", default="cpu")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--eval-worlds", type=int, default=16, help="worlds of the evaluation after training")
    p.add_argument("--eval-seconds", type=float, default=20.0, help="seconds each evaluation world plays")
    p.add_argument("--no-eval", action="store_true", help="skip the evaluation after training")
    p.add_argument("--evaluate", action="store_true",
                   help="only evaluate the run in --out (its last checkpoint), on --device, and write evaluation.json")
    p.add_argument("--ship", nargs="?", const="default", choices=("default", "explicit"), default=None,
                   help="only copy the low level of the run in --out into the package (buddy_warp/assets/low_levels/AGENT.pt): "
                        "default, the one train.transfer takes where runs/pretrain-AGENT/low_level.pt does not exist; "
                        "explicit, one for --pretrained FILE alone")
    p.add_argument("--gait-generator", action=argparse.BooleanOptionalAction, default=None,
                   help="act through the body's gait generator (buddy_warp.gait; default: on for the commands task of a body "
                        "with a gait); a resumed run keeps its own choice")
    p.add_argument("--warm-start", action=argparse.BooleanOptionalAction, default=None,
                   help="commands task: before PPO, fit the policy to held random actions relabelled with the motion "
                        "they produced (buddy_warp.rl.hindsight; default: on where the body acts through its gait generator)")
    p.add_argument("--no-progress", action="store_true")
    p.add_argument("--verbose", action="store_true", help="show Warp's start-up and module-load messages")
    return p


@report_errors
def main(argv: list[str] | None = None) -> None:
    args = build_parser().parse_args(argv)
    configure_output(args.verbose)
    pipeline.check_device(args.device)
    if args.worlds is None:
        args.worlds = pipeline.default_worlds(args.device)
    pipeline.check_budget(args.worlds, args.minutes, args.iterations)
    if args.agent not in EMBODIMENT_NAMES:
        raise BuddyError(f"--agent: unknown embodiment {args.agent!r}; known: {', '.join(EMBODIMENT_NAMES)}")
    if args.gait_generator is None:
        args.gait_generator = args.task == "commands" and get_embodiment(args.agent).gait is not None
    scene_names = list(scenes.SCENE_NAMES) if args.scenes is None else [s.strip() for s in args.scenes.split(",")]
    for name in scene_names:
        if name not in scenes.SCENE_NAMES:
            raise BuddyError(f"--scenes: unknown scene {name!r}; known: {', '.join(scenes.SCENE_NAMES)}")
    out = Path(args.out or f"runs/pretrain-{args.agent}")
    checkpoint = out / CHECKPOINT_NAME
    if args.ship:
        target = pretraining.ship_run(out, args.agent, library(scene_names), default=args.ship == "default")
        print(f"shipped {out / 'low_level.pt'} as {target}" + ("" if args.ship == "default" else " (for --pretrained FILE alone)"))
        return
    if checkpoint.is_file() and not args.resume and not args.evaluate:
        raise BuddyError(f"{out}: already holds a pretraining run; pass --resume or choose another --out")
    torch.set_num_threads(pipeline.torch_threads(resolve_physics("auto", args.device)))
    torch.manual_seed(args.seed)
    if args.evaluate:
        evaluate_run(args, scene_names, out)
        return

    if args.warm_start and args.task != "commands":
        raise BuddyError(f"--warm-start: only for the commands task, not --task {args.task}")
    if args.resume and checkpoint.is_file():
        args.gait_generator = bool(torch.load(checkpoint, map_location="cpu", weights_only=False).get("run", {}).get("gait_generator"))
    if args.warm_start is None:
        # measured to pay where the body trots through its generator (docs/results.md, go2ar)
        args.warm_start = args.task == "commands" and args.gait_generator
    task, policy = pretraining.make_task(args.agent, args.task, library(scene_names), args.worlds, args.device, args.seed,
                                         args.gait_generator)  # fmt: skip
    minutes = args.minutes if args.minutes is not None or args.iterations is not None else DEFAULT_MINUTES
    runner = OnPolicyRunner(
        task, policy, PPOConfig(),
        RunnerConfig(iterations=args.iterations, minutes=None if args.iterations is not None else minutes, seed=args.seed,
                     extra={"agent": args.agent, "task": args.task, "scenes": scene_names, "worlds": args.worlds,
                            "gait_generator": args.gait_generator, "warm_start": args.warm_start}),
        out_dir=out, device=args.device,
    )
    if args.resume and checkpoint.is_file():
        runner.load(checkpoint)
        print(f"resuming {out} at iteration {runner.iteration}", file=sys.stderr)
    elif args.warm_start:
        figures = hindsight.warm_start(task, policy, seed=args.seed, progress=not args.no_progress)
        print(f"hindsight warm start: {figures['samples']} samples of {figures['segments']} segments, fit loss "
              f"{figures['first_loss']:.4f} -> {figures['last_loss']:.4f}", file=sys.stderr)

    rest = task.rest_command() if args.task == "commands" else None

    def write_low_level(r: OnPolicyRunner) -> None:
        pretraining.save_low_level(out / "low_level.pt", policy, args.agent, r.iteration, r.history[-1]["mean_reward"],
                                   args.gait_generator, rest)  # fmt: skip

    runner.learn(progress=not args.no_progress, on_iteration=write_low_level)
    last = runner.history[-1] if runner.history else {}
    print(f"wrote {out / 'low_level.pt'} (iteration {runner.iteration}, tracking reward "
          f"{last.get('mean_reward', float('nan')):.3f})",
          file=sys.stderr)
    if not args.no_eval:
        evaluate_run(args, scene_names, out)


def library(scene_names: list[str]) -> list[InteractionClip]:
    """The scenes' clips (seed 0) of the body's motion library."""
    return [scenes.generate(name, 0) for name in scene_names]


def evaluate_run(args: argparse.Namespace, scene_names: list[str], out: Path) -> None:
    result = pretraining.evaluate_pretraining(out, args.agent, args.task, library(scene_names), args.eval_worlds, args.eval_seconds,
                                              args.device, args.seed + 1)
    print(f"evaluation, {result['worlds']} worlds x {result['seconds']:g} s on {args.device} ({result['physics']}): "
          f"{result['falls']} falls, {result['worlds_without_a_fall']} worlds without one, mean time to the first "
          f"fall {result['mean_time_to_first_fall_s']:.1f} s, tracking reward {result['mean_tracking_reward']:.3f}"
          f" -> {out / pretraining.EVALUATION_NAME}")
    if args.task == "commands":
        for label, figures in (("policy", result), ("zero action", result["zero_action"])):
            print(f"  {label}: {command_figures(figures)}", file=sys.stderr)


def command_figures(figures: dict) -> str:
    """One line of a commands evaluation's motion figures (``evaluate_commands``)."""
    if figures["speed_m_s"] is None:
        return "every step ended an episode"
    return (f"speed {figures['speed_m_s']:.3f} m/s (commanded {figures['commanded_speed_m_s']:.3f}), velocity error "
            f"{figures['velocity_error_m_s']:.3f} m/s, turning-rate error {figures['yaw_rate_error_rad_s']:.2f} rad/s, "
            f"hand error {figures['hand_error_m']:.3f} m, "
            + ("" if figures["gait_score"] is None else f"gait score {figures['gait_score']:.2f}, ")
            + ("" if figures.get("stride_velocity_error_m_s") is None else
               f"over strides: velocity error {figures['stride_velocity_error_m_s']:.3f} m/s, turning-rate error "
               f"{figures['stride_yaw_rate_error_rad_s']:.2f} rad/s, ")
            + f"{figures['falls']} falls")


if __name__ == "__main__":
    main()
