"""Watch a pair live in the browser: the trained policy of a run, or a scene's IK-retargeting baseline.

``python -m train.play --run DIR`` rebuilds the run's env (one world, its own configuration and
graph) and plays its policy; ``python -m train.play --scene S [--agents A,B]`` plays the scene's
IK-retargeting baseline, PD-tracked in the simulator. Episodes run over the whole clip from its
first frame, one after another, in real time, served through Newton's viser viewer with the
demonstration's skeletons ghosted and the graph's edges drawn between the agents. The page's
address is printed; Ctrl-C stops (``buddy_warp.live`` holds the behaviour).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import torch

import scenes
from buddy_warp.console import configure_output
from buddy_warp.embedding import graph_for_clip
from buddy_warp.errors import BuddyError, report_errors
from buddy_warp.live import (
    DEFAULT_HOST,
    DEFAULT_PORT,
    check_episodes,
    check_port_free,
    close_viewer,
    ik_live,
    play,
    policy_live,
    start_viewer,
)
from buddy_warp.pipeline import check_device, given_eig, run_or_scene

DEFAULT_SCENE = "circling"


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m train.play", description=__doc__.splitlines()[0])
    p.add_argument("--run", default=None, help="train.transfer run folder: play its trained policy")
    p.add_argument("--scene", default=None, help=f"scene of the IK baseline (default: the run's, else {DEFAULT_SCENE})")
    p.add_argument("--agents", default=None, help="two embodiments 'A,B' (default: the run's, else the scene's pair)")
    p.add_argument("--seed", type=int, default=0, help="scene variant (without --run)")
    p.add_argument("--eig", default=None, help="eig.npz to use instead of the scene's graph (without --run)")
    p.add_argument("--port", type=int, default=DEFAULT_PORT, help=f"port of the page (default {DEFAULT_PORT})")
    p.add_argument("--host", default=DEFAULT_HOST,
                   help=f"address to serve on (default {DEFAULT_HOST}: this machine only; 0.0.0.0 for every interface)")
    p.add_argument("--episodes", type=int, default=None, help="stop after this many episodes (default: loop until Ctrl-C)")
    p.add_argument("--device", default="cpu", help="cpu or cuda")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.add_argument("--verbose", action="store_true", help="show Warp's start-up and module-load messages")
    return p


@report_errors
def main(argv: list[str] | None = None) -> None:
    args = build_parser().parse_args(argv)
    configure_output(args.verbose)
    check_device(args.device)
    check_episodes(args.episodes)
    check_port_free(args.host, args.port)
    if args.seed < 0:
        raise BuddyError(f"--seed {args.seed}: must be non-negative")
    folder, _, scene, agents = run_or_scene(
        args.run, args.scene, args.agents, scenes.SCENE_NAMES, scenes.default_agents, DEFAULT_SCENE
    )
    if folder is not None and args.eig is not None:
        raise BuddyError("--eig: a run is played on its own graph; drop --eig or --run")

    torch.set_num_threads(1)
    if folder is not None:
        env, controller, start = policy_live(folder, args.device)
        source = f"policy of {folder.path}"
    else:
        if args.eig is not None:
            graph = given_eig(Path(args.eig), scene)
        else:
            graph, _ = graph_for_clip(scenes.generate(scene, args.seed), progress=not args.no_progress)
        env, controller, start = ik_live(graph, agents, args.device)
        source = f"IK baseline of {scene} with {','.join(agents)}"
    viewer = start_viewer(args.host, args.port)
    try:
        print(f"{source}: open {viewer.url}  (Ctrl-C stops)", flush=True)
        finished = play(env, controller, viewer, args.episodes, start)
    finally:
        close_viewer(viewer)
    print(f"stopped after {finished} episode{'s' if finished != 1 else ''}", file=sys.stderr)


if __name__ == "__main__":
    main()
