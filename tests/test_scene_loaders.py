"""Loaders of real two-person captures: InterHuman ``.npy`` pairs and BVH pairs.

The BVH files are written here from known joint rotations; the expected joint positions come from
an independent forward kinematics (4x4 homogeneous transforms built in this file).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from buddy_warp.errors import BuddyError
from buddy_warp.skeleton import JOINT_INDEX, JOINT_NAMES, axis_angle_to_matrix, rest_positions
from scenes.bvh import BVHError, load_bvh_pair, parse_bvh
from scenes.interhuman import InterHumanError, load_interhuman

J = JOINT_INDEX
FEET = [J["l_ankle"], J["r_ankle"], J["l_foot"], J["r_foot"]]

# ----------------------------------------------------------------------------- InterHuman


def _write_interhuman(root: Path, clip_id: str, person1: np.ndarray, person2: np.ndarray) -> None:
    for k, data in ((1, person1), (2, person2)):
        (root / f"person{k}").mkdir(parents=True, exist_ok=True)
        np.save(root / f"person{k}" / f"{clip_id}.npy", data)


def _random_rows(rng, frames: int) -> np.ndarray:
    return rng.normal(size=(frames, 492)).astype(np.float32)


def test_interhuman_positions_are_columns_0_to_66_joint_major(tmp_path):
    rng = np.random.default_rng(0)
    a, b = _random_rows(rng, 40), _random_rows(rng, 40)
    _write_interhuman(tmp_path, "1234", a, b)
    clip = load_interhuman(tmp_path, "1234")
    assert clip.positions.shape == (40, 2, 22, 3) and clip.fps == 30.0
    for person, data in ((0, a), (1, b)):
        for j in range(22):
            np.testing.assert_array_equal(clip.positions[:, person, j], data[:, 3 * j : 3 * j + 3])


def _posed_person(yaw: float, shift: np.ndarray, frames: int) -> np.ndarray:
    """A rest skeleton turned by ``yaw`` about +Z, lifted/shifted by ``shift``, walking along +X: [T, 492]."""
    c, s = np.cos(yaw), np.sin(yaw)
    turn = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
    pose = rest_positions() @ turn.T + shift
    walk = np.linspace(0, 0.5, frames)[:, None, None] * np.array([1.0, 0.0, 0.0])
    out = np.zeros((frames, 492), dtype=np.float32)
    out[:, :66] = (pose[None] + walk).reshape(frames, 66)
    return out


def test_interhuman_canonical_frame_puts_feet_on_floor_pelvis_at_origin_facing_plus_x(tmp_path):
    a = _posed_person(2.1, np.array([3.0, -1.5, 0.4]), 30)
    b = _posed_person(2.1 + np.pi, np.array([2.0, -1.0, 0.4]), 30)
    _write_interhuman(tmp_path, "7", a, b)
    raw = load_interhuman(tmp_path, "7").positions.astype(np.float64)
    clip = load_interhuman(tmp_path, "7", canonical=True)
    p = clip.positions.astype(np.float64)
    assert abs(p[:, :, FEET, 2].min()) < 1e-5
    np.testing.assert_allclose(p[0, 0, J["pelvis"], :2], 0.0, atol=1e-5)
    left = p[0, 0, J["l_hip"]] - p[0, 0, J["r_hip"]]
    assert left[1] > 0 and abs(left[0]) < 1e-5  # left is +Y, so the person faces +X
    # The move is rigid: every distance within and across the two people is kept.
    flat_raw, flat = raw.reshape(30, 44, 3), p.reshape(30, 44, 3)
    d_raw = np.linalg.norm(flat_raw[:, :, None] - flat_raw[:, None], axis=-1)
    np.testing.assert_allclose(np.linalg.norm(flat[:, :, None] - flat[:, None], axis=-1), d_raw, atol=1e-4)


@pytest.mark.parametrize(
    "problem, bad_file",
    [("columns", "person2"), ("nan", "person1"), ("inf", "person2"), ("missing", "person2"), ("length", "person2"), ("not_npy", "person1")],
)
def test_interhuman_bad_input_names_the_file(tmp_path, problem, bad_file):
    rng = np.random.default_rng(1)
    a, b = _random_rows(rng, 20), _random_rows(rng, 20)
    if problem == "columns":
        b = b[:, :300]
    elif problem == "nan":
        a[5, 10] = np.nan
    elif problem == "inf":
        b[3, 0] = np.inf
    elif problem == "length":
        b = b[:15]
    _write_interhuman(tmp_path, "42", a, b)
    if problem == "missing":
        (tmp_path / "person2" / "42.npy").unlink()
    if problem == "not_npy":
        (tmp_path / "person1" / "42.npy").write_text("hello")
    with pytest.raises(InterHumanError) as info:
        load_interhuman(tmp_path, "42")
    message = str(info.value)
    assert isinstance(info.value, BuddyError) and "\n" not in message
    assert str(tmp_path / bad_file / "42.npy") in message


def test_interhuman_missing_directory_is_named(tmp_path):
    with pytest.raises(InterHumanError, match="nowhere"):
        load_interhuman(tmp_path / "nowhere", "1")


# ----------------------------------------------------------------------------- BVH


# (name, parent, offset in cm Y-up, channel order). A CMU-style skeleton about 1.7 m tall.
CMU_JOINTS = [
    ("Hips", None, (0, 95, 0), "Xposition Zposition Yposition Zrotation Yrotation Xrotation"),
    ("LHipJoint", "Hips", (0, 0, 0), "Zrotation Xrotation Yrotation"),
    ("LeftUpLeg", "LHipJoint", (9, -9, 0), "Zrotation Xrotation Yrotation"),
    ("LeftLeg", "LeftUpLeg", (0, -39, 1), "Xrotation Yrotation Zrotation"),
    ("LeftFoot", "LeftLeg", (0, -40, -3), "Zrotation Xrotation Yrotation"),
    ("LeftToeBase", "LeftFoot", (1, -5, 13), "Yrotation Xrotation Zrotation"),
    ("RHipJoint", "Hips", (0, 0, 0), "Zrotation Xrotation Yrotation"),
    ("RightUpLeg", "RHipJoint", (-9, -9, 0), "Zrotation Xrotation Yrotation"),
    ("RightLeg", "RightUpLeg", (0, -39, 1), "Zrotation Yrotation Xrotation"),
    ("RightFoot", "RightLeg", (0, -40, -3), "Zrotation Xrotation Yrotation"),
    ("RightToeBase", "RightFoot", (-1, -5, 13), "Zrotation Xrotation Yrotation"),
    ("LowerBack", "Hips", (0, 11, -1), "Zrotation Xrotation Yrotation"),
    ("Spine", "LowerBack", (0, 14, 1), "Zrotation Xrotation Yrotation"),
    ("Spine1", "Spine", (0, 6, 0), "Yrotation Zrotation Xrotation"),
    ("Neck", "Spine1", (0, 21, -2), "Zrotation Xrotation Yrotation"),
    ("Neck1", "Neck", (0, 5, 0), "Zrotation Xrotation Yrotation"),
    ("Head", "Neck1", (0, 5, 3), "Zrotation Xrotation Yrotation"),
    ("LeftShoulder", "Spine1", (7, 11, -1), "Zrotation Xrotation Yrotation"),
    ("LeftArm", "LeftShoulder", (12, 3, 0), "Zrotation Xrotation Yrotation"),
    ("LeftForeArm", "LeftArm", (26, 0, 0), "Xrotation Zrotation Yrotation"),
    ("LeftHand", "LeftForeArm", (25, 0, 0), "Zrotation Xrotation Yrotation"),
    ("RightShoulder", "Spine1", (-7, 11, -1), "Zrotation Xrotation Yrotation"),
    ("RightArm", "RightShoulder", (-12, 3, 0), "Zrotation Xrotation Yrotation"),
    ("RightForeArm", "RightArm", (-26, 0, 0), "Zrotation Xrotation Yrotation"),
    ("RightHand", "RightForeArm", (-25, 0, 0), "Zrotation Xrotation Yrotation"),
]
CMU_TO_SMPL = {
    "pelvis": "Hips", "l_hip": "LeftUpLeg", "r_hip": "RightUpLeg", "spine1": "LowerBack", "l_knee": "LeftLeg",
    "r_knee": "RightLeg", "spine2": "Spine", "l_ankle": "LeftFoot", "r_ankle": "RightFoot", "spine3": "Spine1",
    "l_foot": "LeftToeBase", "r_foot": "RightToeBase", "neck": "Neck", "l_collar": "LeftShoulder",
    "r_collar": "RightShoulder", "head": "Head", "l_shoulder": "LeftArm", "r_shoulder": "RightArm",
    "l_elbow": "LeftForeArm", "r_elbow": "RightForeArm", "l_wrist": "LeftHand", "r_wrist": "RightHand",
}  # fmt: skip


def write_bvh(path: Path, joints, frames: np.ndarray, frame_time: float = 1 / 30, prefix: str = "") -> None:
    """A BVH text of ``joints`` (name, parent, offset, channels) with motion rows ``frames`` [T, C]."""
    children: dict[str | None, list[int]] = {}
    for k, (_, parent, _, _) in enumerate(joints):
        children.setdefault(parent, []).append(k)
    lines = ["HIERARCHY"]

    def emit(k: int, depth: int) -> None:
        name, parent, offset, channels = joints[k]
        pad = "  " * depth
        lines.append(f"{pad}{'ROOT' if parent is None else 'JOINT'} {prefix}{name}")
        lines.append(f"{pad}{{")
        lines.append(f"{pad}  OFFSET {offset[0]:.6f} {offset[1]:.6f} {offset[2]:.6f}")
        lines.append(f"{pad}  CHANNELS {len(channels.split())} {channels}")
        kids = children.get(name, [])
        for c in kids:
            emit(c, depth + 1)
        if not kids:
            lines.extend([f"{pad}  End Site", f"{pad}  {{", f"{pad}    OFFSET 0.0 1.0 0.0", f"{pad}  }}"])
        lines.append(f"{pad}}}")

    emit(0, 0)
    lines += ["MOTION", f"Frames: {len(frames)}", f"Frame Time: {frame_time:.8f}"]
    lines += [" ".join(f"{v:.6f}" for v in row) for row in frames]
    path.write_text("\n".join(lines) + "\n")


def random_motion(joints, frames: int, seed: int) -> np.ndarray:
    """Motion rows [T, channels]: smooth random angles (degrees) and a root path (file units)."""
    rng = np.random.default_rng(seed)
    width = sum(len(c.split()) for *_, c in joints)
    t = np.linspace(0, 1, frames)[:, None]
    rows = rng.uniform(-40, 40, width) * np.sin(2 * np.pi * (t * rng.uniform(0.5, 2, width) + rng.uniform(0, 1, width)))
    column = 0
    for _, _, offset, channels in joints:
        for ch in channels.split():
            if ch.endswith("position"):
                rows[:, column] = rng.uniform(-50, 50) * t[:, 0]
            column += 1
    return rows


def reference_positions(joints, frames: np.ndarray) -> dict[str, np.ndarray]:
    """Independent FK: 4x4 homogeneous transforms, axis rotations from Rodrigues' formula."""
    axes = {"X": np.array([1.0, 0, 0]), "Y": np.array([0, 1.0, 0]), "Z": np.array([0, 0, 1.0])}
    out: dict[str, np.ndarray] = {}
    for f, row in enumerate(frames):
        world: dict[str, np.ndarray] = {}
        column = 0
        for name, parent, offset, channels in joints:
            local = np.eye(4)
            local[:3, 3] = offset
            for ch in channels.split():
                value = row[column]
                column += 1
                if ch.endswith("position"):
                    local[:3, 3] += value * axes[ch[0]]
                else:
                    step = np.eye(4)
                    step[:3, :3] = axis_angle_to_matrix(np.radians(value) * axes[ch[0]])
                    local = local @ step
            world[name] = local if parent is None else world[parent] @ local
            out.setdefault(name, np.zeros((len(frames), 3)))[f] = world[name][:3, 3]
    return out


def test_bvh_cmu_names_in_cm_y_up_load_as_independent_fk_in_z_up_metres(tmp_path):
    frames_a, frames_b = random_motion(CMU_JOINTS, 12, 0), random_motion(CMU_JOINTS, 12, 1)
    write_bvh(tmp_path / "a.bvh", CMU_JOINTS, frames_a)
    write_bvh(tmp_path / "b.bvh", CMU_JOINTS, frames_b)
    clip = load_bvh_pair(tmp_path / "a.bvh", tmp_path / "b.bvh")
    assert clip.positions.shape == (12, 2, 22, 3) and abs(clip.fps - 30.0) < 1e-4
    for person, frames in ((0, frames_a), (1, frames_b)):
        ref = reference_positions(CMU_JOINTS, frames)
        for j, smpl in enumerate(JOINT_NAMES):
            y_up_cm = ref[CMU_TO_SMPL[smpl]]
            z_up_m = np.stack([y_up_cm[:, 0], -y_up_cm[:, 2], y_up_cm[:, 1]], axis=-1) * 0.01
            np.testing.assert_allclose(clip.positions[:, person, j], z_up_m, atol=1e-5, err_msg=smpl)
    assert clip.meta["people"][0]["units"] == "cm" and clip.meta["people"][0]["up"] == "y"


def _mixamo_joints():
    """The CMU test skeleton renamed Mixamo-style (Spine, Spine1, Spine2), Z-up, in metres."""
    rename = {"LowerBack": "Spine", "Spine": "Spine1", "Spine1": "Spine2", "LeftToeBase": "LeftToeBase"}
    out = []
    for name, parent, (x, y, z), channels in CMU_JOINTS:
        if name in ("LHipJoint", "RHipJoint", "Neck1"):
            continue
        parent = {"LHipJoint": "Hips", "RHipJoint": "Hips", "Neck1": "Neck"}.get(parent, parent)
        out.append((rename.get(name, name), rename.get(parent, parent), (x / 100, -z / 100, y / 100), channels))
    return out


def test_bvh_mixamo_prefix_in_metres_z_up_is_detected(tmp_path):
    joints = _mixamo_joints()
    frames = random_motion(joints, 8, 2)
    for name in ("a", "b"):
        write_bvh(tmp_path / f"{name}.bvh", joints, frames, prefix="mixamorig:")
    clip = load_bvh_pair(tmp_path / "a.bvh", tmp_path / "b.bvh")
    ref = reference_positions(joints, frames)
    mapping = {"spine1": "Spine", "spine2": "Spine1", "spine3": "Spine2", "head": "Head", "l_foot": "LeftToeBase", "r_wrist": "RightHand"}
    for smpl, bvh_name in mapping.items():
        np.testing.assert_allclose(clip.positions[:, 0, J[smpl]], ref[bvh_name], atol=1e-5, err_msg=smpl)
    assert clip.meta["people"][0]["units"] == "m" and clip.meta["people"][0]["up"] == "z"


def test_bvh_units_and_up_axis_can_be_forced_and_joint_map_overrides(tmp_path):
    frames = random_motion(CMU_JOINTS, 6, 3)
    for name in ("a", "b"):
        write_bvh(tmp_path / f"{name}.bvh", CMU_JOINTS, frames)
    clip = load_bvh_pair(tmp_path / "a.bvh", tmp_path / "b.bvh", units="mm", up="y", joint_map={"head": "Neck1"})
    ref = reference_positions(CMU_JOINTS, frames)["Neck1"]
    np.testing.assert_allclose(clip.positions[:, 0, J["head"]], np.stack([ref[:, 0], -ref[:, 2], ref[:, 1]], -1) * 0.001, atol=1e-6)


def test_bvh_canonical_frame_faces_plus_x_with_feet_on_the_floor(tmp_path):
    frames = random_motion(CMU_JOINTS, 10, 4)
    for name in ("a", "b"):
        write_bvh(tmp_path / f"{name}.bvh", CMU_JOINTS, frames)
    p = load_bvh_pair(tmp_path / "a.bvh", tmp_path / "b.bvh", canonical=True).positions
    # the floor: the lowest foot of each frame is at or above it in all but a tenth of the frames
    assert abs(np.quantile(p[:, :, FEET, 2].min(axis=(1, 2)), 0.1)) < 1e-5
    np.testing.assert_allclose(p[0, 0, 0, :2], 0.0, atol=1e-5)
    across = p[0, 0, J["l_hip"]] - p[0, 0, J["r_hip"]] + p[0, 0, J["l_shoulder"]] - p[0, 0, J["r_shoulder"]]
    assert abs(across[0]) < 1e-4 and across[1] > 0


def _broken(tmp_path: Path, problem: str) -> tuple[Path, Path, Path]:
    """Two BVH files, the second broken by ``problem`` ('intact': neither); returns (a, b, the broken one)."""
    frames = random_motion(CMU_JOINTS, 5, 5)
    a, b = tmp_path / "a.bvh", tmp_path / "b.bvh"
    write_bvh(a, CMU_JOINTS, frames)
    write_bvh(b, CMU_JOINTS, frames)
    text = b.read_text()
    if problem == "missing":
        b.unlink()
    elif problem == "bad_channel":
        b.write_text(text.replace("Xrotation Yrotation Zrotation", "Xrotation Wrotation Zrotation", 1))
    elif problem == "short_row":
        lines = text.splitlines()
        lines[-1] = " ".join(lines[-1].split()[:-2])
        b.write_text("\n".join(lines))
    elif problem == "frame_count":
        b.write_text(text.replace("Frames: 5", "Frames: 6"))
    elif problem == "no_motion":
        b.write_text(text.split("MOTION")[0])
    elif problem == "unknown_joints":
        b.write_text(text.replace("LeftHand", "Paw"))
    elif problem == "nan":
        b.write_text(text.replace(text.splitlines()[-1], " ".join(["nan"] * len(text.splitlines()[-1].split()))))
    return a, b, b


@pytest.mark.parametrize("problem", ["missing", "bad_channel", "short_row", "frame_count", "no_motion", "unknown_joints", "nan"])
def test_bvh_bad_input_names_the_file(tmp_path, problem):
    a, b, bad = _broken(tmp_path, problem)
    with pytest.raises(BVHError) as info:
        load_bvh_pair(a, b)
    assert isinstance(info.value, BuddyError) and "\n" not in str(info.value)
    assert str(bad) in str(info.value)


def test_bvh_unknown_units_are_refused(tmp_path):
    a, b, _ = _broken(tmp_path, "intact")
    with pytest.raises(BVHError, match="furlong"):
        load_bvh_pair(a, b, units="furlong")


def test_bvh_parser_reads_hierarchy_and_channels(tmp_path):
    frames = random_motion(CMU_JOINTS, 3, 6)
    write_bvh(tmp_path / "a.bvh", CMU_JOINTS, frames)
    motion = parse_bvh(tmp_path / "a.bvh")
    assert motion.names == [j[0] for j in CMU_JOINTS]
    assert motion.parents[motion.names.index("LeftForeArm")] == motion.names.index("LeftArm")
    assert motion.channels[0] == CMU_JOINTS[0][3].split()
    np.testing.assert_allclose(motion.frames, frames, atol=1e-6)
