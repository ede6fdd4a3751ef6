"""Rendering a video of a playback on the CPU (``buddy_warp.export.video``): time per frame and file size.

    python -m bench.render --seconds 17 --json FILE

The circling clip's first ``--seconds`` (its shipped graph), retargeted by the IK baseline and
posed kinematically, is written as .mp4 at the clip's 30 fps and as .gif at the GIF frame rate, at
each ``--sizes``. A renderer is built and one frame drawn first, untimed, so Warp's kernel compiles
are not counted (they are reported apart). The table gives the whole write (ray tracing, overlays,
encoding) and, per size, the ray tracing alone (``SensorCamera`` with shadows) over the same frames.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

from buddy_warp.atomic import write_text_atomic
from buddy_warp.console import configure_output
from buddy_warp.errors import BuddyError, report_errors

DEFAULT_JSON = "bench/results/render_cpu_2core.json"


def cut_graph(seconds: float):
    """The circling scene's graph and clip, cut to its first ``seconds``."""
    import scenes
    from buddy_warp.clip import InteractionClip
    from buddy_warp.eig import EmbeddedGraph
    from buddy_warp.embedding import graph_for_clip

    graph, _ = graph_for_clip(scenes.generate("circling", 0), progress=False)
    frames = max(2, min(graph.num_frames, int(round(seconds * graph.fps))))
    full = graph.clip
    clip = InteractionClip(full.positions[:frames], full.fps, full.scene, dict(full.meta), full.source)
    return EmbeddedGraph(graph.edge_index[:frames], graph.features[:frames], clip)


def parse_size(text: str) -> tuple[int, int]:
    from buddy_warp.export.video import check_video_size

    w, _, h = text.lower().partition("x")
    if not (w.isdigit() and h.isdigit()):
        raise BuddyError(f"--sizes {text!r}: expected WIDTHxHEIGHT")
    return check_video_size(int(w), int(h))


@report_errors
def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench.render", description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=17.0, help="length of the clip to render")
    parser.add_argument("--sizes", nargs="+", default=["640x360", "480x270"], help="video sizes WIDTHxHEIGHT")
    parser.add_argument("--formats", nargs="+", default=["mp4", "gif"], choices=["mp4", "gif"])
    parser.add_argument("--json", default=DEFAULT_JSON, help="write the rows to this file")
    parser.add_argument("--keep", default=None, help="folder to keep the written files in (default: a temporary one)")
    args = parser.parse_args(argv)
    configure_output(False)
    sizes = [parse_size(s) for s in args.sizes]

    import torch

    from buddy_warp.export.runs import ik_kinematic_playback
    from buddy_warp.export.video import GIF_FPS, VideoRenderer, write_video

    torch.set_num_threads(1)
    graph = cut_graph(args.seconds)
    playback = ik_kinematic_playback(graph, ("stretch", "stretch"), progress=False)
    start = time.perf_counter()
    VideoRenderer(graph, playback, *sizes[0]).frame(0)
    compile_s = time.perf_counter() - start

    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(args.keep) if args.keep else Path(tmp)
        folder.mkdir(parents=True, exist_ok=True)
        for width, height in sizes:
            renderer = VideoRenderer(graph, playback, width, height)
            start = time.perf_counter()
            for t in range(graph.num_frames):
                renderer.bodies(t)
            trace_s = time.perf_counter() - start
            for fmt in args.formats:
                path = folder / f"circling_{width}x{height}.{fmt}"
                start = time.perf_counter()
                write_video(path, graph, playback, width=width, height=height)
                write_s = time.perf_counter() - start
                frames = graph.num_frames if fmt == "mp4" else int((graph.num_frames - 1) / graph.fps * GIF_FPS) + 1
                rows.append({
                    "format": fmt, "width": width, "height": height, "frames": frames,
                    "fps_of_file": graph.fps if fmt == "mp4" else GIF_FPS, "write_s": write_s,
                    "frames_per_s": frames / write_s, "bytes": os.path.getsize(path),
                    "raytrace_only_s_all_clip_frames": trace_s,
                })  # fmt: skip

    print(f"circling, stretch + stretch, IK kinematic, {graph.num_frames} clip frames ({graph.num_frames / graph.fps:.1f} s); "
          f"first-frame compile {compile_s:.1f} s (untimed below)")
    line = "{:>6} {:>9} {:>7} {:>9} {:>9} {:>10} {:>16}"
    print(line.format("format", "size", "frames", "write s", "frames/s", "MB", "raytrace-only s"))
    for r in rows:
        print(line.format(r["format"], f"{r['width']}x{r['height']}", r["frames"], f"{r['write_s']:.1f}",
                          f"{r['frames_per_s']:.1f}", f"{r['bytes'] / 1e6:.2f}", f"{r['raytrace_only_s_all_clip_frames']:.1f}"))
    if args.json:
        result = {"device": "cpu", "cpu_cores": os.cpu_count(), "seconds": graph.num_frames / graph.fps,
                  "clip_frames": graph.num_frames, "compile_s": compile_s, "rows": rows}
        write_text_atomic(args.json, json.dumps(result, indent=2, default=str))
        print(f"wrote {args.json}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
