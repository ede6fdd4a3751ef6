"""The project's exporters (``buddy_warp.export``) beside Newton's own viewers on the same playback.

    python -m bench.exports --agents stretch,stretch humanoid,humanoid --seconds 3 --json FILE

For each pair, the circling clip (first ``--seconds``) is retargeted by the IK baseline and posed
kinematically (``buddy_warp.export.playback.play_kinematic``), with a two-edge graph whose second edge
changes partner halfway (the edges move over time). The same playback is written four ways:
``write_usd`` and ``newton.viewer.ViewerUSD`` (.usda and .usdc), ``write_rrd`` and
``newton.viewer.ViewerRerun``. Newton's viewers get what a user would log with them: ``log_state``
per frame, the demonstration joints as ``log_points``, bones and graph edges as ``log_lines``.
Each file is then read back: can an agent's named body be found (``agent0/<end body>``), are the
skeletons and edges time-sampled, what do USD's validators say, size and write time (after one
untimed warm-up write, so Warp's kernel compiles are not counted). ViewerRerun's constructor
serves gRPC and a web viewer, or spawns a native viewer, or connects to ``address`` (which replaces
its file sink and waits for the connection at exit), unless it believes it runs in a Jupyter
notebook: the bench makes it believe so while it is built, the one way to get only the file.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from buddy_warp.atomic import write_text_atomic
from buddy_warp.console import configure_output
from buddy_warp.errors import BuddyError, report_errors

if TYPE_CHECKING:  # the heavy modules load only when a comparison runs, not for --help
    from newton.viewer import ViewerBase
    from pxr import Usd

    from buddy_warp.eig import EmbeddedGraph
    from buddy_warp.export.playback import Playback
    from buddy_warp.world import PairWorld

DEFAULT_JSON = "bench/results/exports_cpu_2core.json"
# What each rerun writer opens on the network, from their constructors' code.
SERVERS = {
    "ours rrd": "none: a private rr.RecordingStream saving to a file; the global recording untouched",
    "newton rrd": "default: gRPC server :9876 and web viewer :9090 on the global recording; "
    "serve_web_viewer=False spawns a native viewer; address= connects to one (replacing the "
    "record_to_rrd file sink); none only inside a notebook",
}
# The body a user looks for first in each embodiment: its end effector.
END_BODY = {"stretch": "arm_3", "humanoid": "r_wrist", "child": "r_wrist", "go2ar": "gripper"}


def moving_graph(seconds: float) -> EmbeddedGraph:
    """The circling clip cut to ``seconds`` with two edges: pelvis-pelvis, and l_wrist-r_wrist that
    becomes r_wrist-l_wrist halfway."""
    import scenes
    from buddy_warp.clip import InteractionClip
    from buddy_warp.eig import EmbeddedGraph
    from buddy_warp.skeleton import JOINT_INDEX

    full = scenes.generate("circling", 0)
    frames = max(2, min(full.num_frames, int(round(seconds * full.fps))))
    clip = InteractionClip(full.positions[:frames], full.fps, full.scene, dict(full.meta), full.source)
    lw, rw = JOINT_INDEX["l_wrist"], JOINT_INDEX["r_wrist"]
    edges = np.zeros((frames, 2, 2), dtype=np.int32)
    edges[: frames // 2, 1] = (lw, rw)
    edges[frames // 2 :, 1] = (rw, lw)
    return EmbeddedGraph.from_edges(clip, edges)


def kinematic_playback(agents: tuple[str, str], graph: EmbeddedGraph) -> tuple[PairWorld, np.ndarray, Playback]:
    """The IK baseline of both agents posed without physics: (PairWorld, body_q [T, bodies, 7], Playback)."""
    from buddy_warp.embodiments import get_embodiment
    from buddy_warp.export.playback import play_kinematic, playback_of_world
    from buddy_warp.retarget import ik_retarget
    from buddy_warp.world import build_pair_world

    embodiments = (get_embodiment(agents[0]), get_embodiment(agents[1]))
    joint_q = [np.asarray(ik_retarget(graph.clip, p, embodiments[p]), dtype=np.float32) for p in range(2)]
    world = build_pair_world(embodiments, 1, "cpu")
    body_q = play_kinematic(world, np.concatenate(joint_q, axis=1))
    return world, body_q, playback_of_world(world, body_q, {}, "IK baseline, kinematic")


def ours_usd(path: Path, graph: EmbeddedGraph, playback: Playback, world: PairWorld, body_q: np.ndarray) -> None:
    from buddy_warp.export.usd import write_usd

    write_usd(path, graph, playback.agents, simulated_vertices=playback.vertices, metadata={"motion": playback.source})


def ours_rrd(path: Path, graph: EmbeddedGraph, playback: Playback, world: PairWorld, body_q: np.ndarray) -> None:
    from buddy_warp.export.recording import write_rrd

    write_rrd(path, graph, playback.agents, simulated_vertices=playback.vertices, metadata={"motion": playback.source})


def log_overlays(viewer: ViewerBase, graph: EmbeddedGraph, playback: Playback, t: int) -> None:
    """What a user of Newton's viewers logs beside ``log_state``: both skeletons, the demonstration's
    edges and the agents' graph edges at frame ``t``, with the project's colours."""
    import warp as wp

    from buddy_warp.export.colors import AGENT_COLORS, PERSON_COLORS, edge_colors
    from buddy_warp.export.usd import CURVE_WIDTH, JOINT_WIDTH, PERSON_NAMES, edge_endpoints
    from buddy_warp.skeleton import BONES

    pos = graph.clip.positions[t]
    for p, name in enumerate(PERSON_NAMES):
        color = wp.array(np.tile(PERSON_COLORS[p], (pos.shape[1], 1)), dtype=wp.vec3)
        viewer.log_points(f"/demonstration/{name}/joints", wp.array(pos[p], dtype=wp.vec3), JOINT_WIDTH / 2, color)
        bone_color = wp.array(np.tile(PERSON_COLORS[p], (len(BONES), 1)), dtype=wp.vec3)
        viewer.log_lines(
            f"/demonstration/{name}/bones",
            wp.array(pos[p, BONES[:, 0]], dtype=wp.vec3),
            wp.array(pos[p, BONES[:, 1]], dtype=wp.vec3),
            bone_color,
            CURVE_WIDTH / 2,
        )
    colors = wp.array(edge_colors(graph.edge_index[t]), dtype=wp.vec3)
    graphs = (("/demonstration/edges", graph.clip.positions), ("/simulated_graph/edges", playback.vertices))
    for name, positions in graphs:
        ends = edge_endpoints(positions[t : t + 1], graph.edge_index[t : t + 1])[0]  # [k, 2, 3]
        starts, stops = wp.array(ends[:, 0], dtype=wp.vec3), wp.array(ends[:, 1], dtype=wp.vec3)
        viewer.log_lines(name, starts, stops, colors, CURVE_WIDTH / 2)
    for a in range(2):
        color = wp.array(np.tile(AGENT_COLORS[a], (pos.shape[1], 1)), dtype=wp.vec3)
        vertices = wp.array(playback.vertices[t, a], dtype=wp.vec3)
        viewer.log_points(f"/simulated_graph/agent{a}_vertices", vertices, JOINT_WIDTH / 2, color)


def play_into(
    viewer: ViewerBase, graph: EmbeddedGraph, playback: Playback, world: PairWorld, body_q: np.ndarray
) -> None:
    """Every frame through a Newton viewer: the model's state, then the overlays."""
    model = world.model
    state = model.state()
    full = np.zeros((body_q.shape[0], model.body_count, 7), dtype=np.float32)
    full[..., 6] = 1.0
    full[:, : body_q.shape[1]] = body_q
    viewer.set_model(model)
    for t in range(graph.num_frames):
        viewer.begin_frame(t / graph.fps)
        state.body_q.assign(full[t])
        viewer.log_state(state)
        log_overlays(viewer, graph, playback, t)
        viewer.end_frame()
    viewer.close()


def newton_usd(path: Path, graph: EmbeddedGraph, playback: Playback, world: PairWorld, body_q: np.ndarray) -> None:
    from newton.viewer import ViewerUSD

    viewer = ViewerUSD(output_path=str(path), fps=int(round(graph.fps)), up_axis="Z", num_frames=None)
    play_into(viewer, graph, playback, world, body_q)


def newton_rrd(path: Path, graph: EmbeddedGraph, playback: Playback, world: PairWorld, body_q: np.ndarray) -> None:
    from unittest import mock

    from newton.viewer import ViewerRerun

    # keep_historical_data: its default logs every pose as static, so a recording holds one frame
    with mock.patch("newton._src.viewer.viewer_rerun.is_jupyter_notebook", return_value=True):
        viewer = ViewerRerun(record_to_rrd=str(path), keep_historical_data=True)
    play_into(viewer, graph, playback, world, body_q)


def timed_write(write: Callable, path: Path, repeats: int, *inputs) -> float:
    """The fastest of ``repeats`` writes of ``path`` (the CPU is shared: the minimum is the cost)."""
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        write(path, *inputs)
        best = min(best, time.perf_counter() - start)
    return best


def usd_summary(path: Path, agent0: str, end_body: str) -> dict:
    """What a user finds in a USD file: prims, the agent's end body, time-sampled skeletons and edges,
    the validators' errors."""
    from pxr import Usd, UsdGeom

    from buddy_warp.export.usd import validate_usd

    stage = Usd.Stage.Open(str(path))
    prims = list(stage.Traverse())
    paths = [str(p.GetPath()) for p in prims]
    named = [p for p in paths if p.rsplit("/", 1)[-1] == end_body and agent0 in p]
    sampled = {}
    for prim in prims:
        name = str(prim.GetPath()).lower()
        for key in ("joints", "bones", "edges"):
            if key in name.rsplit("/", 1)[-1] and "demonstration" in name:
                attr = prim.GetAttribute("points") or prim.GetAttribute("positions")
                if attr:
                    sampled[key] = max(sampled.get(key, 0), len(attr.GetTimeSamples()))
    errors = validate_usd(path)
    severities = validation_counts(stage)
    kinds: dict[str, int] = {}
    for prim in prims:
        kinds[prim.GetTypeName() or "(untyped)"] = kinds.get(prim.GetTypeName() or "(untyped)", 0) + 1
    return {
        "prims": len(prims),
        "prim_types": dict(sorted(kinds.items(), key=lambda kv: -kv[1])),
        "end_body_prim": named[0] if named else None,
        "end_body_path_looked_for": f"{agent0}/{end_body}",
        "time_samples": sampled,
        "frames": int(stage.GetEndTimeCode() - stage.GetStartTimeCode() + 1),
        "up_axis": str(UsdGeom.GetStageUpAxis(stage)),
        "validator_errors": len(errors),
        "validator_messages": sorted({e.split(":", 1)[0][:160] for e in errors})[:8],
        "validator_findings": severities,
        "sample_paths": paths[:12],
    }


def validation_counts(stage: Usd.Stage) -> dict[str, int]:
    """Findings of every ``UsdValidation`` validator by severity (errors, warnings, infos)."""
    from pxr import UsdValidation

    validators = UsdValidation.ValidationRegistry().GetOrLoadAllValidators()
    counts: dict[str, int] = {}
    for finding in UsdValidation.ValidationContext(validators).Validate(stage):
        kind = str(finding.GetType()).rsplit(".", 1)[-1]
        counts[kind] = counts.get(kind, 0) + 1
    return counts


def rrd_summary(path: Path, agent0: str, end_body: str) -> dict:
    """What a rerun user finds in a recording: entity paths, the agent's end body, what is per frame."""
    from rerun.chunk import RrdReader

    columns: dict[str, set[str]] = {}  # entity -> "Archetype:field" columns logged to it
    per_frame: dict[str, int] = {}  # entity -> rows on a timeline
    timelines: set[str] = set()
    mesh_rows = 0
    for chunk in RrdReader(path).stream().to_chunks():
        batch = chunk.to_record_batch()
        fields = [n for n in batch.schema.names if ":" in n]
        columns.setdefault(chunk.entity_path, set()).update(fields)
        indices = [n for n in batch.schema.names if ":" not in n and not n.startswith("rerun.") and n != "log_time"]
        if not chunk.entity_path.startswith("/__properties"):  # recording properties are not timelines
            timelines.update(indices)
        if "Mesh3D:vertex_positions" in fields:
            mesh_rows += batch.num_rows
        if indices:
            per_frame[chunk.entity_path] = per_frame.get(chunk.entity_path, 0) + batch.num_rows
    named = [e for e in columns if e.rsplit("/", 1)[-1] == end_body and agent0 in e]
    overlays = [e for e in columns if e.endswith(("edges", "joints"))]
    return {
        "entities": len(columns),
        "entity_paths": sorted(columns)[:40],
        "archetypes": sorted({c.split(":", 1)[0] for v in columns.values() for c in v}),
        "end_body_entity": named[0] if named else None,
        "end_body_path_looked_for": f"{agent0}/{end_body}",
        "timelines": sorted(timelines),
        "mesh3d_rows": mesh_rows,
        "per_frame_rows": {e: per_frame.get(e, 0) for e in overlays},
        "edge_labels": any("LineStrips3D:labels" in columns[e] for e in overlays if e.endswith("edges")),
    }


WRITERS = {
    "ours usda": (ours_usd, ".usda"),
    "newton usda": (newton_usd, ".usda"),
    "ours usdc": (ours_usd, ".usdc"),
    "newton usdc": (newton_usd, ".usdc"),
    "ours rrd": (ours_rrd, ".rrd"),
    "newton rrd": (newton_rrd, ".rrd"),
}


def compare_pair(agents: tuple[str, str], seconds: float, repeats: int, out: Path) -> list[dict]:
    graph = moving_graph(seconds)
    world, body_q, playback = kinematic_playback(agents, graph)
    inputs = (graph, playback, world, body_q)
    agent0, end_body = playback.agents[0].name, END_BODY.get(agents[0], playback.agents[0].body_names[-1])
    rows = []
    for label, (write, suffix) in WRITERS.items():
        stem = f"{label.replace(' ', '_')}_{agents[0]}_{agents[1]}"
        write(out / f"warmup_{stem}{suffix}", *inputs)
        path = out / f"{stem}{suffix}"
        seconds_taken = timed_write(write, path, repeats, *inputs)
        summary = usd_summary(path, agent0, end_body) if suffix != ".rrd" else rrd_summary(path, agent0, end_body)
        rows.append(
            {
                "writer": label,
                "agents": list(agents),
                "frames": graph.num_frames,
                "bodies": sum(a.num_bodies for a in playback.agents),
                "write_s": seconds_taken,
                "bytes": path.stat().st_size,
                **summary,
            }
        )
    return rows


def print_rows(rows: list[dict]) -> None:
    header = ("agents", "writer", "write s", "KiB", "prims/ent", "end body found", "USD errors")
    line = "{:<18} {:<12} {:>8} {:>8} {:>9} {:<34} {:>10}"
    print(line.format(*header))
    for r in rows:
        count = r.get("prims", r.get("entities"))
        found = r.get("end_body_prim", r.get("end_body_entity")) or f"no ({r['end_body_path_looked_for']})"
        size = f"{r['bytes'] / 1024:.0f}"
        errors = r.get("validator_errors", "")
        print(line.format(",".join(r["agents"]), r["writer"], f"{r['write_s']:.2f}", size, count, found, errors))


@report_errors
def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench.exports", description=__doc__.split("\n\n")[0])
    parser.add_argument("--agents", nargs="+", default=["stretch,stretch", "humanoid,humanoid"], help="pairs 'A,B'")
    parser.add_argument("--seconds", type=float, default=3.0, help="length of the clip to export")
    parser.add_argument("--repeats", type=int, default=3, help="timed writes of each file (the fastest is kept)")
    parser.add_argument("--json", default=DEFAULT_JSON, help="write the rows to this file")
    parser.add_argument("--keep", default=None, help="folder to keep the written files in (default: a temporary one)")
    args = parser.parse_args(argv)
    pairs = []
    for text in args.agents:
        names = tuple(n.strip() for n in text.split(","))
        if len(names) != 2:
            raise BuddyError(f"--agents {text!r}: expected two embodiment names, e.g. stretch,stretch")
        pairs.append(names)
    if not args.seconds > 0:
        raise BuddyError(f"--seconds {args.seconds}: must be positive")
    if args.repeats < 1:
        raise BuddyError(f"--repeats {args.repeats}: must be at least 1")
    configure_output()
    logging.getLogger("newton").setLevel(logging.WARNING)  # ViewerUSD announces every file it saves
    rows: list[dict] = []
    with tempfile.TemporaryDirectory(prefix="bench-exports-") as tmp:
        out = Path(args.keep) if args.keep else Path(tmp)
        out.mkdir(parents=True, exist_ok=True)
        for agents in pairs:
            rows += compare_pair(agents, args.seconds, args.repeats, out)
    print_rows(rows)
    if args.json:
        result = {"device": "cpu", "seconds": args.seconds, "repeats": args.repeats, "servers": SERVERS, "rows": rows}
        write_text_atomic(args.json, json.dumps(result, indent=2, default=str))
    return 0


if __name__ == "__main__":
    sys.exit(main())
