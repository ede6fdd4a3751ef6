"""Command line of the scenes: list the built-in scenes, export a clip as a demonstration ``.npz``.

    python -m scenes list
    python -m scenes export --scene handshake --seed 3 --out handshake.npz
    python -m scenes export --interhuman DIR --clip 1234 --canonical --out clip.npz
    python -m scenes export --bvh subject1.bvh subject2.bvh --out clip.npz
    python -m scenes export --demo subject1.bvh,subject2.bvh --demo-start 2 --demo-end 12 --out clip.npz

``--demo`` takes the spec of ``train.transfer --demo`` (``scenes.demo``): resampled to the project's
frame rate, cropped, in the canonical frame; its notes and plausibility figures go to stderr.
"""

from __future__ import annotations

import argparse
import sys

from buddy_warp.errors import report_errors

import scenes
from scenes.demo import add_demo_arguments, demo_from_args, demo_report, parse_units


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m scenes", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    sub.add_parser("list", help="print the built-in scene names, one a line")
    export = sub.add_parser("export", help="write one clip (built-in, InterHuman or BVH) as .npz")
    source = export.add_mutually_exclusive_group(required=True)
    source.add_argument("--scene", help="a built-in scene (see: python -m scenes list)")
    source.add_argument("--interhuman", metavar="DIR", help="an InterHuman folder holding person1/ and person2/")
    source.add_argument("--bvh", nargs=2, metavar=("A.bvh", "B.bvh"), help="two BVH files, person 1 then person 2")
    add_demo_arguments(export, source)
    export.add_argument("--seed", type=int, default=0, help="variant of a built-in scene (default 0)")
    export.add_argument("--clip", help="InterHuman clip id (the file name without .npy)")
    export.add_argument("--canonical", action="store_true", help="feet on the floor, person 1 at the origin facing +X")
    export.add_argument("--out", required=True, help="output .npz path (written atomically)")
    return parser


@report_errors
def main(argv: list[str] | None = None) -> None:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command == "list":
        print("\n".join(scenes.SCENE_NAMES))
        return
    clip = demo_from_args(args)
    if clip is not None:
        print("\n".join(demo_report(clip)), file=sys.stderr)
    elif args.scene is not None:
        clip = scenes.generate(args.scene, args.seed)
    elif args.interhuman is not None:
        if args.clip is None:
            parser.error("--interhuman needs --clip ID")
        from scenes.interhuman import load_interhuman

        clip = load_interhuman(args.interhuman, args.clip, canonical=args.canonical)
    else:
        from scenes.bvh import load_bvh_pair, load_joint_map

        joint_map = load_joint_map(args.joint_map) if args.joint_map else None
        clip = load_bvh_pair(args.bvh[0], args.bvh[1], joint_map, parse_units(args.units), args.up, canonical=args.canonical)
    path = clip.save(args.out)
    print(f"wrote {path}: {clip.scene}, {clip.num_frames} frames at {clip.fps:g} fps ({clip.duration:.1f} s)")


if __name__ == "__main__":
    main()
