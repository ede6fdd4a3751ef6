"""Export a scene as a USD animation, a rerun recording and a video of the demonstration and the simulated pair.

The files hold the demonstration (two skeletons and the embedded graph's edges over time) and the
two embodiments re-enacting it in simulation, over the whole clip from its first frame. ``python -m
train.export --scene circling --usd out.usda --rrd out.rrd`` plays the IK-retargeting baseline
through the simulator (PD controllers tracking the retargeted demonstration; ``--kinematic`` poses
it without physics instead); ``--run DIR`` plays the trained policy of a ``train.transfer`` run, on
the run's own graph and env configuration. ``--video FILE.mp4`` (or ``.gif``) renders the clip
headless on the CPU (``buddy_warp.export.video``). Without ``--usd``/``--rrd``/``--video`` all three
go to ``RUN/export.{usda,rrd}`` and ``RUN/video.mp4``, or ``exports/<scene>-<A>-<B>.{usda,rrd,mp4}``.
Nothing starts a viewer unless ``--spawn`` is given.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

import torch

import scenes
from buddy_warp.console import configure_output
from buddy_warp.embedding import graph_for_clip
from buddy_warp.errors import BuddyError, report_errors
from buddy_warp.export.runs import RRD_SUFFIXES, RUN_VIDEO, USD_SUFFIXES, check_output, export_checked_run, export_scene
from buddy_warp.export.video import DEFAULT_VIDEO_SIZE, VIDEO_SUFFIXES, check_video_size
from buddy_warp.pipeline import check_device, given_eig, run_or_scene

DEFAULT_SCENE = "circling"
EXPORT_DIR = Path("exports")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m train.export", description=__doc__.splitlines()[0])
    p.add_argument("--scene", default=None, help=f"scene name (default: the run's, else {DEFAULT_SCENE})")
    p.add_argument("--agents", default=None, help="two embodiments 'A,B' (default: the run's, else the scene's pair)")
    p.add_argument("--seed", type=int, default=0, help="scene variant (without --run)")
    p.add_argument("--run", default=None, help="train.transfer run folder: export its trained policy")
    p.add_argument("--eig", default=None, help="eig.npz to use instead of the scene's graph (without --run)")
    p.add_argument("--usd", default=None, help="USD output (.usda/.usdc/.usd)")
    p.add_argument("--rrd", default=None, help="rerun recording output (.rrd)")
    p.add_argument("--video", default=None, help="video output (.mp4 or .gif), rendered on the CPU")
    p.add_argument("--video-size", default="x".join(map(str, DEFAULT_VIDEO_SIZE)),
                   help="video width x height in pixels, both even (default %(default)s)")
    p.add_argument("--kinematic", action="store_true",
                   help="pose the IK baseline without physics instead of tracking it in the simulator (without --run)")
    p.add_argument("--device", default="cpu", help="cpu or cuda")
    p.add_argument("--spawn", action="store_true", help="open the recording in the rerun viewer afterwards")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.add_argument("--verbose", action="store_true", help="show Warp's start-up and module-load messages")
    return p


def parse_size(text: str) -> tuple[int, int]:
    """``"640x360"`` -> (640, 360), checked for the encoder."""
    parts = text.lower().split("x")
    if len(parts) != 2 or not all(p.strip().isdigit() for p in parts):
        raise BuddyError(f"--video-size {text!r}: expected WIDTHxHEIGHT in pixels, e.g. 640x360")
    return check_video_size(int(parts[0]), int(parts[1]))


@report_errors
def main(argv: list[str] | None = None) -> None:
    args = build_parser().parse_args(argv)
    configure_output(args.verbose)
    check_device(args.device)
    folder, info, scene, agents = run_or_scene(
        args.run, args.scene, args.agents, scenes.SCENE_NAMES, scenes.default_agents, DEFAULT_SCENE
    )
    if folder is not None and (args.eig is not None or args.kinematic):
        raise BuddyError("--eig/--kinematic: a run is exported with its policy on its own graph; drop them or --run")
    if args.seed < 0:
        raise BuddyError(f"--seed {args.seed}: must be non-negative")
    video_size = parse_size(args.video_size)
    if args.usd is None and args.rrd is None and args.video is None:
        stem = folder.path / "export" if folder is not None else EXPORT_DIR / f"{scene}-{agents[0]}-{agents[1]}"
        args.usd, args.rrd = f"{stem}.usda", f"{stem}.rrd"
        args.video = str(folder.path / RUN_VIDEO) if folder is not None else f"{stem}.mp4"
    usd = check_output(Path(args.usd), "--usd", USD_SUFFIXES) if args.usd is not None else None
    rrd = check_output(Path(args.rrd), "--rrd", RRD_SUFFIXES) if args.rrd is not None else None
    video = check_output(Path(args.video), "--video", VIDEO_SUFFIXES) if args.video is not None else None

    torch.set_num_threads(1)
    progress = not args.no_progress
    if folder is not None:
        written = export_checked_run(folder, info, usd, rrd, args.device, progress, video, video_size)
    else:
        if args.eig is not None:
            graph, origin = given_eig(Path(args.eig), scene), f"file {args.eig}"
        else:
            graph, origin = graph_for_clip(scenes.generate(scene, args.seed), progress=progress)
        written = export_scene(
            graph, origin, agents, usd, rrd, args.seed, args.device, progress, args.kinematic, video, video_size
        )
    for kind, path in written.items():
        print(f"wrote {kind}: {path}", file=sys.stderr)
    if args.spawn and "rrd" in written:
        subprocess.Popen([sys.executable, "-m", "rerun_cli", str(written["rrd"])])


if __name__ == "__main__":
    main()
