"""The four embodiments: models that load in Newton and C MuJoCo, stand and drive under PD, the
vertex correspondence to the SMPL demonstrator, and the IK-retargeting baseline.

One Newton world holds all four agents side by side (one SolverMuJoCo build for the session); C
MuJoCo's compiler and kinematics are the independent reference for masses, heights and positions.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys

import mujoco
import numpy as np
import pytest
import torch

from buddy_warp import skeleton
from buddy_warp.clip import InteractionClip
from buddy_warp.embodiments import EMBODIMENT_NAMES, ROOT_COORDS, Embodiment, correspond, get_embodiment
from buddy_warp.errors import BuddyError
from buddy_warp.quat import yaw_of
from buddy_warp.retarget import ik_retarget

SIM_DT = 1.0 / 120.0
SIM_SECONDS = 3.0
SPACING = 3.0  # m between agents: far enough never to touch
WHEEL_SPEED = 3.0  # rad/s target on both Stretch wheels


def _mujoco_model(name: str) -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_string(get_embodiment(name).mjcf_text())


def _mujoco_neutral(name: str) -> tuple[mujoco.MjModel, mujoco.MjData]:
    model = _mujoco_model(name)
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("neutral").id)
    mujoco.mj_kinematics(model, data)
    return model, data


def _mujoco_shape_top(model: mujoco.MjModel, data: mujoco.MjData) -> float:
    """Highest point of any geom (sphere, capsule, cylinder, box), from C MuJoCo's geom frames."""
    top = -np.inf
    for g in range(model.ngeom):
        size, rot, z = model.geom_size[g], data.geom_xmat[g].reshape(3, 3), data.geom_xpos[g, 2]
        kind = model.geom_type[g]
        if kind == mujoco.mjtGeom.mjGEOM_SPHERE:
            extent = size[0]
        elif kind == mujoco.mjtGeom.mjGEOM_CAPSULE:
            extent = abs(rot[2, 2]) * size[1] + size[0]
        elif kind == mujoco.mjtGeom.mjGEOM_CYLINDER:
            extent = abs(rot[2, 2]) * size[1] + np.sqrt(max(0.0, 1 - rot[2, 2] ** 2)) * size[0]
        else:
            extent = float(np.abs(rot[2]) @ size)
        top = max(top, z + extent)
    return float(top)


@pytest.fixture(scope="session")
def side_by_side_run():
    """All four agents in one world, 3 s under PD at their neutral targets; the Stretch drives forward.

    Returns (layouts, q0, q_end, body_q_end, root_z [steps, agents]).
    """
    import newton
    import warp as wp

    scene = newton.ModelBuilder()
    scene.add_ground_plane()
    layouts = {}
    for i, name in enumerate(EMBODIMENT_NAMES):
        place = wp.transform((0.0, SPACING * i, 0.0), wp.quat_identity())
        layouts[name] = get_embodiment(name).add_to_builder(scene, place)
    model = scene.finalize(device="cpu")
    s0, s1, control = model.state(), model.state(), model.control()
    newton.eval_fk(model, model.joint_q, model.joint_qd, s0)
    stretch = layouts["stretch"]
    target_qd = control.joint_target_qd.numpy()
    names = [j.name for j in get_embodiment("stretch").actuated_joints]
    for wheel in ("left_wheel", "right_wheel"):
        target_qd[stretch.dof_start + 6 + names.index(wheel)] = WHEEL_SPEED
    control.joint_target_qd.assign(target_qd)
    solver = newton.solvers.SolverMuJoCo(model, njmax=600, nconmax=200)
    q0 = s0.joint_q.numpy().copy()
    root_z = []
    for _ in range(int(SIM_SECONDS / SIM_DT)):
        solver.step(s0, s1, control, None, SIM_DT)
        s0, s1 = s1, s0
        q = s0.joint_q.numpy()
        root_z.append([q[layouts[n].coord_start + 2] for n in EMBODIMENT_NAMES])
    return layouts, q0, s0.joint_q.numpy().copy(), s0.body_q.numpy().copy(), np.array(root_z)


def _up_axis(quat_xyzw: np.ndarray) -> np.ndarray:
    x, y, z, w = quat_xyzw
    return np.array([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)])


# -- descriptions -----------------------------------------------------------------------------


def test_a_body_s_content_key_is_stable_and_changes_with_its_model_or_actuation():
    from dataclasses import replace

    go2ar = get_embodiment("go2ar")
    assert go2ar.content_key == replace(go2ar).content_key and len(go2ar.content_key) == 16
    keys = {get_embodiment(name).content_key for name in ("go2ar", "stretch", "humanoid", "child")}
    assert len(keys) == 4
    assert replace(go2ar, action_scale={**go2ar.action_scale, "default": 0.5}).content_key != go2ar.content_key
    assert replace(go2ar, gait_frequency=2.0).content_key != go2ar.content_key
    assert replace(go2ar, mjcf=lambda: go2ar.mjcf_text() + "<!-- -->").content_key != go2ar.content_key


def test_unknown_embodiment_is_a_user_error_naming_the_known_ones():
    with pytest.raises(BuddyError, match="humanoid, child, go2ar, stretch"):
        get_embodiment("robot")


@pytest.mark.parametrize("name", EMBODIMENT_NAMES)
def test_mjcf_loads_in_c_mujoco_with_one_actuator_per_action(name):
    e = get_embodiment(name)
    model = _mujoco_model(name)
    assert model.nu == e.action_dim
    assert model.nq == e.coord_count and model.nv == e.dof_count
    assert model.nmesh == 0  # primitive shapes only
    assert e.action_dim == {"humanoid": 63, "child": 63, "go2ar": 18, "stretch": 6}[name]


def test_the_childs_fastest_servo_rings_no_faster_than_the_adults():
    """sqrt(kp / inertia) per hinge, the inertia the mass matrix's diagonal at rest (armature
    included): the fastest servo bounds the stable sim step, so the child's must not outrun the
    adult's (its armature-dominated joints would by sqrt 2 with armature scaled as mass x length^2)."""

    def frequencies(name: str) -> np.ndarray:
        model, data = _mujoco_neutral(name)
        mujoco.mj_forward(model, data)
        dofs = model.jnt_dofadr[model.actuator_trnid[:, 0]]
        inertia, unit, column = np.zeros(len(dofs)), np.zeros(model.nv), np.zeros(model.nv)
        for k, dof in enumerate(dofs):  # the mass matrix's diagonal, armature included
            unit[:] = 0.0
            unit[dof] = 1.0
            mujoco.mj_mulM(model, data, column, unit)
            inertia[k] = column[dof]
        return np.sqrt(model.actuator_gainprm[:, 0] / inertia)

    adult, child = frequencies("humanoid"), frequencies("child")
    assert child.max() <= 1.15 * adult.max()
    assert (child / adult).min() == pytest.approx(1.0, abs=0.01)  # where armature dominates: equal


def test_the_child_stands_under_the_zero_action_with_the_training_reset_noise():
    import scenes
    from buddy_warp import pipeline
    from buddy_warp.baselines import zero_controller
    from buddy_warp.env import EnvConfig

    env = pipeline.make_env(("child", "child"), pipeline.placeholder_graph(scenes.generate("handshake", 0)), 8, "cpu", 0,
                            EnvConfig(episode_seconds=10.0))  # fmt: skip
    act, step = zero_controller(env)
    obs, falls = env.reset(), 0
    for _ in range(300):  # 5 s
        obs, _, done, _ = step(act(obs))
        falls += int(done.sum())
    assert falls <= 1


@pytest.mark.parametrize("name", EMBODIMENT_NAMES)
def test_newton_model_mass_matches_c_mujoco_and_the_spec(name):
    e = get_embodiment(name)
    assert e.mass == pytest.approx(float(_mujoco_model(name).body_mass.sum()), rel=1e-3)
    assert e.mass == pytest.approx(e.nominal_mass, rel=0.05)


@pytest.mark.parametrize("name", EMBODIMENT_NAMES)
def test_neutral_height_matches_c_mujoco_geometry(name):
    model, data = _mujoco_neutral(name)
    assert get_embodiment(name).height == pytest.approx(_mujoco_shape_top(model, data), abs=2e-3)


def test_json_cli_reports_the_built_models():
    out = subprocess.run(
        [sys.executable, "-m", "buddy_warp.embodiments", "--json"], capture_output=True, text=True, check=True
    ).stdout
    rows = {row["name"]: row for row in json.loads(out)}
    assert tuple(rows) == EMBODIMENT_NAMES
    heights = {"humanoid": (1.6, 1.8), "child": (0.8, 0.9), "go2ar": (0.3, 1.0), "stretch": (1.3, 1.5)}
    for name, row in rows.items():
        model = _mujoco_model(name)
        assert row["mass"] == pytest.approx(float(model.body_mass.sum()), rel=1e-3)
        assert row["mass"] == pytest.approx({"humanoid": 70, "child": 35, "go2ar": 18.3, "stretch": 24}[name], rel=0.05)
        assert heights[name][0] < row["height"] < heights[name][1]
        assert row["action_dim"] == model.nu
        assert row["bodies"] == [model.body(b).name for b in range(1, model.nbody)]
        assert set(row["end_effectors"]) <= set(row["vertices"])


@pytest.mark.parametrize("name", EMBODIMENT_NAMES)
def test_body_indices_follow_newtons_body_order(name):
    import newton

    e = get_embodiment(name)
    builder = newton.ModelBuilder()
    layout = e.add_to_builder(builder)
    labels = builder.body_label[layout.body_start : layout.body_start + layout.body_count]
    assert [label.rsplit("/", 1)[-1] for label in labels] == list(e.body_names)
    for v in e.vertices:
        assert labels[e.body_index(v.body)].endswith("/" + v.body)


def test_go2ar_joints_take_their_default_classes_and_own_attributes():
    """Ranges, gains and effort limits as assets/go2ar.xml declares them through its default classes."""
    joints = {j.name: j for j in get_embodiment("go2ar").actuated_joints}
    assert (joints["FR_hip"].lower, joints["FR_hip"].upper) == (-1.0472, 1.0472)
    assert (joints["RL_thigh"].lower, joints["RL_thigh"].upper) == (-0.5236, 4.5379)
    calf = joints["RR_calf"]
    assert (calf.lower, calf.upper, calf.effort_limit) == (-2.7227, -0.83776, 45.43)
    assert (joints["FL_calf"].kp, joints["FL_calf"].kd) == (150.0, 3.0)
    assert (joints["arm_2"].lower, joints["arm_2"].upper, joints["arm_2"].effort_limit) == (0.0, 3.14, 30.0)
    assert (joints["arm_2"].kp, joints["arm_2"].kd) == (150.0, 5.0)
    assert (joints["arm_5"].kp, joints["arm_5"].kd, joints["arm_5"].effort_limit) == (30.0, 1.0, 10.0)
    assert [j.neutral for j in joints.values()][12:15] == [0.0, 1.5708, 1.5708]


def test_stretch_wheels_are_unlimited_velocity_drives_and_the_lift_a_position_drive():
    joints = {j.name: j for j in get_embodiment("stretch").actuated_joints}
    wheel, lift = joints["left_wheel"], joints["lift"]
    assert (wheel.mode, wheel.kp, wheel.kd, wheel.effort_limit) == ("velocity", 0.0, 10.0, 20.0)
    assert wheel.lower == -np.inf and wheel.upper == np.inf
    assert (lift.mode, lift.kp, lift.kd) == ("position", 8000.0, 400.0)
    assert (lift.lower, lift.upper, lift.neutral) == (0.0, 1.1, 0.5)


_ONE_HINGE = """<mujoco><worldbody><body name="base"><freejoint/><geom size="0.1"/>
  <body name="link"><joint name="hinge" range="-90 45" actuatorfrcrange="-5 5"/><geom size="0.1"/></body>
</body></worldbody>{actuator}{keyframe}</mujoco>"""
_NEUTRAL = '<keyframe><key name="neutral" qpos="0 0 0 1 0 0 0 0"/></keyframe>'
_POSITION = '<actuator><position joint="hinge" kp="10"/></actuator>'


def _one_hinge(actuator: str, keyframe: str) -> Embodiment:
    xml = _ONE_HINGE.format(actuator=actuator, keyframe=keyframe)
    return Embodiment("toy", "a hinge", "base", (), (), 0.0, 1.0, {"default": 1.0}, mjcf=lambda: xml)


def test_joint_ranges_in_degrees_are_read_in_radians():
    (hinge,) = _one_hinge(_POSITION, _NEUTRAL).actuated_joints  # MJCF's default angle unit is the degree
    assert (hinge.lower, hinge.upper) == pytest.approx((-math.pi / 2, math.pi / 4))
    assert (hinge.kp, hinge.kd, hinge.effort_limit) == (10.0, 0.0, 5.0)


@pytest.mark.parametrize(
    ("actuator", "keyframe", "message"),
    [
        ("", _NEUTRAL, "'hinge' has no actuator"),
        (_POSITION, "", "no keyframe 'neutral'"),
        ('<actuator><motor joint="hinge"/></actuator>', _NEUTRAL, "neither a position nor a velocity servo"),
    ],
)
def test_an_mjcf_the_embodiment_cannot_drive_is_a_user_error_naming_it(actuator, keyframe, message):
    with pytest.raises(BuddyError, match=f"toy: .*{message}"):
        _one_hinge(actuator, keyframe).actuated_joints


@pytest.mark.parametrize("name", EMBODIMENT_NAMES)
def test_actions_map_inside_the_joint_limits(name):
    e = get_embodiment(name)
    for j, lo, hi, vel in zip(
        e.actuated_joints,
        e.action_offset - e.action_scale_array,
        e.action_offset + e.action_scale_array,
        e.velocity_controlled,
    ):
        if vel:
            assert lo == -j.action_scale and hi == j.action_scale
        else:
            assert j.lower - 1e-9 <= j.neutral <= j.upper + 1e-9
            assert max(lo, j.lower) < min(hi, j.upper)  # some excursion is left in the range
            assert j.action_scale <= max(j.upper - j.neutral, j.neutral - j.lower) + 1e-9
    assert e.velocity_controlled.sum() == (2 if name == "stretch" else 0)


# -- physics ----------------------------------------------------------------------------------


@pytest.mark.parametrize("name", EMBODIMENT_NAMES)
def test_every_embodiment_holds_its_neutral_pose_for_three_seconds(name, side_by_side_run):
    layouts, q0, q_end, _, root_z = side_by_side_run
    e, lay = get_embodiment(name), layouts[name]
    column = EMBODIMENT_NAMES.index(name)
    assert np.all(np.isfinite(q_end))
    assert np.all(np.abs(root_z[:, column] - e.neutral_root_height) < 0.1 * e.neutral_root_height)
    root = q_end[lay.coord_start : lay.coord_start + ROOT_COORDS]
    assert _up_axis(root[3:]) @ np.array([0.0, 0.0, 1.0]) > 0.95
    joints = q_end[lay.coord_start + ROOT_COORDS : lay.coord_start + lay.coord_count]
    position = ~e.velocity_controlled
    assert np.max(np.abs(joints - e.neutral_joint_q[ROOT_COORDS:])[position]) < 0.1


def test_stretch_drives_forward_with_both_wheels_turning(side_by_side_run):
    layouts, q0, q_end, _, _ = side_by_side_run
    lay = layouts["stretch"]
    e = get_embodiment("stretch")
    names = [j.name for j in e.actuated_joints]
    moved = q_end[lay.coord_start : lay.coord_start + 2] - q0[lay.coord_start : lay.coord_start + 2]
    assert abs(moved[1]) < 0.05 * moved[0]
    turned = []
    for wheel in ("left_wheel", "right_wheel"):
        turned.append(q_end[lay.coord_start + ROOT_COORDS + names.index(wheel)])
        assert 0.9 * WHEEL_SPEED * SIM_SECONDS < turned[-1] < 1.05 * WHEEL_SPEED * SIM_SECONDS
    # forward is +x; the wheels roll without slipping: the caster (priority over the floor's friction)
    # does not drag the base
    rolled = 0.5 * (turned[0] + turned[1]) * 0.0508
    assert 0.95 * rolled < moved[0] < 1.02 * rolled


def test_go2ar_stands_on_four_feet(side_by_side_run):
    layouts, _, _, body_q, _ = side_by_side_run
    e, lay = get_embodiment("go2ar"), layouts["go2ar"]
    trunk = body_q[lay.body_start + e.body_index("trunk")]
    assert _up_axis(trunk[3:]) @ np.array([0.0, 0.0, 1.0]) > 0.97
    for leg in ("FL", "FR", "RL", "RR"):
        v = e.vertex(f"{leg}_foot")
        b = body_q[lay.body_start + e.body_index(v.body)]
        x, y, z, w = b[3:]
        rot = np.array(
            [[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
             [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
             [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]]
        )  # fmt: skip
        foot_centre = b[:3] + rot @ np.array(v.offset)
        assert foot_centre[2] < 0.022 + 0.01  # the foot sphere (r 0.022) rests on the floor


# -- correspondence ---------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["humanoid", "child"])
def test_humanoid_correspondence_is_the_identity(name):
    corr = correspond(name)
    assert corr.vertex == skeleton.JOINT_NAMES
    assert corr.body == skeleton.JOINT_NAMES  # each joint is its own body (bodies lie in MJCF depth-first order)
    assert np.all(corr.offset == 0.0)


def test_each_human_end_effector_takes_a_distinct_one_where_enough_exist():
    for name in ("humanoid", "go2ar"):
        taken = correspond(name).end_effectors
        non_hand = [taken[e] for e in ("head", "l_foot", "r_foot")]
        assert len(set(non_hand)) == 3
    assert correspond("humanoid").end_effectors == {e: e for e in skeleton.END_EFFECTORS}
    feet = correspond("go2ar").end_effectors
    assert {feet["l_foot"], feet["r_foot"]} == {"FL_foot", "FR_foot"}  # toes point forward: the front legs
    wheels = correspond("stretch").end_effectors
    assert (wheels["l_foot"], wheels["r_foot"]) == ("left_wheel", "right_wheel")


@pytest.mark.parametrize("name", ["go2ar", "stretch"])
def test_single_arm_bodies_map_both_human_arms_to_the_arm(name):
    corr = correspond(name)
    v = dict(zip(skeleton.JOINT_NAMES, corr.vertex))
    assert v["l_wrist"] == v["r_wrist"] == "gripper"
    assert v["l_elbow"] == v["r_elbow"] != "gripper"
    e = get_embodiment(name)
    arm_chain = set()
    vertex = e.vertex("gripper")
    while vertex.parent is not None:
        arm_chain.add(vertex.name)
        vertex = e.vertex(vertex.parent)
    for joint in ("l_elbow", "l_shoulder", "l_collar", "r_elbow", "r_shoulder", "r_collar"):
        assert v[joint] in arm_chain
    assert v["pelvis"] == next(x.name for x in e.vertices if x.parent is None)


@pytest.mark.parametrize("name", EMBODIMENT_NAMES)
def test_correspondence_arrays_are_ready_for_the_kernels(name):
    corr = correspond(name)
    e = get_embodiment(name)
    assert corr.body_index.shape == (22,) and corr.body_index.dtype == np.int32
    assert corr.offset.shape == (22, 3) and corr.offset.dtype == np.float32
    for j in range(22):
        assert corr.body[j] == e.body_names[corr.body_index[j]]
        assert tuple(corr.offset[j]) == pytest.approx(e.vertex(corr.vertex[j]).offset)


# -- IK retargeting ---------------------------------------------------------------------------


def _demonstration(frames: int = 45) -> InteractionClip:
    """An adult waving and turning while walking forward: smooth joint rotations inside the limits."""
    t = np.arange(frames) / 30.0
    aa = np.zeros((frames, 22, 3))
    aa[:, 0, 2] = 0.4 * t  # the pelvis turns
    for side, sign in (("l", 1.0), ("r", -1.0)):
        aa[:, skeleton.JOINT_INDEX[f"{side}_shoulder"], 0] = -sign * (1.2 + 0.3 * np.sin(3 * t))
        aa[:, skeleton.JOINT_INDEX[f"{side}_elbow"], 2] = sign * 0.6 * (1 + np.sin(2 * t))
        aa[:, skeleton.JOINT_INDEX[f"{side}_hip"], 1] = -0.3 * np.sin(2 * t + (0 if side == "l" else np.pi))
    aa[:, skeleton.JOINT_INDEX["spine2"], 1] = 0.2 * np.sin(t)
    root = np.stack([0.3 * t, 0.0 * t, 0.95 + 0.0 * t], axis=-1)
    person = skeleton.forward_kinematics(skeleton.axis_angle_to_matrix(aa), root)
    positions = np.stack([person, person + np.array([1.2, 0.0, 0.0])], axis=1)
    return InteractionClip(positions.astype(np.float32), 30.0, "wave")


def test_ik_retarget_puts_the_child_on_the_scaled_demonstration():
    clip = _demonstration()
    e = get_embodiment("child")
    joint_q = ik_retarget(clip, 0, "child")
    assert joint_q.shape == (len(clip.positions), e.coord_count)
    # Independent reference: C MuJoCo's kinematics of the same coordinates.
    model = _mujoco_model("child")
    data = mujoco.MjData(model)
    names = ["pelvis", *skeleton.END_EFFECTORS]
    bodies = [model.body(n).id for n in names]
    scale = 0.5  # the child's L over the adult demonstrator's L
    for t in range(0, len(joint_q), 4):
        q = joint_q[t].astype(np.float64)
        data.qpos[:] = np.concatenate([q[:3], [q[6]], q[3:6], q[7:]])
        mujoco.mj_kinematics(model, data)
        target = scale * clip.positions[t, 0, [skeleton.JOINT_INDEX[n] for n in names]]
        assert np.max(np.linalg.norm(data.xpos[bodies] - target, axis=-1)) < 0.03
    limits = np.array([(j.lower, j.upper) for j in e.actuated_joints])
    assert np.all(joint_q[:, ROOT_COORDS:] >= limits[:, 0] - 1e-5)
    assert np.all(joint_q[:, ROOT_COORDS:] <= limits[:, 1] + 1e-5)


def test_ik_retarget_keeps_the_stretch_on_the_floor_and_rolls_its_wheels():
    clip = _demonstration()
    e = get_embodiment("stretch")
    joint_q = ik_retarget(clip, 0, "stretch")
    assert np.allclose(joint_q[:, 2], e.neutral_root_height)
    up = np.array([_up_axis(q) for q in joint_q[:, 3:7]])
    assert np.all(up[:, 2] > 0.999)
    names = [j.name for j in e.actuated_joints]
    left = joint_q[:, ROOT_COORDS + names.index("left_wheel")].astype(np.float64)
    right = joint_q[:, ROOT_COORDS + names.index("right_wheel")].astype(np.float64)
    x, y, z, w = joint_q[:-1, 3:7].astype(np.float64).T
    heading = np.stack([1 - 2 * (y * y + z * z), 2 * (x * y + w * z)], axis=-1)  # first column of R
    forward = np.sum(np.diff(joint_q[:, :2].astype(np.float64), axis=0) * heading, axis=-1)
    rolled = (np.diff(left) + np.diff(right)) / 2 * 0.0508  # wheel radius
    assert np.abs(forward).sum() > 0.05
    assert np.allclose(rolled, forward, atol=1e-4)


def test_stretch_turns_in_place_at_the_commanded_rate():
    """Opposite wheel speeds turn the base about its wheel axle at 2 r w / track, without drifting."""
    import newton
    import warp as wp

    e = get_embodiment("stretch")
    scene = newton.ModelBuilder()
    scene.add_ground_plane()
    lay = e.add_to_builder(scene, wp.transform_identity())
    model = scene.finalize(device="cpu")
    s0, s1, control = model.state(), model.state(), model.control()
    newton.eval_fk(model, model.joint_q, model.joint_qd, s0)
    names = [j.name for j in e.actuated_joints]
    target_qd = control.joint_target_qd.numpy()
    target_qd[lay.dof_start + 6 + names.index("left_wheel")] = -WHEEL_SPEED
    target_qd[lay.dof_start + 6 + names.index("right_wheel")] = WHEEL_SPEED
    control.joint_target_qd.assign(target_qd)
    solver = newton.solvers.SolverMuJoCo(model, njmax=200, nconmax=64)
    steps = int(1.0 / SIM_DT)
    yaw, xy = [], []
    for _ in range(steps):
        solver.step(s0, s1, control, None, SIM_DT)
        s0, s1 = s1, s0
        q = s0.joint_q.numpy()[lay.coord_start : lay.coord_start + ROOT_COORDS]
        yaw.append(float(yaw_of(torch.as_tensor(q[3:7]))))
        xy.append(q[:2].copy())
    rate = np.diff(np.unwrap(yaw))[steps // 4 :].mean() / SIM_DT  # after the wheels have spun up
    commanded = 2 * 0.0508 * WHEEL_SPEED / (2 * 0.17035)
    assert 0.9 * commanded < rate < 1.02 * commanded
    assert np.linalg.norm(xy[-1] - xy[0]) < 0.03


def test_the_arms_are_the_limbs_below_the_hands_branch_point():
    assert get_embodiment("go2ar").arm_bodies == {f"arm_link{i}" for i in range(1, 7)}
    assert get_embodiment("stretch").arm_bodies == {"lift", "arm_1", "arm_2", "arm_3"}
    assert get_embodiment("humanoid").arm_bodies == {f"{s}_{b}" for s in "lr" for b in ("collar", "shoulder", "elbow", "wrist")}


@pytest.mark.parametrize("name", EMBODIMENT_NAMES)
def test_the_footprint_holds_the_bodys_vertices_outside_its_arms(name):
    """The footprint's outline covers every graph vertex not on an arm (their xy in the neutral pose),
    and leaves the arms out: a go2ar's outline stops short of its gripper."""
    e = get_embodiment(name)
    footprint = e.neutral.footprint
    root_xy = e.neutral.body_q[e.body_index(e.root_body), :2]
    low, high = footprint.min(0) - 1e-9, footprint.max(0) + 1e-9
    for v in e.vertices:
        xy = e.neutral.vertex_positions[v.name][:2] - root_xy
        if v.body not in e.arm_bodies:
            assert np.all(xy >= low) and np.all(xy <= high), (name, v.name, xy, low, high)
    if name == "go2ar":
        assert e.neutral.vertex_positions["gripper"][0] - root_xy[0] > high[0] + 0.1
