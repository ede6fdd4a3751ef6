"""Command line of the scenes: list the built-in scenes, export a clip as a demonstration ``.npz``.

    python -m scenes list
    python -m scenes export --scene handshake --seed 3 --out handshake.npz
    python -m scenes export --interhuman DIR --clip 1234 --canonical --out clip.npz
    python -m scenes export --bvh subject1.bvh subject2.bvh --out clip.npz
"""

from __future__ import annotations

import argparse

from buddy_warp.errors import report_errors

import scenes


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m scenes", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    sub.add_parser("list", help="print the built-in scene names, one a line")
    export = sub.add_parser("export", help="write one clip (built-in, InterHuman or BVH) as .npz")
    source = export.add_mutually_exclusive_group(required=True)
    source.add_argument("--scene", help="a built-in scene (see: python -m scenes list)")
    source.add_argument("--interhuman", metavar="DIR", help="an InterHuman folder holding person1/ and person2/")
    source.add_argument("--bvh", nargs=2, metavar=("A.bvh", "B.bvh"), help="two BVH files, person 1 then person 2")
    export.add_argument("--seed", type=int, default=0, help="variant of a built-in scene (default 0)")
    export.add_argument("--clip", help="InterHuman clip id (the file name without .npy)")
    export.add_argument("--canonical", action="store_true", help="feet on the floor, person 1 at the origin facing +X")
    export.add_argument("--units", default="auto", help="BVH units: auto, m, cm, mm, in, or metres per unit (default auto)")
    export.add_argument("--up", default="auto", choices=("auto", "y", "z"), help="BVH up axis (default auto)")
    export.add_argument("--out", required=True, help="output .npz path (written atomically)")
    return parser


def _units(text: str) -> str | float:
    try:
        return float(text)
    except ValueError:
        return text


@report_errors
def main(argv: list[str] | None = None) -> None:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command == "list":
        print("\n".join(scenes.SCENE_NAMES))
        return
    if args.scene is not None:
        clip = scenes.generate(args.scene, args.seed)
    elif args.interhuman is not None:
        if args.clip is None:
            parser.error("--interhuman needs --clip ID")
        from scenes.interhuman import load_interhuman

        clip = load_interhuman(args.interhuman, args.clip, canonical=args.canonical)
    else:
        from scenes.bvh import load_bvh_pair

        clip = load_bvh_pair(args.bvh[0], args.bvh[1], units=_units(args.units), up=args.up, canonical=args.canonical)
    path = clip.save(args.out)
    print(f"wrote {path}: {clip.scene}, {clip.num_frames} frames at {clip.fps:g} fps ({clip.duration:.1f} s)")


if __name__ == "__main__":
    main()
