"""A user's own demonstration, named by one spec: two BVH files, a clip ``.npz`` or an InterHuman clip.

``load_demo(spec)`` reads ``"A.bvh,B.bvh"`` (person 1, person 2), ``"clip.npz"`` (a clip file,
``buddy_warp.clip``) or ``"interhuman:DIR:ID"``, resamples it to the project's frame rate, crops
it to ``[start, end]`` seconds and moves it into the canonical frame
(``scenes.interhuman.canonical_frame``). The clip's ``meta["demo"]`` records where it came from
and ``meta["notes"]`` what was decided on the way (units, up axis, resampling, overlap, dropped
frames). Every entry point that takes ``--demo`` adds its options with ``add_demo_arguments`` and
loads with ``demo_from_args``, so the three commands read a spec the same way.
"""

from __future__ import annotations

import argparse
import hashlib
import re
from pathlib import Path

import numpy as np

from buddy_warp.clip import InteractionClip, load_clip
from buddy_warp.errors import BuddyError
from scenes.bvh import load_bvh_pair, load_joint_map
from scenes.interhuman import canonical_frame, load_interhuman
from scenes.motion import FPS
from scenes.plausibility import plausibility, problems

SPEC_FORMS = "A.bvh,B.bvh | clip.npz | interhuman:DIR:ID"
#: The pair a demonstration is transferred to unless ``--agents`` says otherwise.
DEMO_AGENTS: tuple[str, str] = ("stretch", "stretch")


def _name(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.+-]", "_", text)


def _digest(paths: list[Path]) -> str:
    digest = hashlib.sha1()
    for path in paths:
        digest.update(path.read_bytes())
    return digest.hexdigest()[:16]


def _resample_positions(positions: np.ndarray, fps_in: float, fps_out: float) -> np.ndarray:
    """Joint positions [T, ...] resampled linearly over the same span: [T', ...]."""
    t_out = np.arange(int(np.floor((positions.shape[0] - 1) * fps_out / fps_in + 1e-9)) + 1) * (fps_in / fps_out)
    i0 = np.minimum(np.floor(t_out).astype(int), positions.shape[0] - 2)
    w = (t_out - i0).reshape((-1,) + (1,) * (positions.ndim - 1))
    return positions[i0] * (1 - w) + positions[i0 + 1] * w


def load_demo(
    spec: str,
    start: float | None = None,
    end: float | None = None,
    joint_map: dict[str, str] | None = None,
    units: str | float = "auto",
    up: str = "auto",
) -> InteractionClip:
    """The demonstration ``spec`` names (see the module docstring) as a clip [T, 2, 22, 3] at
    ``scenes.motion.FPS``, cropped to ``[start, end]`` seconds of the source, in the canonical frame.
    ``joint_map``, ``units``, ``up``: as ``scenes.bvh.load_bvh_pair`` takes them (BVH only)."""
    spec = spec.strip()
    parts = [p.strip() for p in spec.split(",")]
    if spec.startswith("interhuman:"):
        fields = spec.split(":", 2)
        if len(fields) != 3 or not fields[1] or not fields[2]:
            raise BuddyError(f"--demo {spec!r}: an InterHuman clip is named interhuman:DIR:ID")
        clip = load_interhuman(fields[1], fields[2])
        files = [Path(f) for f in clip.meta["files"]]
        kind, name = "interhuman", f"interhuman_{fields[2]}"
    elif len(parts) == 2 and all(p.lower().endswith(".bvh") for p in parts):
        clip = load_bvh_pair(parts[0], parts[1], joint_map=joint_map, units=units, up=up, fps=FPS)
        files = [Path(p) for p in parts]
        kind, name = "bvh", f"{Path(parts[0]).stem}+{Path(parts[1]).stem}"
    elif len(parts) == 1 and spec.lower().endswith(".npz"):
        clip = load_clip(spec)
        files = [Path(spec)]
        kind, name = "npz", clip.scene
    else:
        raise BuddyError(f"--demo {spec!r}: expected {SPEC_FORMS}")
    notes = list(clip.meta.get("notes", []))
    positions = clip.positions.astype(np.float64)
    if not np.isclose(clip.fps, FPS, rtol=1e-6):
        positions = _resample_positions(positions, clip.fps, FPS)
        notes.append(f"{files[0]}: resampled from {clip.fps:g} to {FPS:g} fps")
    duration = (positions.shape[0] - 1) / FPS
    first = 0.0 if start is None else float(start)
    last = duration if end is None else float(end)
    if not (np.isfinite(first) and np.isfinite(last)) or first < 0 or last <= first or first >= duration:
        raise BuddyError(f"--demo {spec}: cannot crop to {first:g}-{last:g} s of a {duration:.2f} s demonstration")
    if start is not None or end is not None:
        frames = slice(int(round(first * FPS)), int(round(min(last, duration) * FPS)) + 1)
        positions = positions[frames]
        if positions.shape[0] < 2:
            raise BuddyError(f"--demo {spec}: {first:g}-{last:g} s holds fewer than 2 frames")
        notes.append(f"cropped to {first:g}-{min(last, duration):g} s")
    demo = {"spec": spec, "kind": kind, "files": [str(f) for f in files], "sha1": _digest(files),
            "start_s": first, "end_s": min(last, duration)}
    meta = {**clip.meta, "demo": demo, "notes": notes, "canonical": True}
    return InteractionClip(positions=canonical_frame(positions), fps=FPS, scene=_name(name), meta=meta, source=str(files[0]))


def demo_report(clip: InteractionClip) -> list[str]:
    """Lines a command prints about a loaded demonstration: its notes, its plausibility figures and
    the plausibility limits it breaks (``scenes.plausibility``)."""
    figures = plausibility(clip)
    lines = [f"note: {n}" for n in clip.meta.get("notes", [])]
    lines.append(f"demonstration {clip.scene}: {clip.num_frames} frames ({clip.duration:.1f} s); {figures.summary()}")
    lines += [f"warning: {p}" for p in problems(figures)]
    return lines


def add_demo_arguments(parser: argparse.ArgumentParser, group: argparse._ActionsContainer | None = None) -> None:
    """``--demo`` (into ``group``, e.g. a mutually exclusive one) and its options."""
    (group or parser).add_argument("--demo", default=None, metavar="SPEC",
                                   help=f"your own demonstration: {SPEC_FORMS}")
    parser.add_argument("--demo-start", type=float, default=None, metavar="S", help="crop the demonstration from S seconds")
    parser.add_argument("--demo-end", type=float, default=None, metavar="E", help="crop the demonstration up to E seconds")
    parser.add_argument("--joint-map", default=None, metavar="FILE",
                        help="JSON of SMPL joint -> BVH joint name, overriding scenes.bvh.JOINT_NAME_TABLE")
    parser.add_argument("--units", default="auto", help="BVH units: auto, m, cm, mm, in, or metres per unit (default auto)")
    parser.add_argument("--up", default="auto", choices=("auto", "y", "z"), help="BVH up axis (default auto)")


def parse_units(text: str) -> str | float:
    """``--units``: a number of metres per unit, else a unit name."""
    try:
        return float(text)
    except ValueError:
        return text


def demo_from_args(args: argparse.Namespace) -> InteractionClip | None:
    """The demonstration ``add_demo_arguments``' options name, or None without ``--demo``."""
    if args.demo is None:
        if args.demo_start is not None or args.demo_end is not None:
            raise BuddyError("--demo-start/--demo-end crop a --demo; none was given")
        return None
    joint_map = load_joint_map(args.joint_map) if args.joint_map else None
    return load_demo(args.demo, args.demo_start, args.demo_end, joint_map, parse_units(args.units), args.up)
