"""USD export: the demonstration, its embedded graph and the simulated agents on one animated stage.

Layout (Z up, metres, one time code per clip frame, ``timeCodesPerSecond`` = the clip's fps):

    /World                          default prim
      /Demonstration
        /person_a, /person_b        Joints (Points) and Bones (BasisCurves), time-sampled points
        /Edges                      the embedded graph's edges (BasisCurves), points and per-edge
                                    colours time-sampled (edges may change from frame to frame)
      /<agent name>                 one per agent, e.g. /World/agent0_stretch
        /<body>                     Xform with time-sampled translate + orient (its body_q)
          /shape_<i>                Xform at the shape's pose in the body frame, holding the
                                    Capsule / Sphere / Cube / Cylinder / Cone / Plane geometry
      /SimulatedGraph               (optional) the agents' graph vertices (Points per agent) and
                                    the same edges between them (BasisCurves), time-sampled
      /Ground                       the floor plane (optional)

Written with pxr directly, to a temporary file renamed onto the target.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
from pxr import Gf, Tf, Usd, UsdGeom, Vt

from buddy_warp.atomic import atomic_path
from buddy_warp.eig import EmbeddedGraph
from buddy_warp.errors import BuddyError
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
from buddy_warp.skeleton import BONES, NUM_JOINTS

PERSON_NAMES = ("person_a", "person_b")
JOINT_WIDTH = 0.05  # metres: diameter of a drawn demonstration joint
CURVE_WIDTH = 0.015  # metres: width of a drawn bone or edge
GROUND_SIZE = 20.0  # metres: side of the drawn floor (Newton's ground plane is infinite)


class ExportError(BuddyError):
    """Inputs that cannot be exported together, or an output that cannot be written."""


def check_frames(
    graph: EmbeddedGraph, agents: Sequence[AgentTrajectory], simulated_vertices: np.ndarray | None = None
) -> None:
    """Every agent trajectory (and the simulated vertices [T, 2, 22, 3]) must have one frame per clip frame."""
    for agent in agents:
        if agent.num_frames != graph.num_frames:
            raise ExportError(
                f"agent {agent.name!r} has {agent.num_frames} frames, the demonstration {graph.num_frames}"
            )
    if simulated_vertices is not None:
        shape = tuple(np.shape(simulated_vertices))
        if shape != (graph.num_frames, 2, NUM_JOINTS, 3):
            raise ExportError(f"simulated vertices must have shape [{graph.num_frames}, 2, {NUM_JOINTS}, 3], got {list(shape)}")
        if not np.all(np.isfinite(simulated_vertices)):
            raise ExportError("simulated vertices hold a non-finite value")


def write_usd(
    path: str | os.PathLike,
    graph: EmbeddedGraph,
    agents: Sequence[AgentTrajectory],
    *,
    simulated_vertices: np.ndarray | None = None,
    metadata: Mapping[str, object] | None = None,
    ground: bool = True,
    progress: bool = False,
) -> Path:
    """Write the stage described in the module docstring to ``path`` (.usda/.usdc/.usd), atomically.

    graph: the embedded graph, whose ``clip`` is the demonstration [T, 2, 22, 3]. agents: the
    simulated agents, each with T frames. simulated_vertices: [T, 2, 22, 3] world positions of the
    agents' graph vertices (the SMPL joints' counterparts), drawn with the graph's edges.
    metadata: stored as ``customData`` of /World (values as text). Returns the path.
    """
    check_frames(graph, agents, simulated_vertices)
    path = Path(path)
    stage = build_stage(graph, agents, ground=ground, progress=progress)
    if simulated_vertices is not None:
        write_graph(stage, "/World/SimulatedGraph", np.asarray(simulated_vertices, dtype=np.float32), graph.edge_index)
    world = stage.GetPrimAtPath("/World")
    for key, value in (metadata or {}).items():
        world.SetCustomDataByKey(valid_name(key), value if isinstance(value, str) else json.dumps(value, default=str))
    try:
        with atomic_path(path) as tmp:
            if not stage.GetRootLayer().Export(str(tmp)):
                raise ExportError(f"{path}: USD could not write the file")
    except OSError as exc:
        raise ExportError(f"{path}: cannot write ({exc.strerror or exc})") from None
    return path


def build_stage(
    graph: EmbeddedGraph, agents: Sequence[AgentTrajectory], *, ground: bool = True, progress: bool = False
) -> Usd.Stage:
    """The in-memory stage of ``write_usd``."""
    clip = graph.clip
    T = clip.num_frames
    stage = Usd.Stage.CreateInMemory()
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.z)
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    stage.SetTimeCodesPerSecond(clip.fps)
    stage.SetFramesPerSecond(clip.fps)
    stage.SetStartTimeCode(0)
    stage.SetEndTimeCode(T - 1)
    world = UsdGeom.Xform.Define(stage, "/World")
    stage.SetDefaultPrim(world.GetPrim())
    world.GetPrim().SetCustomDataByKey("scene", clip.scene)
    world.GetPrim().SetCustomDataByKey("fps", clip.fps)

    write_demonstration(stage, "/World/Demonstration", graph)
    for a, agent in enumerate(with_progress(agents, progress, "usd agents")):
        write_agent(stage, f"/World/{valid_name(agent.name)}", agent, AGENT_COLORS[a % len(AGENT_COLORS)])
    if ground:
        plane = UsdGeom.Plane.Define(stage, "/World/Ground")
        plane.CreateAxisAttr(UsdGeom.Tokens.z)
        plane.CreateWidthAttr(GROUND_SIZE)
        plane.CreateLengthAttr(GROUND_SIZE)
        plane.CreateDisplayColorAttr([Gf.Vec3f(0.55, 0.55, 0.55)])
        set_extent(plane)
    return stage


def write_demonstration(stage: Usd.Stage, root: str, graph: EmbeddedGraph) -> None:
    """Both skeletons (joints + bones) and the graph's edges, time-sampled per frame."""
    pos = graph.clip.positions  # [T, 2, 22, 3]
    demo = UsdGeom.Xform.Define(stage, root)
    demo.GetPrim().SetCustomDataByKey("source", graph.clip.source)
    for p, name in enumerate(PERSON_NAMES):
        UsdGeom.Xform.Define(stage, f"{root}/{name}")
        joints = UsdGeom.Points.Define(stage, f"{root}/{name}/Joints")
        joints.CreateWidthsAttr(Vt.FloatArray([JOINT_WIDTH] * pos.shape[2]))
        joints.CreateDisplayColorAttr([Gf.Vec3f(*PERSON_COLORS[p])])
        bones = line_curves(stage, f"{root}/{name}/Bones", len(BONES))
        bones.CreateDisplayColorAttr([Gf.Vec3f(*PERSON_COLORS[p])])
        points_attr = joints.CreatePointsAttr()
        extent_attr = joints.CreateExtentAttr()
        bone_attr = bones.CreatePointsAttr()
        bone_extent = bones.CreateExtentAttr()
        for t in range(pos.shape[0]):
            frame = pos[t, p]
            points_attr.Set(Vt.Vec3fArray.FromNumpy(frame), t)
            extent_attr.Set(points_extent(frame, JOINT_WIDTH), t)
            seg = frame[BONES].reshape(-1, 3)
            bone_attr.Set(Vt.Vec3fArray.FromNumpy(seg), t)
            bone_extent.Set(points_extent(seg, CURVE_WIDTH), t)

    write_edges(stage, f"{root}/Edges", pos, graph.edge_index)


def write_graph(stage: Usd.Stage, root: str, vertices: np.ndarray, edge_index: np.ndarray) -> None:
    """The simulated agents' graph: vertices [T, 2, 22, 3] as Points per agent, and the edges."""
    UsdGeom.Xform.Define(stage, root)
    for a in range(2):
        points = UsdGeom.Points.Define(stage, f"{root}/agent{a}_vertices")
        points.CreateWidthsAttr(Vt.FloatArray([JOINT_WIDTH] * vertices.shape[2]))
        points.CreateDisplayColorAttr([Gf.Vec3f(*AGENT_COLORS[a])])
        points_attr = points.CreatePointsAttr()
        extent_attr = points.CreateExtentAttr()
        for t in range(vertices.shape[0]):
            points_attr.Set(Vt.Vec3fArray.FromNumpy(vertices[t, a]), t)
            extent_attr.Set(points_extent(vertices[t, a], JOINT_WIDTH), t)
    write_edges(stage, f"{root}/Edges", vertices, edge_index)


def write_edges(stage: Usd.Stage, path: str, positions: np.ndarray, edge_index: np.ndarray) -> None:
    """Edges [T, k, 2] between the two characters of positions [T, 2, 22, 3] as one BasisCurves prim
    with time-sampled points and per-edge colours."""
    edges = line_curves(stage, path, edge_index.shape[1])
    edges.GetPrim().SetCustomDataByKey("edges", "vertex i of character 0 to vertex j of character 1; edge 0 is pelvis-pelvis")
    color = edges.CreateDisplayColorPrimvar(UsdGeom.Tokens.uniform)
    ends = edge_endpoints(positions, edge_index)  # [T, k, 2, 3]
    pts_attr = edges.CreatePointsAttr()
    ext_attr = edges.CreateExtentAttr()
    for t in range(ends.shape[0]):
        seg = ends[t].reshape(-1, 3)
        pts_attr.Set(Vt.Vec3fArray.FromNumpy(seg), t)
        ext_attr.Set(points_extent(seg, CURVE_WIDTH), t)
        color.Set(Vt.Vec3fArray.FromNumpy(edge_colors(edge_index[t])), t)


def edge_endpoints(positions: np.ndarray, edge_index: np.ndarray) -> np.ndarray:
    """Endpoints of each edge per frame: positions [T, 2, 22, 3], edge_index [T, k, 2] -> [T, k, 2, 3]
    (character 0's vertex, then character 1's)."""
    t = np.arange(positions.shape[0])[:, None]
    a = positions[t, 0, edge_index[..., 0]]
    b = positions[t, 1, edge_index[..., 1]]
    return np.stack([a, b], axis=2).astype(np.float32)


def line_curves(stage: Usd.Stage, path: str, count: int) -> UsdGeom.BasisCurves:
    """``count`` straight two-point segments as one BasisCurves prim."""
    curves = UsdGeom.BasisCurves.Define(stage, path)
    curves.CreateTypeAttr(UsdGeom.Tokens.linear)
    curves.CreateCurveVertexCountsAttr(Vt.IntArray([2] * count))
    curves.CreateWidthsAttr(Vt.FloatArray([CURVE_WIDTH]))
    curves.SetWidthsInterpolation(UsdGeom.Tokens.constant)
    return curves


def write_agent(stage: Usd.Stage, root: str, agent: AgentTrajectory, color: tuple[float, float, float]) -> None:
    """One Xform per body with time-sampled translate + orient, its shapes as child geometry."""
    prim = UsdGeom.Xform.Define(stage, root).GetPrim()
    prim.SetCustomDataByKey("embodiment", agent.embodiment)
    names = unique_names(agent.body_names)
    for b, name in enumerate(names):
        body = UsdGeom.Xform.Define(stage, f"{root}/{name}")
        body.GetPrim().SetCustomDataByKey("body", agent.body_names[b])
        translate = body.AddTranslateOp(UsdGeom.XformOp.PrecisionDouble)
        orient = body.AddOrientOp(UsdGeom.XformOp.PrecisionFloat)
        q = agent.body_q[:, b]
        for t in range(agent.num_frames):
            translate.Set(Gf.Vec3d(*map(float, q[t, :3])), t)
            orient.Set(Gf.Quatf(float(q[t, 6]), float(q[t, 3]), float(q[t, 4]), float(q[t, 5])), t)
        for s in np.flatnonzero(agent.shape_body == b):
            write_shape(stage, f"{root}/{name}/shape_{s}", agent, int(s), color)


def write_shape(
    stage: Usd.Stage, path: str, agent: AgentTrajectory, s: int, color: tuple[float, float, float]
) -> None:
    """A shape: an Xform at its pose in the body frame holding the primitive (Newton's conventions:
    capsule, cylinder and cone along local Z with scale (radius, half height); box scale = half extents)."""
    pose = agent.shape_transform[s]
    xf = UsdGeom.Xform.Define(stage, path)
    xf.AddTranslateOp().Set(Gf.Vec3d(*map(float, pose[:3])))
    xf.AddOrientOp().Set(Gf.Quatf(float(pose[6]), float(pose[3]), float(pose[4]), float(pose[5])))
    kind = int(agent.shape_type[s])
    sx, sy, sz = (float(v) for v in agent.shape_scale[s])
    geom_path = f"{path}/geom"
    if kind == GEO_SPHERE:
        geom = UsdGeom.Sphere.Define(stage, geom_path)
        geom.CreateRadiusAttr(sx)
    elif kind == GEO_ELLIPSOID:
        geom = UsdGeom.Sphere.Define(stage, geom_path)
        geom.CreateRadiusAttr(1.0)
        geom.AddScaleOp().Set(Gf.Vec3f(sx, sy, sz))
    elif kind == GEO_BOX:
        geom = UsdGeom.Cube.Define(stage, geom_path)
        geom.CreateSizeAttr(2.0)
        geom.AddScaleOp().Set(Gf.Vec3f(sx, sy, sz))
    elif kind in (GEO_CAPSULE, GEO_CYLINDER, GEO_CONE):
        schema = {GEO_CAPSULE: UsdGeom.Capsule, GEO_CYLINDER: UsdGeom.Cylinder, GEO_CONE: UsdGeom.Cone}[kind]
        geom = schema.Define(stage, geom_path)
        geom.CreateAxisAttr(UsdGeom.Tokens.z)
        geom.CreateRadiusAttr(sx)
        geom.CreateHeightAttr(2.0 * sy)
    elif kind == GEO_PLANE:
        geom = UsdGeom.Plane.Define(stage, geom_path)
        geom.CreateAxisAttr(UsdGeom.Tokens.z)
        geom.CreateWidthAttr(sx if sx > 0 else GROUND_SIZE)
        geom.CreateLengthAttr(sy if sy > 0 else GROUND_SIZE)
    else:
        raise ExportError(f"agent {agent.name!r}: shape {s} has type {kind}, not a primitive")
    geom.CreateDisplayColorAttr([Gf.Vec3f(*color)])
    set_extent(geom)


def set_extent(geom: UsdGeom.Boundable) -> None:
    """Author the extent that renderers and bounding-box queries expect on every gprim."""
    extent = UsdGeom.Boundable.ComputeExtentFromPlugins(geom, Usd.TimeCode.Default())
    if extent is not None:
        geom.CreateExtentAttr(extent)


def points_extent(points: np.ndarray, width: float) -> Vt.Vec3fArray:
    half = 0.5 * width
    lo = points.min(axis=0) - half
    hi = points.max(axis=0) + half
    return Vt.Vec3fArray([Gf.Vec3f(*map(float, lo)), Gf.Vec3f(*map(float, hi))])


def valid_name(name: str) -> str:
    """A USD prim name for any label (``Tf.MakeValidIdentifier``)."""
    return Tf.MakeValidIdentifier(str(name)) or "unnamed"


def unique_names(labels: Sequence[str]) -> list[str]:
    """Valid, distinct prim names for body labels (duplicates get a ``_<n>`` suffix)."""
    seen: dict[str, int] = {}
    names = []
    for label in labels:
        base = valid_name(label)
        n = seen.get(base, 0)
        seen[base] = n + 1
        names.append(base if n == 0 else f"{base}_{n}")
    return names


def validate_usd(path: str | os.PathLike) -> list[str]:
    """Errors USD's own checks report for the file: ``UsdUtils.ComplianceChecker`` where this pxr
    has it, else (USD >= 26) every validator of the ``UsdValidation`` registry. Empty when clean."""
    from pxr import UsdUtils

    checker_cls = getattr(UsdUtils, "ComplianceChecker", None)
    if checker_cls is not None:
        checker = checker_cls()
        checker.CheckCompliance(str(path))
        return [str(e) for e in checker.GetErrors()] + [str(f) for f in checker.GetFailedChecks()]
    from pxr import UsdValidation

    stage = Usd.Stage.Open(str(path))
    if stage is None:
        return [f"{path}: USD cannot open the file"]
    validators = UsdValidation.ValidationRegistry().GetOrLoadAllValidators()
    errors = UsdValidation.ValidationContext(validators).Validate(stage)
    return [e.GetErrorAsString() for e in errors if e.GetType() == UsdValidation.ValidationErrorType.Error]


def with_progress(items, progress: bool, desc: str):
    """``items`` wrapped in a tqdm bar when ``progress``."""
    if not progress:
        return items
    from tqdm import tqdm

    return tqdm(items, desc=desc, leave=False)
