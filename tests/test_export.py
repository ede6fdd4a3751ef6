"""Exports: the USD stage and the rerun recording of a demonstration and simulated bodies.

A small Newton model (two agents of two bodies each, primitive shapes) and a short clip built with
the skeleton's forward kinematics stand in for a scene and a simulation; the files are read back
with pxr and with rerun's own reader and CLI and compared to the input arrays.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pxr = pytest.importorskip("pxr")
from pxr import Usd, UsdGeom  # noqa: E402

from buddy_warp.clip import InteractionClip  # noqa: E402
from buddy_warp.eig import EmbeddedGraph  # noqa: E402
from buddy_warp.export.recording import write_rrd  # noqa: E402
from buddy_warp.export.trajectory import AgentTrajectory, agent_trajectory_from_model, articulation_bodies  # noqa: E402
from buddy_warp.export.usd import ExportError, validate_usd, write_usd  # noqa: E402
from buddy_warp.skeleton import BONES, JOINT_INDEX, NUM_JOINTS, axis_angle_to_matrix, forward_kinematics  # noqa: E402

FRAMES = 9
FPS = 24.0
GEO_SPHERE, GEO_CAPSULE, GEO_CYLINDER, GEO_BOX = 3, 4, 6, 7


def two_person_clip(frames: int = FRAMES, fps: float = FPS) -> InteractionClip:
    """Two T-posed people 1.2 m apart facing each other, person a walking forward, arms swinging."""
    rot = np.broadcast_to(np.eye(3), (frames, 2, NUM_JOINTS, 3, 3)).copy()
    phase = np.linspace(0.0, 1.0, frames)
    rot[:, 1, 0] = axis_angle_to_matrix(np.array([0.0, 0.0, np.pi]))
    rot[:, 0, JOINT_INDEX["l_shoulder"]] = axis_angle_to_matrix(np.stack([0.8 * phase, 0 * phase, 0 * phase], -1))
    root = np.zeros((frames, 2, 3))
    root[:, :, 2] = 0.95
    root[:, 0, 0] = 0.3 * phase
    root[:, 1, 0] = 1.2
    return InteractionClip(forward_kinematics(rot, root).astype(np.float32), fps, "test_scene")


def changing_graph(clip: InteractionClip) -> EmbeddedGraph:
    """Root edge plus one wrist edge that switches partner halfway through the clip."""
    ei = np.zeros((clip.num_frames, 2, 2), dtype=np.int32)
    ei[:, 1] = (JOINT_INDEX["l_wrist"], JOINT_INDEX["r_wrist"])
    ei[clip.num_frames // 2 :, 1] = (JOINT_INDEX["r_wrist"], JOINT_INDEX["l_wrist"])
    return EmbeddedGraph.from_edges(clip, ei)


@pytest.fixture(scope="session")
def newton_model():
    """Two articulated agents (base box + cylinder wheel, arm capsule + sphere hand) and a ground plane."""
    newton = pytest.importorskip("newton")
    import warp as wp

    b = newton.ModelBuilder()
    for a in range(2):
        base = b.add_link(xform=wp.transform((2.0 * a, 0.0, 0.5), wp.quat_identity()), mass=1.0, label=f"agent{a}/base")
        b.add_shape_box(base, hx=0.2, hy=0.1, hz=0.05)
        b.add_shape_cylinder(
            base, radius=0.05, half_height=0.02,
            xform=wp.transform((0.1, 0.0, 0.0), wp.quat_from_axis_angle(wp.vec3(1.0, 0.0, 0.0), 0.5 * np.pi)),
        )  # fmt: skip
        arm = b.add_link(xform=wp.transform((2.0 * a, 0.0, 0.8), wp.quat_identity()), mass=1.0, label=f"agent{a}/arm")
        b.add_shape_capsule(arm, radius=0.03, half_height=0.2, xform=wp.transform((0.0, 0.0, 0.1), wp.quat_identity()))
        b.add_shape_sphere(arm, radius=0.05, xform=wp.transform((0.0, 0.0, 0.35), wp.quat_identity()))
        root = b.add_joint_free(base)
        hinge = b.add_joint_revolute(base, arm, axis=(0.0, 1.0, 0.0))
        b.add_articulation([root, hinge], label=f"agent{a}")
    b.add_ground_plane()
    return b.finalize(device="cpu")


def moving_body_q(num_bodies: int, frames: int = FRAMES) -> np.ndarray:
    """[frames, bodies, 7] poses: each body translated along a line and spun about Z, all distinct."""
    t = np.linspace(0.0, 1.0, frames)[:, None]
    body = np.arange(num_bodies)[None, :]
    q = np.zeros((frames, num_bodies, 7), dtype=np.float32)
    q[..., 0] = 0.5 * t + body
    q[..., 1] = 0.1 * body
    q[..., 2] = 0.5 + 0.2 * t * (body + 1)
    angle = 0.7 * t * (body + 1)
    q[..., 5] = np.sin(angle / 2)
    q[..., 6] = np.cos(angle / 2)
    return q


@pytest.fixture(scope="session")
def scene_inputs(newton_model):
    clip = two_person_clip()
    graph = changing_graph(clip)
    body_q = moving_body_q(newton_model.body_count)
    agents = [
        agent_trajectory_from_model(newton_model, body_q, bodies, f"agent{i}_box", "box")
        for i, bodies in enumerate(articulation_bodies(newton_model))
    ]
    return graph, agents, body_q


@pytest.fixture(scope="session")
def written(tmp_path_factory, scene_inputs):
    graph, agents, _ = scene_inputs
    out = tmp_path_factory.mktemp("export")
    terms = {"r_ic": np.linspace(0.0, 1.0, FRAMES), "d_l": np.linspace(2.0, 0.5, FRAMES)}
    vertices = simulated_vertices(graph)
    usd = write_usd(out / "pair.usda", graph, agents, simulated_vertices=vertices)
    rrd = write_rrd(
        out / "pair.rrd", graph, agents, reward_terms=terms, simulated_vertices=vertices, metadata={"motion": "test"}
    )
    return usd, rrd, terms


def simulated_vertices(graph: EmbeddedGraph) -> np.ndarray:
    """Stand-in agent graph vertices [T, 2, 22, 3]: the demonstration shrunk to 60 % and lifted."""
    return (0.6 * graph.clip.positions + np.array([0.0, 0.0, 0.1])).astype(np.float32)


def test_model_agents_take_their_own_bodies_and_collision_shapes(newton_model, scene_inputs):
    _, agents, body_q = scene_inputs
    assert [a.body_names for a in agents] == [("base", "arm"), ("base", "arm")]
    for i, agent in enumerate(agents):
        np.testing.assert_array_equal(agent.body_q, body_q[:, [2 * i, 2 * i + 1]])
        assert agent.shape_type.tolist() == [GEO_BOX, GEO_CYLINDER, GEO_CAPSULE, GEO_SPHERE]
        assert agent.shape_body.tolist() == [0, 0, 1, 1]
        np.testing.assert_allclose(agent.shape_scale[0], [0.2, 0.1, 0.05], rtol=1e-6)
        np.testing.assert_allclose(agent.shape_scale[2, :2], [0.03, 0.2], rtol=1e-6)
        np.testing.assert_allclose(agent.shape_transform[3, :3], [0.0, 0.0, 0.35], atol=1e-7)


def test_usd_stage_is_z_up_metres_and_clip_timed(written):
    stage = Usd.Stage.Open(str(written[0]))
    assert UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.z
    assert UsdGeom.GetStageMetersPerUnit(stage) == 1.0
    assert stage.GetTimeCodesPerSecond() == FPS
    assert stage.GetStartTimeCode() == 0
    assert stage.GetEndTimeCode() == FRAMES - 1
    assert stage.GetDefaultPrim().GetPath() == "/World"


def test_usd_has_a_root_per_agent_and_the_demonstration(written):
    stage = Usd.Stage.Open(str(written[0]))
    children = {p.GetName() for p in stage.GetPrimAtPath("/World").GetChildren()}
    assert {"Demonstration", "agent0_box", "agent1_box"} <= children
    for agent in ("agent0_box", "agent1_box"):
        bodies = stage.GetPrimAtPath(f"/World/{agent}").GetChildren()
        assert [b.GetName() for b in bodies] == ["base", "arm"]
        for body in bodies:
            assert body.IsA(UsdGeom.Xform)
            gprims = [p for p in Usd.PrimRange(body) if p.IsA(UsdGeom.Gprim)]
            assert len(gprims) == 2
    kinds = {p.GetTypeName() for p in Usd.PrimRange(stage.GetPrimAtPath("/World/agent0_box")) if p.IsA(UsdGeom.Gprim)}
    assert kinds == {"Cube", "Cylinder", "Capsule", "Sphere"}


def test_usd_body_samples_equal_the_input_transforms(written, scene_inputs):
    _, _, body_q = scene_inputs
    stage = Usd.Stage.Open(str(written[0]))
    for global_body, path in enumerate(["agent0_box/base", "agent0_box/arm", "agent1_box/base", "agent1_box/arm"]):
        xf = UsdGeom.Xformable(stage.GetPrimAtPath(f"/World/{path}"))
        ops = {op.GetOpType(): op for op in xf.GetOrderedXformOps()}
        translate = ops[UsdGeom.XformOp.TypeTranslate]
        orient = ops[UsdGeom.XformOp.TypeOrient]
        assert translate.GetTimeSamples() == list(range(FRAMES))
        assert orient.GetTimeSamples() == list(range(FRAMES))
        for t in range(FRAMES):
            np.testing.assert_allclose(np.array(translate.Get(t)), body_q[t, global_body, :3], atol=1e-6)
            q = orient.Get(t)
            np.testing.assert_allclose([*q.GetImaginary(), q.GetReal()], body_q[t, global_body, 3:], atol=1e-6)


def test_usd_capsule_world_position_follows_the_body(written, scene_inputs):
    """The arm capsule sits 0.1 m along its body's z axis: its world centre is body_q applied to it."""
    _, _, body_q = scene_inputs
    stage = Usd.Stage.Open(str(written[0]))
    capsule = next(p for p in Usd.PrimRange(stage.GetPrimAtPath("/World/agent0_box/arm")) if p.GetTypeName() == "Capsule")
    assert UsdGeom.Capsule(capsule).GetHeightAttr().Get() == pytest.approx(0.4)
    assert UsdGeom.Capsule(capsule).GetRadiusAttr().Get() == pytest.approx(0.03)
    t = FRAMES - 1
    centre = UsdGeom.Xformable(capsule).ComputeLocalToWorldTransform(t).ExtractTranslation()
    px, py, pz, qx, qy, qz, qw = body_q[t, 1].astype(np.float64)
    # z axis of the rotation (qx, qy, qz, qw), float64 by hand
    z_axis = np.array([2 * (qx * qz + qw * qy), 2 * (qy * qz - qw * qx), 1 - 2 * (qx * qx + qy * qy)])
    np.testing.assert_allclose(np.array(centre), np.array([px, py, pz]) + 0.1 * z_axis, atol=1e-5)


def test_usd_demonstration_joints_bones_and_edges_follow_the_clip(written, scene_inputs):
    graph, _, _ = scene_inputs
    pos = graph.clip.positions
    stage = Usd.Stage.Open(str(written[0]))
    joints = UsdGeom.Points(stage.GetPrimAtPath("/World/Demonstration/person_b/Joints"))
    bones = UsdGeom.BasisCurves(stage.GetPrimAtPath("/World/Demonstration/person_a/Bones"))
    edges = UsdGeom.BasisCurves(stage.GetPrimAtPath("/World/Demonstration/Edges"))
    assert len(joints.GetPointsAttr().GetTimeSamples()) == FRAMES
    assert len(edges.GetPointsAttr().GetTimeSamples()) == FRAMES
    assert list(bones.GetCurveVertexCountsAttr().Get()) == [2] * len(BONES)
    for t in (0, FRAMES - 1):
        np.testing.assert_allclose(np.array(joints.GetPointsAttr().Get(t)), pos[t, 1], atol=1e-6)
        segs = np.array(bones.GetPointsAttr().Get(t)).reshape(-1, 2, 3)
        np.testing.assert_allclose(segs[:, 0], pos[t, 0, BONES[:, 0]], atol=1e-6)
        np.testing.assert_allclose(segs[:, 1], pos[t, 0, BONES[:, 1]], atol=1e-6)
    # the wrist edge switches partner halfway: its endpoints follow
    early = np.array(edges.GetPointsAttr().Get(0)).reshape(-1, 2, 3)
    late = np.array(edges.GetPointsAttr().Get(FRAMES - 1)).reshape(-1, 2, 3)
    lw, rw = JOINT_INDEX["l_wrist"], JOINT_INDEX["r_wrist"]
    np.testing.assert_allclose(early[1], [pos[0, 0, lw], pos[0, 1, rw]], atol=1e-6)
    np.testing.assert_allclose(late[1], [pos[-1, 0, rw], pos[-1, 1, lw]], atol=1e-6)
    np.testing.assert_allclose(early[0], [pos[0, 0, 0], pos[0, 1, 0]], atol=1e-6)
    colors_early = np.array(edges.GetDisplayColorAttr().Get(0))
    colors_late = np.array(edges.GetDisplayColorAttr().Get(FRAMES - 1))
    assert colors_early.shape == (2, 3)
    assert not np.allclose(colors_early[1], colors_late[1])  # a different edge, a different colour
    np.testing.assert_allclose(colors_early[0], colors_late[0])  # the root edge keeps its colour


def test_usd_passes_the_usd_compliance_checks(written):
    assert validate_usd(written[0]) == []


def rerun_cli() -> list[str]:
    return [sys.executable, "-m", "rerun_cli"]


def test_rrd_verifies_and_stats_read_it_with_the_rerun_cli(written):
    rrd = written[1]
    verify = subprocess.run([*rerun_cli(), "rrd", "verify", str(rrd)], capture_output=True, text=True, timeout=60)
    assert verify.returncode == 0, verify.stderr
    stats = subprocess.run([*rerun_cli(), "rrd", "stats", str(rrd)], capture_output=True, text=True, timeout=60)
    assert stats.returncode == 0, stats.stderr
    assert "num_entity_paths" in stats.stdout + stats.stderr


def rrd_chunks(path: Path) -> dict[str, list]:
    from rerun.chunk import RrdReader

    chunks: dict[str, list] = {}
    for chunk in RrdReader(path).stream().to_chunks():
        chunks.setdefault(chunk.entity_path, []).append(chunk)
    return chunks


def column(chunks: list, name: str) -> list:
    for chunk in chunks:
        batch = chunk.to_record_batch()
        for field_name in batch.schema.names:
            if field_name == name:
                return batch.column(field_name).to_pylist()
    raise AssertionError(f"no column {name}")


def test_rrd_holds_skeletons_bodies_edges_and_reward_series_per_frame(written, scene_inputs):
    graph, _, body_q = scene_inputs
    chunks = rrd_chunks(written[1])
    expected = {
        "/world/demonstration/person_a/joints",
        "/world/demonstration/person_b/bones",
        "/world/demonstration/edges",
        "/world/agent0_box/base",
        "/world/agent1_box/arm",
        "/world/agent1_box/arm/shape_2",
        "/rewards/r_ic",
        "/rewards/d_l",
        "/metadata",
        "/world/simulated_graph/edges",
        "/world/simulated_graph/agent1_vertices",
    }
    assert expected <= set(chunks)
    frames = column(chunks["/world/agent1_box/arm"], "frame")
    assert sorted(frames) == list(range(FRAMES))
    order = np.argsort(frames)
    translation = np.array(column(chunks["/world/agent1_box/arm"], "Transform3D:translation"), dtype=np.float64)[:, 0]
    np.testing.assert_allclose(translation[order], body_q[:, 3, :3], atol=1e-6)
    quaternion = np.array(column(chunks["/world/agent1_box/arm"], "Transform3D:quaternion"), dtype=np.float64)[:, 0]
    np.testing.assert_allclose(quaternion[order], body_q[:, 3, 3:], atol=1e-6)
    joints = column(chunks["/world/demonstration/person_b/joints"], "Points3D:positions")
    assert len(joints) == FRAMES and all(len(row) == NUM_JOINTS for row in joints)
    edges = column(chunks["/world/demonstration/edges"], "LineStrips3D:strips")
    assert len(edges) == FRAMES and all(len(row) == graph.num_edges for row in edges)
    labels = column(chunks["/world/demonstration/edges"], "LineStrips3D:labels")
    assert labels[0] == ["pelvis-pelvis", "l_wrist-r_wrist"]


def test_rrd_reward_series_and_metadata_read_back(written):
    _, rrd, terms = written
    chunks = rrd_chunks(rrd)
    frames = column(chunks["/rewards/d_l"], "frame")
    values = np.array([row[0] for row in column(chunks["/rewards/d_l"], "Scalars:scalars")])
    np.testing.assert_allclose(values[np.argsort(frames)], terms["d_l"])
    text = column(chunks["/metadata"], "TextDocument:text")[0]
    text = text[0] if isinstance(text, list) else text
    assert '"scene": "test_scene"' in text and '"motion": "test"' in text


def test_agent_with_wrong_frame_count_is_refused(tmp_path, scene_inputs):
    graph, agents, _ = scene_inputs
    short = AgentTrajectory(
        agents[0].name, agents[0].embodiment, agents[0].body_names, agents[0].body_q[:3],
        agents[0].shape_body, agents[0].shape_type, agents[0].shape_scale, agents[0].shape_transform,
    )  # fmt: skip
    with pytest.raises(ExportError, match="3 frames"):
        write_usd(tmp_path / "x.usda", graph, [short])
    assert not (tmp_path / "x.usda").exists()


def test_unwritable_target_is_an_export_error(tmp_path, scene_inputs):
    graph, agents, _ = scene_inputs
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    with pytest.raises(ExportError, match="cannot write"):
        write_usd(blocker / "x.usda", graph, agents)
    with pytest.raises(ExportError, match="cannot write"):
        write_rrd(blocker / "x.rrd", graph, agents)


REPO = Path(__file__).resolve().parents[1]


def run_cli_in_process(capsys, argv: list[str]) -> tuple[int, str]:
    from train.export import main

    with pytest.raises(SystemExit) as exit_info:
        main(argv)
    return exit_info.value.code, capsys.readouterr().err


def test_unknown_scene_is_one_line_and_exit_2_from_the_command_line(tmp_path):
    result = subprocess.run(
        [sys.executable, "-m", "train.export", "--scene", "no_such_scene", "--rrd", str(tmp_path / "x.rrd")],
        cwd=REPO, capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert result.returncode == 2
    lines = [line for line in result.stderr.splitlines() if line.startswith("error:")]
    assert len(lines) == 1 and "no_such_scene" in lines[0] and "circling" in lines[0]
    assert "Traceback" not in result.stderr
    assert not (tmp_path / "x.rrd").exists()


@pytest.mark.parametrize(
    "argv, names",
    [
        (["--run", "{tmp}/missing_run"], "missing_run"),
        (["--run", "{tmp}"], "run.json"),
        (["--usd", "{tmp}/a_file/out.usda"], "a_file"),
        (["--rrd", "{tmp}/a_file/out.rrd"], "a_file"),
        (["--rrd", "{tmp}/out.txt"], ".rrd"),
        (["--agents", "stretch,teapot"], "teapot"),
        (["--eig", "{tmp}/none.npz"], "none.npz"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(capsys, tmp_path, argv, names):
    (tmp_path / "a_file").write_text("")
    code, err = run_cli_in_process(capsys, [a.format(tmp=tmp_path) for a in argv])
    assert code == 2
    assert err.count("\n") == 1 and err.startswith("error:") and names in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a_file"]


@pytest.fixture(scope="session")
def short_scene_eig(tmp_path_factory):
    """The first frames of the circling scene with the root edge and the wrists (a file for --eig)."""
    scenes = pytest.importorskip("scenes")
    clip = scenes.generate("circling", 0)
    short = InteractionClip(clip.positions[:FRAMES], clip.fps, clip.scene, source="circling, first frames")
    path = tmp_path_factory.mktemp("eig") / "eig.npz"
    changing_graph(short).save(path)
    return path


@pytest.fixture(scope="session")
def policy_run(tmp_path_factory, short_scene_eig):
    """A transfer run folder holding an untrained policy for the short circling clip."""
    torch = pytest.importorskip("torch")
    import json

    from buddy_warp.eig import load_eig
    from buddy_warp.pipeline import make_env, make_policy

    run = tmp_path_factory.mktemp("run")
    eig = load_eig(short_scene_eig)
    eig.save(run / "eig.npz")
    agents = ("stretch", "stretch")
    env = make_env(agents, eig, 1, "cpu", 0)
    torch.manual_seed(0)
    policy = make_policy(env, agents)
    torch.save({"policy": policy.state_dict(), "iteration": 3}, run / "checkpoint.pt")
    (run / "run.json").write_text(json.dumps({"scene": "circling", "agents": list(agents), "eig": "test graph"}))
    return run


def test_cli_exports_the_ik_baseline_through_the_simulator(capsys, tmp_path, short_scene_eig):
    from train.export import main

    usd, rrd = tmp_path / "out" / "ik.usda", tmp_path / "out" / "ik.rrd"
    main(["--scene", "circling", "--eig", str(short_scene_eig), "--usd", str(usd), "--rrd", str(rrd), "--no-progress"])
    stage = Usd.Stage.Open(str(usd))
    assert stage.GetEndTimeCode() == FRAMES - 1
    agents = [p for p in stage.GetPrimAtPath("/World").GetChildren() if p.GetName().startswith("agent")]
    assert [p.GetName() for p in agents] == ["agent0_stretch", "agent1_stretch"]
    for agent in agents:
        for body in agent.GetChildren():
            assert any(p.IsA(UsdGeom.Gprim) for p in Usd.PrimRange(body)), body.GetPath()
            assert len(UsdGeom.Xformable(body).GetOrderedXformOps()[0].GetTimeSamples()) == FRAMES
    assert validate_usd(usd) == []
    assert stage.GetPrimAtPath("/World/SimulatedGraph/Edges").IsA(UsdGeom.BasisCurves)
    chunks = rrd_chunks(rrd)
    assert {"/rewards/r_ic", "/rewards/d_l", "/world/agent1_stretch/base", "/world/simulated_graph/edges"} <= set(chunks)
    r_ic = np.array([row[0] for row in column(chunks["/rewards/r_ic"], "Scalars:scalars")])
    assert len(r_ic) == FRAMES - 1 and np.all((r_ic >= 0) & (r_ic <= 1))
    text = column(chunks["/metadata"], "TextDocument:text")[0]
    assert "IK-retargeting baseline" in (text[0] if isinstance(text, list) else text)


def test_export_run_plays_the_runs_policy(policy_run):
    from buddy_warp.export.runs import export_run

    written = export_run(policy_run, progress=False)
    assert written == {"usd": policy_run / "export.usda", "rrd": policy_run / "export.rrd", "video": policy_run / "video.mp4"}
    stage = Usd.Stage.Open(str(written["usd"]))
    assert stage.GetTimeCodesPerSecond() == 30.0 and stage.GetEndTimeCode() == FRAMES - 1
    assert stage.GetPrimAtPath("/World/agent0_stretch/base").IsA(UsdGeom.Xform)
    chunks = rrd_chunks(written["rrd"])
    text = column(chunks["/metadata"], "TextDocument:text")[0]
    assert "policy" in (text[0] if isinstance(text, list) else text) and "iteration 3" in str(text)


def quat_mul_xyzw(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return np.array([aw * bx + ax * bw + ay * bz - az * by, aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw, aw * bw - ax * bx - ay * by - az * bz])  # fmt: skip


def test_kinematic_playback_poses_roots_and_hinges_from_joint_coordinates(newton_model):
    """Free root coordinates are the base pose; the arm is the base rotated by the hinge about y."""
    from types import SimpleNamespace

    from buddy_warp.export.playback import play_kinematic

    frames = 4
    joint_q = np.zeros((frames, 16), dtype=np.float32)
    for t in range(frames):
        for a in range(2):
            yaw = 0.3 * t + a
            joint_q[t, 8 * a : 8 * a + 7] = [0.1 * t, a, 0.5, 0.0, 0.0, np.sin(yaw / 2), np.cos(yaw / 2)]
            joint_q[t, 8 * a + 7] = 0.2 * t - 0.1 * a
    world = SimpleNamespace(model=newton_model, coords_per_world=16, bodies_per_world=4)
    body_q = play_kinematic(world, joint_q)
    assert body_q.shape == (frames, 4, 7)
    for t in range(frames):
        for a in range(2):
            base, arm = body_q[t, 2 * a], body_q[t, 2 * a + 1]
            np.testing.assert_allclose(base, joint_q[t, 8 * a : 8 * a + 7], atol=1e-6)
            angle = float(joint_q[t, 8 * a + 7])
            hinge = np.array([0.0, np.sin(angle / 2), 0.0, np.cos(angle / 2)])
            expected = quat_mul_xyzw(joint_q[t, 8 * a + 3 : 8 * a + 7].astype(np.float64), hinge)
            np.testing.assert_allclose(arm[:3], base[:3], atol=1e-6)
            np.testing.assert_allclose(arm[3:] * np.sign(arm[6]), expected * np.sign(expected[3]), atol=1e-5)


def test_run_with_a_broken_checkpoint_is_one_line_and_exit_2(capsys, tmp_path, policy_run):
    import shutil

    broken = tmp_path / "broken_run"
    shutil.copytree(policy_run, broken, ignore=shutil.ignore_patterns("export.*"))
    (broken / "checkpoint.pt").write_bytes(b"not a checkpoint")
    code, err = run_cli_in_process(capsys, ["--run", str(broken), "--no-progress"])
    assert code == 2 and err.startswith("error:") and "checkpoint.pt" in err and err.count("\n") == 1
    assert not (broken / "export.usda").exists() and not (broken / "export.rrd").exists()


def test_usd_simulated_graph_edges_join_the_agents_vertices(written, scene_inputs):
    graph, _, _ = scene_inputs
    vertices = simulated_vertices(graph)
    stage = Usd.Stage.Open(str(written[0]))
    edges = UsdGeom.BasisCurves(stage.GetPrimAtPath("/World/SimulatedGraph/Edges"))
    points = UsdGeom.Points(stage.GetPrimAtPath("/World/SimulatedGraph/agent0_vertices"))
    lw, rw = JOINT_INDEX["l_wrist"], JOINT_INDEX["r_wrist"]
    for t, (i, j) in ((0, (lw, rw)), (FRAMES - 1, (rw, lw))):
        segs = np.array(edges.GetPointsAttr().Get(t)).reshape(-1, 2, 3)
        np.testing.assert_allclose(segs[1], [vertices[t, 0, i], vertices[t, 1, j]], atol=1e-6)
        np.testing.assert_allclose(np.array(points.GetPointsAttr().Get(t)), vertices[t, 0], atol=1e-6)


def test_vertex_positions_apply_each_bodys_pose_to_its_offsets():
    from buddy_warp.export.playback import vertex_positions

    rng = np.random.default_rng(3)
    quat = rng.normal(size=(5, 3, 4))
    quat /= np.linalg.norm(quat, axis=-1, keepdims=True)
    body_q = np.concatenate([rng.normal(size=(5, 3, 3)), quat], axis=-1)
    vertex_body = np.array([[2, 0], [1, 1]])
    offset = rng.normal(size=(2, 2, 3))
    got = vertex_positions(body_q, vertex_body, offset)
    assert got.shape == (5, 2, 2, 3)
    for t in range(5):
        for a in range(2):
            for n in range(2):
                x, y, z, w = body_q[t, vertex_body[a, n], 3:]
                rot = np.array([
                    [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                    [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                    [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
                ])  # fmt: skip
                expected = body_q[t, vertex_body[a, n], :3] + rot @ offset[a, n]
                np.testing.assert_allclose(got[t, a, n], expected, atol=1e-5)
