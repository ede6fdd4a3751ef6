"""Rerun export: the demonstration, its embedded graph, the simulated agents and the reward terms
as one ``.rrd`` recording on two timelines, ``frame`` (clip frame index) and ``time`` (seconds).

Entities:
    world                                   Z-up view coordinates (static)
    world/demonstration/person_a|person_b/joints   Points3D per frame, bones LineStrips3D per frame
    world/demonstration/edges               LineStrips3D per frame, coloured and labelled per edge
    world/simulated_graph/...               (optional) the agents' graph vertices and the same edges
    world/<agent>/<body>                    Transform3D per frame (the body's world pose)
    world/<agent>/<body>/shape_<i>          static pose in the body frame + Capsules3D / Boxes3D /
                                            Ellipsoids3D / Cylinders3D
    world/ground                            a flat box (static)
    rewards/<term>                          Scalars per frame
    metadata                                TextDocument (static), also sent as recording properties

Written with a private ``rr.RecordingStream`` saving to a temporary file that is renamed onto
the target: no viewer, no server, the global recording untouched.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import rerun as rr

from buddy_warp.atomic import atomic_path
from buddy_warp.eig import EmbeddedGraph
from buddy_warp.export.colors import AGENT_COLORS, PERSON_COLORS, edge_colors
from buddy_warp.export.trajectory import (
    GEO_BOX,
    GEO_CAPSULE,
    GEO_CONE,
    GEO_CYLINDER,
    GEO_ELLIPSOID,
    GEO_PLANE,
    GEO_SPHERE,
    AgentTrajectory,
)
from buddy_warp.export.usd import (
    CURVE_WIDTH,
    GROUND_SIZE,
    JOINT_WIDTH,
    PERSON_NAMES,
    ExportError,
    check_frames,
    edge_endpoints,
    unique_names,
    valid_name,
)
from buddy_warp.skeleton import BONES, JOINT_NAMES

APPLICATION_ID = "buddy_warp"


def write_rrd(
    path: str | os.PathLike,
    graph: EmbeddedGraph,
    agents: Sequence[AgentTrajectory],
    *,
    reward_terms: Mapping[str, np.ndarray] | None = None,
    simulated_vertices: np.ndarray | None = None,
    metadata: Mapping[str, object] | None = None,
    ground: bool = True,
) -> Path:
    """Write the recording described in the module docstring to ``path``, atomically.

    graph: the embedded graph with its demonstration clip (T frames). agents: simulated agents,
    T frames each. reward_terms: name -> [T] series (e.g. ``r_ic``, ``d_l``). simulated_vertices:
    [T, 2, 22, 3] world positions of the agents' graph vertices, drawn with the graph's edges. metadata: scene,
    agents, source of the motion...: shown as a document and sent as recording properties.
    """
    check_frames(graph, agents, simulated_vertices)
    T = graph.num_frames
    terms = {name: np.asarray(v, dtype=np.float64).reshape(-1) for name, v in (reward_terms or {}).items()}
    for name, series in terms.items():
        if series.shape[0] != T:
            raise ExportError(f"reward term {name!r} has {series.shape[0]} values, the demonstration {T} frames")
    path = Path(path)
    meta = {"scene": graph.scene, "fps": graph.fps, "frames": T, "agents": [a.embodiment for a in agents]}
    meta.update(metadata or {})
    try:
        with atomic_path(path) as tmp:
            # a fresh recording id: two exports opened together must not merge into one recording
            rec = rr.RecordingStream(APPLICATION_ID)
            rec.save(tmp, default_blueprint=layout())
            vertices = None if simulated_vertices is None else np.asarray(simulated_vertices, dtype=np.float32)
            log_recording(rec, graph, agents, terms, meta, ground, vertices)
            rec.flush()
            rec.disconnect()
    except OSError as exc:
        raise ExportError(f"{path}: cannot write ({exc.strerror or exc})") from None
    return path


def layout():
    """The viewer layout: the 3D scene beside the reward terms over time, metadata below."""
    import rerun.blueprint as rrb

    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial3DView(origin="world", name="scene"),
            rrb.Vertical(rrb.TimeSeriesView(origin="rewards", name="reward terms"), rrb.TextDocumentView(origin="metadata")),
            column_shares=[3, 2],
        )
    )


def log_recording(
    rec: rr.RecordingStream,
    graph: EmbeddedGraph,
    agents: Sequence[AgentTrajectory],
    terms: Mapping[str, np.ndarray],
    meta: Mapping[str, object],
    ground: bool,
    simulated_vertices: np.ndarray | None = None,
) -> None:
    """Log everything of ``write_rrd`` into ``rec`` (columns over the clip's frames where possible)."""
    T = graph.num_frames
    frames = np.arange(T)
    times = [rr.TimeColumn("frame", sequence=frames), rr.TimeColumn("time", duration=frames / graph.fps)]
    text = json.dumps(meta, indent=2, default=str)
    rec.send_recording_name(f"{graph.scene}: {' + '.join(a.embodiment for a in agents)}")
    as_text = {k: v if isinstance(v, str) else json.dumps(v, default=str) for k, v in meta.items()}
    rec.send_property("export", rr.AnyValues(**as_text))
    rec.log("metadata", rr.TextDocument(f"```json\n{text}\n```", media_type=rr.MediaType.MARKDOWN), static=True)
    rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    if ground:
        rec.log(
            "world/ground",
            rr.Boxes3D(
                half_sizes=[[GROUND_SIZE / 2, GROUND_SIZE / 2, 0.0005]], centers=[[0, 0, -0.0005]], colors=[[140, 140, 140]]
            ),
            static=True,
        )

    pos = graph.clip.positions  # [T, 2, 22, 3]
    for p, name in enumerate(PERSON_NAMES):
        root = f"world/demonstration/{name}"
        color = rgb8(PERSON_COLORS[p])
        log_joints(rec, f"{root}/joints", pos[:, p], color, times)
        rec.log(f"{root}/bones", rr.LineStrips3D.from_fields(radii=CURVE_WIDTH / 2, colors=[color]), static=True)
        strips = pos[:, p][:, BONES]  # [T, 21, 2, 3]
        bones = rr.LineStrips3D.columns(strips=list(strips.reshape(-1, 2, 3))).partition([len(BONES)] * T)
        rec.send_columns(f"{root}/bones", times, bones)

    log_edges(rec, "world/demonstration/edges", pos, graph.edge_index, times)
    if simulated_vertices is not None:
        for a in range(2):
            color = rgb8(AGENT_COLORS[a % len(AGENT_COLORS)])
            log_joints(rec, f"world/simulated_graph/agent{a}_vertices", simulated_vertices[:, a], color, times)
        log_edges(rec, "world/simulated_graph/edges", simulated_vertices, graph.edge_index, times)

    for a, agent in enumerate(agents):
        root = f"world/{valid_name(agent.name)}"
        rec.log(root, rr.TextDocument(f"embodiment: {agent.embodiment}"), static=True)
        color = rgb8(AGENT_COLORS[a % len(AGENT_COLORS)])
        for b, body in enumerate(unique_names(agent.body_names)):
            entity = f"{root}/{body}"
            q = agent.body_q[:, b]
            rec.send_columns(entity, times, rr.Transform3D.columns(translation=q[:, :3], quaternion=q[:, 3:]))
            for s in np.flatnonzero(agent.shape_body == b):
                log_shape(rec, f"{entity}/shape_{s}", agent, int(s), color)

    for name, series in terms.items():
        known = np.isfinite(series)  # NaN marks frames without a value (the reset, after an early end)
        rec.send_columns(
            f"rewards/{valid_name(name)}",
            [rr.TimeColumn("frame", sequence=frames[known]), rr.TimeColumn("time", duration=frames[known] / graph.fps)],
            rr.Scalars.columns(scalars=series[known]),
        )


def log_joints(rec: rr.RecordingStream, entity: str, positions: np.ndarray, color: list[int], times: list) -> None:
    """Points [T, 22, 3] labelled with the SMPL joint names, one batch per frame."""
    T, n = positions.shape[:2]
    rec.log(entity, rr.Points3D.from_fields(radii=JOINT_WIDTH / 2, colors=[color], labels=list(JOINT_NAMES)), static=True)
    rec.send_columns(entity, times, rr.Points3D.columns(positions=positions.reshape(-1, 3)).partition([n] * T))


def log_edges(rec: rr.RecordingStream, entity: str, positions: np.ndarray, edge_index: np.ndarray, times: list) -> None:
    """Edges [T, k, 2] between the characters of positions [T, 2, 22, 3], one strip per edge per
    frame, coloured and labelled by the edge (``l_wrist-r_wrist``)."""
    T, k = edge_index.shape[:2]
    ends = edge_endpoints(positions, edge_index)  # [T, k, 2, 3]
    labels = [f"{JOINT_NAMES[i]}-{JOINT_NAMES[j]}" for i, j in edge_index.reshape(-1, 2)]
    colors = (edge_colors(edge_index).reshape(-1, 3) * 255).round().astype(np.uint8)
    rec.log(entity, rr.LineStrips3D.from_fields(radii=CURVE_WIDTH / 2), static=True)
    rec.send_columns(
        entity,
        times,
        rr.LineStrips3D.columns(strips=list(ends.reshape(-1, 2, 3)), colors=colors, labels=labels).partition([k] * T),
    )


def log_shape(rec: rr.RecordingStream, entity: str, agent: AgentTrajectory, s: int, color: list[int]) -> None:
    """A static shape in its body's frame (Newton's conventions, see ``buddy_warp.export.usd``)."""
    pose = agent.shape_transform[s]
    rec.log(entity, rr.Transform3D(translation=pose[:3], quaternion=pose[3:]), static=True)
    kind = int(agent.shape_type[s])
    sx, sy, sz = (float(v) for v in agent.shape_scale[s])
    if kind == GEO_SPHERE:
        shape = rr.Ellipsoids3D(half_sizes=[[sx, sx, sx]], colors=[color], fill_mode="solid")
    elif kind == GEO_ELLIPSOID:
        shape = rr.Ellipsoids3D(half_sizes=[[sx, sy, sz]], colors=[color], fill_mode="solid")
    elif kind == GEO_BOX:
        shape = rr.Boxes3D(half_sizes=[[sx, sy, sz]], colors=[color], fill_mode="solid")
    elif kind == GEO_CAPSULE:
        # rerun's capsule runs from its origin along +Z; Newton's is centred.
        shape = rr.Capsules3D(lengths=[2 * sy], radii=[sx], translations=[[0, 0, -sy]], colors=[color])
    elif kind in (GEO_CYLINDER, GEO_CONE):
        shape = rr.Cylinders3D(lengths=[2 * sy], radii=[sx], colors=[color], fill_mode="solid")
    elif kind == GEO_PLANE:
        hx = sx / 2 if sx > 0 else GROUND_SIZE / 2
        hy = sy / 2 if sy > 0 else GROUND_SIZE / 2
        shape = rr.Boxes3D(half_sizes=[[hx, hy, 0.0005]], colors=[color])
    else:
        raise ExportError(f"agent {agent.name!r}: shape {s} has type {kind}, not a primitive")
    rec.log(entity, shape, static=True)


def rgb8(color: tuple[float, float, float]) -> list[int]:
    return [int(round(255 * c)) for c in color]
