"""BVH files as real archives and tools write them, read into SMPL clips by ``scenes.bvh``.

The 31-joint CMU-style pair is written here from a built-in scene: the scene's SMPL joint
positions turned into a hierarchy of rest offsets and per-frame Euler rotations (``cmu31_bvh``),
with dummy zero-offset joints, a different rotation order on many joints and a T-pose first frame.
Expected values come from the scene's own joint positions or from the independent forward
kinematics of ``test_scene_loaders``.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import scenes
from buddy_warp.errors import BuddyError
from buddy_warp.quat import axis_angle_quat, matrix_to_quat, quat_conjugate, quat_mul, quat_rotate
from buddy_warp.skeleton import JOINT_INDEX, JOINT_NAMES, REST_OFFSETS, rest_positions
from scenes.bvh import BVHError, load_bvh_pair
from scenes.plausibility import LIMITS, plausibility, problems
from test_scene_loaders import CMU_JOINTS, random_motion, reference_positions, write_bvh

J = JOINT_INDEX
ROT_ORDERS = ("Zrotation Xrotation Yrotation", "Xrotation Yrotation Zrotation", "Yrotation Zrotation Xrotation",
              "Zrotation Yrotation Xrotation", "Yrotation Xrotation Zrotation", "Xrotation Zrotation Yrotation")

# The 31 joints of the CMU archive's BVH conversions: (name, parent, SMPL joint it stands at, or
# None for a dummy at its parent's point / an extra joint of the hand).
CMU31 = [("Hips", None, "pelvis")]
for _s, _l in (("Left", "l"), ("Right", "r")):
    CMU31 += [(f"{_s[0]}HipJoint", "Hips", None), (f"{_s}UpLeg", f"{_s[0]}HipJoint", f"{_l}_hip"),
              (f"{_s}Leg", f"{_s}UpLeg", f"{_l}_knee"), (f"{_s}Foot", f"{_s}Leg", f"{_l}_ankle"),
              (f"{_s}ToeBase", f"{_s}Foot", f"{_l}_foot")]
CMU31 += [("LowerBack", "Hips", None), ("Spine", "LowerBack", "spine1"), ("Spine1", "Spine", "spine3"),
          ("Neck", "Spine1", None), ("Neck1", "Neck", "neck"), ("Head", "Neck1", "head")]
for _s, _l in (("Left", "l"), ("Right", "r")):
    CMU31 += [(f"{_s}Shoulder", "Spine1", None), (f"{_s}Arm", f"{_s}Shoulder", f"{_l}_shoulder"),
              (f"{_s}ForeArm", f"{_s}Arm", f"{_l}_elbow"), (f"{_s}Hand", f"{_s}ForeArm", f"{_l}_wrist"),
              (f"{_s}FingerBase", f"{_s}Hand", None), (f"{_s}HandIndex1", f"{_s}FingerBase", f"{_l}_index"),
              (f"{_s[0]}Thumb", f"{_s}Hand", None)]
assert len(CMU31) == 31
INDEX_LENGTH = 0.08  # m, the hand's extra joint beyond the wrist


def _targets(pos: np.ndarray) -> dict[str, np.ndarray]:
    """Where each CMU joint stands: [T, 3] per SMPL name (plus the index finger on the forearm's line)."""
    out = {n: pos[:, i] for i, n in enumerate(JOINT_NAMES)}
    for side in "lr":
        forearm = pos[:, J[f"{side}_wrist"]] - pos[:, J[f"{side}_elbow"]]
        out[f"{side}_index"] = pos[:, J[f"{side}_wrist"]] + INDEX_LENGTH * forearm / np.linalg.norm(forearm, axis=-1, keepdims=True)
    return out


def _align(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Shortest rotation [T, 4] taking directions u [T, 3] to v [T, 3]."""
    cross = np.cross(u, v)
    angle = np.arctan2(np.linalg.norm(cross, axis=-1), np.einsum("ti,ti->t", u, v))
    axis = cross / np.maximum(np.linalg.norm(cross, axis=-1, keepdims=True), 1e-12)
    return axis_angle_quat(axis * angle[:, None])


def _kabsch(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Rotations [T, 4] best taking rest vectors a [k, 3] to vectors b [T, k, 3]."""
    h = np.einsum("ki,tkj->tij", a, b)
    u, _, vt = np.linalg.svd(h)
    d = np.sign(np.linalg.det(np.transpose(vt, (0, 2, 1)) @ np.transpose(u, (0, 2, 1))))
    fix = np.broadcast_to(np.eye(3), h.shape).copy()
    fix[:, 2, 2] = d
    r = np.transpose(vt, (0, 2, 1)) @ fix @ np.transpose(u, (0, 2, 1))
    return np.stack([matrix_to_quat(m) for m in r])


def _euler(q: np.ndarray, order: str) -> np.ndarray:
    """Angles [T, 3] in degrees with R(q) = R_a(t1) R_b(t2) R_c(t3) for the axes of ``order``."""
    m = np.stack([quat_rotate(q, np.broadcast_to(e, q.shape[:-1] + (3,))) for e in np.eye(3)], axis=-1)
    i, j, k = ("XYZ".index(ch[0]) for ch in order.split())
    s = 1.0 if (i, j, k) in ((0, 1, 2), (1, 2, 0), (2, 0, 1)) else -1.0
    t2 = np.arcsin(np.clip(s * m[:, i, k], -1, 1))
    t1 = np.arctan2(-s * m[:, j, k], m[:, k, k])
    t3 = np.arctan2(-s * m[:, i, j], m[:, i, i])
    return np.degrees(np.stack([t1, t2, t3], axis=-1))


def _to_file(v: np.ndarray, up: str) -> np.ndarray:
    """Z-up vectors into a file's axes (the inverse of the loader's Y-up turn)."""
    return v if up == "z" else np.stack([v[..., 0], v[..., 2], -v[..., 1]], axis=-1)


def cmu31_bvh(positions: np.ndarray, path: Path, fps: float = 30.0, unit: float = 0.01, up: str = "y",
              t_pose: bool = True, prefix: str = "") -> None:
    """Write one person's SMPL positions [T, 22, 3] (Z-up m) as a 31-joint CMU-style BVH file
    (``unit`` metres per file unit, ``up`` 'y' or 'z'; a T-pose first frame when ``t_pose``)."""
    target = {k: _to_file(v, up) / unit for k, v in _targets(positions).items()}
    rest = {n: _to_file(p, up) / unit for n, p in zip(JOINT_NAMES, rest_positions())}
    rest |= {f"{s}_index": rest[f"{s}_wrist"] + _to_file(np.array([0, 1 if s == "l" else -1, 0]), up) * INDEX_LENGTH / unit for s in "lr"}
    stands = {name: smpl for name, _, smpl in CMU31}
    parent_of = {name: parent for name, parent, _ in CMU31}
    site = {}
    for name, parent, smpl in CMU31:
        site[name] = smpl if smpl is not None else site[parent]
    children = {name: [c for c, p, _ in CMU31 if p == name] for name, _, _ in CMU31}

    def reach(name: str) -> list[str]:
        """The first joints below ``name`` that stand somewhere else (through dummies)."""
        out = []
        for c in children[name]:
            out += [c] if site[c] != site[name] else reach(c)
        return out

    offsets, world, local = {}, {}, {}
    n_frames = positions.shape[0]
    for name, parent, smpl in CMU31:
        if parent is None:
            offsets[name] = np.zeros(3)
        elif stands[name] is None:
            offsets[name] = np.zeros(3)
        else:
            length = np.linalg.norm(target[site[name]][0] - target[site[parent]][0])
            d = rest[site[name]] - rest[site[parent]]
            offsets[name] = d / np.linalg.norm(d) * length
    for name, parent, _ in CMU31:
        parent_world = np.tile([0.0, 0.0, 0.0, 1.0], (n_frames, 1)) if parent is None else world[parent]
        ends = reach(name) if parent is None or len(children[name]) > 1 else ([] if not children[name] else reach(name)[:1])
        here = target[site[name]]
        if not ends:
            world[name] = parent_world
        elif len(ends) == 1:
            current = quat_rotate(parent_world, np.broadcast_to(offsets[ends[0]], (n_frames, 3)))
            world[name] = quat_mul(_align(current, target[site[ends[0]]] - here), parent_world)
        else:
            world[name] = _kabsch(np.stack([offsets[e] for e in ends]), np.stack([target[site[e]] - here for e in ends], axis=1))
        local[name] = quat_mul(quat_conjugate(parent_world), world[name])
    joints, columns = [], []
    for k, (name, parent, _) in enumerate(CMU31):
        order = ROT_ORDERS[k % len(ROT_ORDERS)]
        angles = _euler(local[name], order)
        if parent is None:
            joints.append((name, None, offsets[name], "Xposition Yposition Zposition " + order))
            columns.append(np.concatenate([target["pelvis"], angles], axis=1))
        else:
            joints.append((name, parent, offsets[name], order))
            columns.append(angles)
    frames = np.concatenate(columns, axis=1)
    if t_pose:
        first = np.zeros((1, frames.shape[1]))
        first[0, :3] = frames[0, :3]
        frames = np.concatenate([first, frames])
    write_bvh(path, joints, frames, frame_time=1.0 / fps, prefix=prefix)


def handshake_pair(folder: Path, **kwargs) -> tuple[Path, Path, np.ndarray]:
    """The handshake scene (seed 0, its first 60 frames) as two 31-joint BVH files; also its positions."""
    pos = scenes.generate("handshake", 0).positions[:60].astype(np.float64)
    paths = (folder / "person1.bvh", folder / "person2.bvh")
    for k, path in enumerate(paths):
        cmu31_bvh(pos[:, k], path, **kwargs)
    return paths[0], paths[1], pos


def _from_file_axes(p: np.ndarray, up: str) -> np.ndarray:
    return p if up == "z" else np.stack([p[..., 0], -p[..., 2], p[..., 1]], axis=-1)


EXACT = [j for j, n in enumerate(JOINT_NAMES) if n not in ("spine2", "l_collar", "r_collar")]


def test_cmu31_pair_of_a_scene_loads_as_the_scene_and_passes_its_plausibility_checks(tmp_path):
    a, b, pos = handshake_pair(tmp_path)
    clip = load_bvh_pair(a, b)
    assert clip.num_frames == 60  # the T-pose first frame is dropped
    assert any("T-pose" in n for n in clip.meta["notes"]) and clip.meta["people"][0]["units"] == "cm"
    # the joints CMU has are where the scene has them; spine2 and the collars are CMU's halfway points
    np.testing.assert_allclose(clip.positions[:, :, EXACT], pos[:, :, EXACT], atol=1e-4)
    np.testing.assert_allclose(clip.positions[:, :, J["l_collar"]],
                               0.5 * (pos[:, :, J["spine3"]] + pos[:, :, J["l_shoulder"]]), atol=1e-4)
    figures = plausibility(clip)
    assert problems(figures) == [] and figures.bone_error < LIMITS["bone_error"]


@pytest.mark.parametrize("unit, up, reported", [(0.01, "y", "cm"), (1.0, "z", "m"), (0.0254, "y", "in"), (0.05644, "z", "arbitrary")])
def test_units_and_up_axis_are_detected_from_the_skeleton(tmp_path, unit, up, reported):
    pos = scenes.generate("handshake", 0).positions[:20].astype(np.float64)
    for k in range(2):
        cmu31_bvh(pos[:, k], tmp_path / f"{k}.bvh", unit=unit, up=up, t_pose=False)
    clip = load_bvh_pair(tmp_path / "0.bvh", tmp_path / "1.bvh")
    person = clip.meta["people"][0]
    assert person["units"].startswith(reported) and person["up"] == up
    # an arbitrary unit is scaled to a 1.7 m rest skeleton: the scene up to one factor per person
    for k in range(2):
        factor = 1.0 if reported != "arbitrary" else clip.meta["people"][k]["metres_per_unit"] / unit
        np.testing.assert_allclose(clip.positions[:, k][:, EXACT], pos[:, k][:, EXACT] * factor, atol=1e-4)
    if reported == "arbitrary":
        assert 1.4 <= plausibility(clip).heights[0] <= 2.1


def test_mixamo_prefix_lower_case_underscored_and_spaced_names_map_alike(tmp_path):
    a, b, pos = handshake_pair(tmp_path, prefix="mixamorig:")
    for path, style in ((a, str.lower), (b, lambda n: "".join(" " + c if c.isupper() else c for c in n).strip())):
        text = path.read_text()
        for name, _, _ in sorted(CMU31, key=lambda j: -len(j[0])):
            text = text.replace(f"mixamorig:{name}\n", f"mixamorig:{style(name)}\n")
        path.write_text(text)
    assert "JOINT mixamorig:Left Up Leg" in b.read_text() and "mixamorig:leftupleg" in a.read_text()
    clip = load_bvh_pair(a, b)
    np.testing.assert_allclose(clip.positions[:, :, EXACT], pos[:, :, EXACT], atol=1e-4)


def _single_axis_motion(fps: float, seconds: float) -> np.ndarray:
    """Rows of CMU_JOINTS at ``fps``: each joint turns about its first rotation axis at a constant
    rate, the root moves at a constant velocity (exact under slerp and linear interpolation)."""
    rng = np.random.default_rng(7)
    t = np.arange(int(round(seconds * fps)) + 1)[:, None] / fps
    rows, column = [], 0
    for k, (_, parent, _, channels) in enumerate(CMU_JOINTS):
        names = channels.split()
        first_rotation = next(i for i, c in enumerate(names) if c.endswith("rotation"))
        for i, c in enumerate(names):
            rate = rng.uniform(-60, 60) if (c.endswith("position") or i == first_rotation) else 0.0
            rows.append(rate * t[:, 0] + (95.0 if c == "Yposition" else 0.0))
            column += 1
    return np.stack(rows, axis=1)


def test_files_of_other_rates_and_lengths_are_resampled_to_30_fps_over_their_overlap(tmp_path):
    write_bvh(tmp_path / "a.bvh", CMU_JOINTS, _single_axis_motion(120.0, 2.0), frame_time=1 / 120)
    write_bvh(tmp_path / "b.bvh", CMU_JOINTS, _single_axis_motion(24.0, 1.5), frame_time=1 / 24)
    clip = load_bvh_pair(tmp_path / "a.bvh", tmp_path / "b.bvh")
    assert clip.fps == 30.0 and clip.num_frames == 46
    notes = " ".join(clip.meta["notes"])
    assert "resampled from 120 to 30" in notes and "resampled from 24 to 30" in notes and "first 1.50 s" in notes
    from test_scene_loaders import CMU_TO_SMPL

    want = reference_positions(CMU_JOINTS, _single_axis_motion(30.0, 1.5))
    for j, smpl in enumerate(JOINT_NAMES):
        expected = _from_file_axes(want[CMU_TO_SMPL[smpl]], "y") * 0.01
        np.testing.assert_allclose(clip.positions[:, 0, j], expected, atol=1e-5, err_msg=smpl)
        np.testing.assert_allclose(clip.positions[:, 1, j], expected, atol=1e-5, err_msg=smpl)


def test_position_channels_on_a_non_root_joint_move_it(tmp_path):
    joints = [(n, p, o, ("Xposition Zposition Yposition " + c) if n == "LeftForeArm" else c) for n, p, o, c in CMU_JOINTS]
    frames = random_motion(joints, 8, 9)
    for name in ("a", "b"):
        write_bvh(tmp_path / f"{name}.bvh", joints, frames)
    clip = load_bvh_pair(tmp_path / "a.bvh", tmp_path / "b.bvh", units="cm")
    ref = reference_positions(joints, frames)
    np.testing.assert_allclose(clip.positions[:, 0, J["l_elbow"]], _from_file_axes(ref["LeftForeArm"], "y") * 0.01, atol=1e-5)
    np.testing.assert_allclose(clip.positions[:, 0, J["l_wrist"]], _from_file_axes(ref["LeftHand"], "y") * 0.01, atol=1e-5)


def test_joint_map_file_overrides_the_name_table(tmp_path):
    from scenes.__main__ import main

    a, b, pos = handshake_pair(tmp_path)
    (tmp_path / "map.json").write_text(json.dumps({"neck": "Spine1", "l_wrist": "LeftHandIndex1"}))
    main(["export", "--demo", f"{a},{b}", "--joint-map", str(tmp_path / "map.json"), "--out", str(tmp_path / "c.npz")])
    clip = load_bvh_pair(a, b, joint_map=json.loads((tmp_path / "map.json").read_text()))
    np.testing.assert_allclose(clip.positions[:, :, J["neck"]], pos[:, :, J["spine3"]], atol=1e-4)
    hand = pos[:, :, J["l_wrist"]] - pos[:, :, J["l_elbow"]]
    np.testing.assert_allclose(clip.positions[:, :, J["l_wrist"]],
                               pos[:, :, J["l_wrist"]] + INDEX_LENGTH * hand / np.linalg.norm(hand, axis=-1, keepdims=True), atol=1e-4)


def _bad(tmp_path: Path, problem: str) -> Path:
    a, b, _ = handshake_pair(tmp_path)
    text = b.read_text()
    if problem == "truncated":
        b.write_text(text[: int(len(text) * 0.8)])
    elif problem == "channels":
        b.write_text(text.replace("CHANNELS 3 Xrotation Yrotation Zrotation", "CHANNELS 2 Xrotation Yrotation", 1))
    elif problem == "nan":
        lines = text.splitlines()
        lines[-3] = " ".join(["NaN"] + lines[-3].split()[1:])
        b.write_text("\n".join(lines) + "\n")
    elif problem == "no_legs":
        legless = [joint for joint in CMU_JOINTS if not any(w in joint[0] for w in ("Leg", "Foot", "Toe", "HipJoint"))]
        write_bvh(b, legless, random_motion(legless, 5, 0))
    return b


@pytest.mark.parametrize("problem, says", [("truncated", "frame"), ("channels", "channels"), ("nan", "NaN"),
                                           ("no_legs", "l_hip, r_hip, l_knee")])
def test_bad_files_give_one_line_naming_the_file(tmp_path, problem, says):
    bad = _bad(tmp_path, problem)
    with pytest.raises(BVHError) as info:
        load_bvh_pair(tmp_path / "person1.bvh", bad)
    message = str(info.value)
    assert isinstance(info.value, BuddyError) and "\n" not in message
    assert str(bad) in message and says in message, message


def test_bad_joint_map_file_is_one_line_naming_it(tmp_path):
    from scenes.bvh import load_joint_map

    (tmp_path / "map.json").write_text("[1, 2]")
    with pytest.raises(BVHError, match="map.json"):
        load_joint_map(tmp_path / "map.json")
