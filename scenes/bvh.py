"""BVH motion capture: a parser, forward kinematics, and a loader of two-person captures.

Two BVH files (one per person, e.g. a two-subject capture exported per subject) are read
(HIERARCHY + MOTION, rotation channels in any order per joint, position channels on any joint),
posed by forward kinematics, converted to Z-up metres, resampled to the project's frame rate and
mapped onto the 22 SMPL joints by joint names.

Joint names are compared normalised: without a namespace prefix (``mixamorig:Hips``), lower case,
without spaces, underscores, hyphens or dots (``Left Up Leg`` = ``left_up_leg`` = ``LeftUpLeg``).
``JOINT_NAME_TABLE`` lists the names each SMPL joint is looked up by: CMU-style (``Hips``,
``LeftUpLeg``, ``LeftLeg``, ``LeftFoot``, ``LeftToeBase``, ``LowerBack``, ``Spine1``, ``Neck1``,
``LeftShoulder`` as the collar, ``LeftArm``, ``LeftForeArm``, ``LeftHand``), Mixamo-style and
SMPL-style (``L_Hip``, ``L_Shoulder`` as the upper arm, ``L_Foot`` as the toes). A joint map (SMPL
name -> file joint name, e.g. a JSON file given by ``--joint-map``) overrides the table.

A dummy joint (zero OFFSET, no position channels, e.g. CMU's ``LHipJoint`` or ``LowerBack``) sits
where its parent is. A dummy found for an SMPL joint stands for its only child when no other SMPL
joint takes that child (CMU's ``Neck`` for ``Neck1``); an SMPL joint left at its SMPL parent's point
(CMU's dummy ``LeftShoulder`` as the collar) is put halfway to its SMPL child. The spine joints come
from the distinct points on the chain between the pelvis and the neck.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from buddy_warp.clip import InteractionClip
from buddy_warp.errors import BuddyError
from buddy_warp.quat import axis_angle_quat, quat_conjugate, quat_mul, quat_rotate, rotation_vector
from buddy_warp.skeleton import JOINT_NAMES, PARENTS
from scenes.interhuman import canonical_frame
from scenes.motion import FPS

#: Metres per file unit, by unit name.
UNITS: dict[str, float] = {"m": 1.0, "cm": 0.01, "mm": 0.001, "in": 0.0254}
#: Height of a typical adult, used to guess a file's unit.
TYPICAL_HEIGHT_M = 1.7
#: Rest heights (lowest to highest joint) a named unit may give before the scale is taken as arbitrary.
PLAUSIBLE_HEIGHT_M = (1.0, 2.5)


def _normalise(name: str) -> str:
    bare = name.replace("|", ":").rsplit(":", 1)[-1].lower()
    for ch in " _-.":
        bare = bare.replace(ch, "")
    return bare.removeprefix("mixamorig")


def _sided(*stems: str) -> dict[str, tuple[str, ...]]:
    return {side: tuple(f"{p}{s}" for s in stems for p in prefixes) for side, prefixes in (("l", ("left", "l")), ("r", ("right", "r")))}


#: SMPL joint -> normalised file joint names it is looked up by, in order of preference.
JOINT_NAME_TABLE: dict[str, tuple[str, ...]] = {
    "pelvis": ("hips", "hip", "pelvis", "root"),
    "neck": ("neck", "neck1"),
    "head": ("head",),
}
for _stem, _smpl_stems in {
    "hip": ("upleg", "thigh", "upperleg", "hip"),
    "knee": ("leg", "knee", "shin", "lowerleg", "calf"),
    "ankle": ("foot", "ankle"),
    "foot": ("toebase", "toe", "toes", "ball"),
    "collar": ("collar", "clavicle"),
    "shoulder": ("arm", "uparm", "upperarm"),
    "elbow": ("forearm", "elbow", "lowerarm"),
    "wrist": ("hand", "wrist"),
}.items():
    for _side, _names in _sided(*_smpl_stems).items():
        JOINT_NAME_TABLE[f"{_side}_{_stem}"] = _names
for _side, _s in (("l", "left"), ("r", "right")):
    # CMU and Mixamo call the collar "Shoulder"; SMPL exports call the upper arm "L_Shoulder" and the toes "L_Foot".
    JOINT_NAME_TABLE[f"{_side}_collar"] = (f"{_s}shoulder",) + JOINT_NAME_TABLE[f"{_side}_collar"]
    JOINT_NAME_TABLE[f"{_side}_shoulder"] += (f"{_side}shoulder",)
    JOINT_NAME_TABLE[f"{_side}_ankle"] = tuple(n for n in JOINT_NAME_TABLE[f"{_side}_ankle"] if n != f"{_side}foot")
    JOINT_NAME_TABLE[f"{_side}_foot"] += (f"{_side}foot",)
_SPINE = ("spine1", "spine2", "spine3")
#: How many times more a T-pose first frame differs from frame 1 than frame 1 from frame 2.
REST_JUMP_RATIO = 5.0


class BVHError(BuddyError):
    """A BVH file that cannot be parsed or mapped onto the skeleton."""


@dataclass
class BVHMotion:
    """A parsed BVH file. Joint j has ``parents[j]`` (-1: root), ``offsets[j]`` [3] and its
    ``channels[j]`` (names in file order); ``frames`` [T, channels] holds the motion values."""

    path: str
    names: list[str] = field(default_factory=list)
    parents: list[int] = field(default_factory=list)
    offsets: list[np.ndarray] = field(default_factory=list)
    channels: list[list[str]] = field(default_factory=list)
    frame_time: float = 0.0
    frames: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))


_CHANNELS = ("Xposition", "Yposition", "Zposition", "Xrotation", "Yrotation", "Zrotation")


class _Tokens:
    def __init__(self, text: str, path: str) -> None:
        self.path = path
        self.items = [(tok, n + 1) for n, line in enumerate(text.splitlines()) for tok in line.split()]
        self.i = 0

    def peek(self) -> str | None:
        return self.items[self.i][0] if self.i < len(self.items) else None

    def line(self) -> int:
        return self.items[min(self.i, len(self.items) - 1)][1] if self.items else 0

    def next(self, what: str) -> str:
        if self.i >= len(self.items):
            raise BVHError(f"{self.path}: unexpected end of file, expected {what}")
        tok = self.items[self.i][0]
        self.i += 1
        return tok

    def expect(self, word: str) -> None:
        line = self.line()
        tok = self.next(repr(word))
        if tok != word:
            raise BVHError(f"{self.path}:{line}: expected {word!r}, got {tok!r}")

    def number(self, what: str) -> float:
        line = self.line()
        tok = self.next(what)
        try:
            return float(tok)
        except ValueError:
            raise BVHError(f"{self.path}:{line}: expected a number for {what}, got {tok!r}") from None


def _parse_joint(tokens: _Tokens, motion: BVHMotion, parent: int) -> None:
    line = tokens.line()
    name = tokens.next("a joint name")
    while tokens.peek() not in (None, "{") and tokens.line() == line:
        name += " " + tokens.next("a joint name")  # a name with spaces
    index = len(motion.names)
    motion.names.append(name)
    motion.parents.append(parent)
    tokens.expect("{")
    tokens.expect("OFFSET")
    motion.offsets.append(np.array([tokens.number(f"the OFFSET of {name}") for _ in range(3)]))
    channels: list[str] = []
    if tokens.peek() == "CHANNELS":
        tokens.next("CHANNELS")
        line = tokens.line()
        count = tokens.number(f"the channel count of {name}")
        if count != int(count) or not 0 <= count <= 6:
            raise BVHError(f"{tokens.path}:{line}: joint {name} has an invalid channel count {count:g}")
        for _ in range(int(count)):
            line = tokens.line()
            ch = tokens.next(f"a channel of {name}")
            if ch not in _CHANNELS:
                raise BVHError(f"{tokens.path}:{line}: unknown channel {ch!r} of joint {name}")
            channels.append(ch)
    motion.channels.append(channels)
    while True:
        line = tokens.line()
        tok = tokens.next(f"'}}' closing joint {name}")
        if tok == "}":
            return
        if tok == "JOINT":
            _parse_joint(tokens, motion, index)
        elif tok == "End":
            tokens.expect("Site")
            tokens.expect("{")
            tokens.expect("OFFSET")
            for _ in range(3):
                tokens.number("an End Site OFFSET")
            tokens.expect("}")
        else:
            raise BVHError(f"{tokens.path}:{line}: expected JOINT, End Site or '}}' in joint {name}, got {tok!r}")


def parse_bvh(path: str | os.PathLike) -> BVHMotion:
    """Parse a BVH file. Raises ``BVHError`` naming the file (and line) on a malformed one."""
    path = Path(path)
    if not path.is_file():
        raise BVHError(f"{path}: no such file")
    try:
        text = path.read_text(encoding="utf-8", errors="replace")
    except OSError as exc:
        raise BVHError(f"{path}: cannot read ({exc})") from None
    head, sep, body = text.partition("MOTION")
    if not sep:
        raise BVHError(f"{path}: no MOTION section (not a BVH file?)")
    tokens = _Tokens(head, str(path))
    motion = BVHMotion(path=str(path))
    tokens.expect("HIERARCHY")
    tokens.expect("ROOT")
    _parse_joint(tokens, motion, -1)
    if tokens.peek() == "ROOT":
        raise BVHError(f"{path}:{tokens.line()}: more than one ROOT; one skeleton per file is supported")
    if tokens.peek() is not None:
        raise BVHError(f"{path}:{tokens.line()}: unexpected {tokens.peek()!r} after the hierarchy")
    lines = body.splitlines()
    header_line = head.count("\n") + 1
    rows = [ln for ln in lines if ln.strip()]
    if len(rows) < 2 or not rows[0].strip().startswith("Frames:") or not rows[1].strip().startswith("Frame Time:"):
        raise BVHError(f"{path}:{header_line}: MOTION must be followed by 'Frames: N' and 'Frame Time: dt'")
    try:
        count = int(rows[0].split(":", 1)[1])
        motion.frame_time = float(rows[1].split(":", 1)[1])
    except ValueError:
        raise BVHError(f"{path}:{header_line}: cannot read the frame count or frame time") from None
    if not np.isfinite(motion.frame_time) or motion.frame_time <= 0:
        raise BVHError(f"{path}: frame time must be positive, got {motion.frame_time}")
    width = sum(len(c) for c in motion.channels)
    values = []
    for k, row in enumerate(rows[2:]):
        try:
            numbers = [float(x) for x in row.split()]
        except ValueError:
            raise BVHError(f"{path}: frame {k} holds a value that is not a number") from None
        if len(numbers) != width:
            raise BVHError(f"{path}: frame {k} has {len(numbers)} values, the hierarchy declares {width} channels")
        values.append(numbers)
    if len(values) != count:
        raise BVHError(f"{path}: header says {count} frames, found {len(values)}")
    frames = np.array(values, dtype=np.float64).reshape(len(values), width)
    if not np.all(np.isfinite(frames)):
        raise BVHError(f"{path}: frame {int(np.argwhere(~np.isfinite(frames))[0, 0])} holds NaN or inf")
    motion.frames = frames
    return motion


_AXES = {"X": np.array([1.0, 0.0, 0.0]), "Y": np.array([0.0, 1.0, 0.0]), "Z": np.array([0.0, 0.0, 1.0])}


def local_transforms(motion: BVHMotion) -> tuple[np.ndarray, np.ndarray]:
    """Each joint's transform relative to its parent: translations [T, joints, 3] (OFFSET plus any
    position channels) and rotations as quaternions (x, y, z, w) [T, joints, 4], the rotation
    channels composed in file order (``Zrotation Xrotation Yrotation`` -> Rz Rx Ry)."""
    n_frames, n = motion.frames.shape[0], len(motion.names)
    trans = np.broadcast_to(np.stack(motion.offsets)[None], (n_frames, n, 3)).copy()
    rot = np.zeros((n_frames, n, 4))
    rot[..., 3] = 1.0
    column = 0
    for j in range(n):
        for ch in motion.channels[j]:
            value = motion.frames[:, column]
            column += 1
            if ch.endswith("position"):
                trans[:, j, "XYZ".index(ch[0])] += value
            else:
                rot[:, j] = quat_mul(rot[:, j], axis_angle_quat(np.radians(value)[:, None] * _AXES[ch[0]]))
    return trans, rot


def forward_kinematics(parents: list[int], trans: np.ndarray, rot: np.ndarray) -> np.ndarray:
    """World positions [T, joints, 3] from local translations [T, joints, 3] and rotations [T, joints, 4]."""
    pos = np.zeros(trans.shape)
    world = np.zeros(rot.shape)
    for j, p in enumerate(parents):
        if p < 0:
            pos[:, j], world[:, j] = trans[:, j], rot[:, j]
        else:
            pos[:, j] = pos[:, p] + quat_rotate(world[:, p], trans[:, j])
            world[:, j] = quat_mul(world[:, p], rot[:, j])
    return pos


def bvh_positions(motion: BVHMotion) -> np.ndarray:
    """World positions [T, joints, 3] in file units and axes."""
    return forward_kinematics(motion.parents, *local_transforms(motion))


def resample(trans: np.ndarray, rot: np.ndarray, fps_in: float, fps_out: float) -> tuple[np.ndarray, np.ndarray]:
    """Local transforms [T, joints, 3] and [T, joints, 4] at ``fps_in`` resampled to ``fps_out``
    over the same span: translations interpolated linearly, rotations by slerp, so bones keep
    their lengths. Returns [T', joints, 3], [T', joints, 4]."""
    t_out = np.arange(int(np.floor((trans.shape[0] - 1) * fps_out / fps_in + 1e-9)) + 1) * (fps_in / fps_out)
    i0 = np.minimum(np.floor(t_out).astype(int), trans.shape[0] - 2)
    w = (t_out - i0)[:, None, None]
    q0, q1 = rot[i0], rot[i0 + 1]
    step = rotation_vector(quat_mul(quat_conjugate(q0), q1))
    return trans[i0] * (1 - w) + trans[i0 + 1] * w, quat_mul(q0, axis_angle_quat(step * w))


def _is_dummy(motion: BVHMotion, j: int, size: float) -> bool:
    channels = motion.channels[j]
    return motion.parents[j] >= 0 and not any(c.endswith("position") for c in channels) and np.linalg.norm(motion.offsets[j]) <= 1e-6 * size


def load_joint_map(path: str | os.PathLike) -> dict[str, str]:
    """A joint map file: a JSON object of SMPL joint name -> file joint name."""
    path = Path(path)
    if not path.is_file():
        raise BVHError(f"{path}: no such joint map file")
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise BVHError(f"{path}: not a JSON joint map ({str(exc).splitlines()[0]})") from None
    if not isinstance(data, dict) or not all(isinstance(k, str) and isinstance(v, str) for k, v in data.items()):
        raise BVHError(f'{path}: a joint map is a JSON object of SMPL joint -> file joint name, e.g. {{"l_wrist": "LeftHand"}}')
    return data


def joint_mapping(motion: BVHMotion, joint_map: dict[str, str] | None = None) -> list[list[int]]:
    """For each SMPL joint, the BVH joint indices whose mean position it takes: [22][1 or 2].

    ``joint_map`` (SMPL name -> BVH name) overrides ``JOINT_NAME_TABLE`` (see the module docstring
    for dummy joints and the spine).
    """
    joint_map = dict(joint_map or {})
    unknown = sorted(set(joint_map) - set(JOINT_NAMES))
    if unknown:
        raise BVHError(f"{motion.path}: joint map names unknown skeleton joints {', '.join(unknown)}; known: {', '.join(JOINT_NAMES)}")
    by_name: dict[str, int] = {}
    for i, n in enumerate(motion.names):
        by_name.setdefault(_normalise(n), i)
    found: dict[str, int] = {}
    for smpl, bvh_name in joint_map.items():
        if _normalise(bvh_name) not in by_name:
            raise BVHError(f"{motion.path}: joint map names {bvh_name!r} for {smpl}, but the file has no such joint")
        found[smpl] = by_name[_normalise(bvh_name)]
    for smpl, candidates in JOINT_NAME_TABLE.items():
        if smpl not in found:
            hit = next((by_name[c] for c in candidates if c in by_name), None)
            if hit is not None:
                found[smpl] = hit
    missing = [n for n in JOINT_NAMES if n not in found and n not in _SPINE]
    if missing:
        raise BVHError(f"{motion.path}: cannot place the SMPL joints {', '.join(missing)} (pass a joint map); "
                       f"the file has {', '.join(motion.names)}")
    size = max(float(np.linalg.norm(o)) for o in motion.offsets) or 1.0
    children: dict[int, list[int]] = {}
    for j, p in enumerate(motion.parents):
        children.setdefault(p, []).append(j)
    taken = set(found.values())
    for smpl in list(found):
        if smpl in joint_map:
            continue
        j = found[smpl]
        while _is_dummy(motion, j, size) and len(children.get(j, [])) == 1 and children[j][0] not in taken:
            j = children[j][0]
        found[smpl] = j

    def site(j: int) -> int:
        while _is_dummy(motion, j, size):
            j = motion.parents[j]
        return j

    pelvis, neck = site(found["pelvis"]), site(found["neck"])
    chain: list[int] = []
    j = motion.parents[found["neck"]]
    while j >= 0 and site(j) != pelvis:
        if site(j) != neck and site(j) not in chain:
            chain.append(site(j))
        j = motion.parents[j]
    if j < 0:
        raise BVHError(f"{motion.path}: the neck joint {motion.names[found['neck']]} is not below the pelvis joint "
                       f"{motion.names[found['pelvis']]} in the hierarchy")
    chain.reverse()
    if not chain:
        auto = [[pelvis, neck], [pelvis, neck], [pelvis, neck]]
    elif len(chain) == 1:
        auto = [[pelvis, chain[0]], chain, [chain[0], neck]]
    elif len(chain) == 2:
        auto = [[chain[0]], chain, [chain[1]]]
    else:
        auto = [[chain[0]], [chain[len(chain) // 2]], [chain[-1]]]
    mapping = {name: [found[name]] for name in found} | {name: auto[k] for k, name in enumerate(_SPINE) if name not in found}
    smpl_children = {p: [c for c, q in enumerate(PARENTS) if q == p] for p in range(len(JOINT_NAMES))}
    for c, name in enumerate(JOINT_NAMES):
        p = PARENTS[c]
        kids = smpl_children[c]
        if p >= 0 and name not in joint_map and len(kids) == 1 and len(mapping[name]) == 1:
            own = site(mapping[name][0])
            if len(mapping[JOINT_NAMES[p]]) == 1 and own == site(mapping[JOINT_NAMES[p]][0]):
                mapping[name] = mapping[JOINT_NAMES[p]] + mapping[JOINT_NAMES[kids[0]]]
    return [mapping[n] for n in JOINT_NAMES]


def detect_up_axis(rest: np.ndarray, mapping: list[list[int]]) -> str:
    """'y' or 'z': the axis along which the head sits farthest from the feet. rest: [joints, 3]."""
    smpl = np.stack([rest[idx].mean(axis=0) for idx in mapping])
    j = {n: i for i, n in enumerate(JOINT_NAMES)}
    feet = 0.5 * (smpl[j["l_ankle"]] + smpl[j["r_ankle"]])
    span = np.abs(smpl[j["head"]] - feet)
    return "y" if span[1] > span[2] else "z"


def _to_z_up(points: np.ndarray, up: str) -> np.ndarray:
    if up == "z":
        return points
    # +90 degrees about X: file +Y becomes +Z, file +Z becomes -Y (right-handed both ways).
    return np.stack([points[..., 0], -points[..., 2], points[..., 1]], axis=-1)


def _scale(path: str | os.PathLike, height: float, units: str | float) -> tuple[str, float]:
    """(unit name as reported, metres per file unit) for a rest skeleton ``height`` file units tall."""
    if isinstance(units, str) and units == "auto":
        if not height > 0:
            raise BVHError(f"{path}: the rest skeleton has no height; pass the units explicitly")
        name = min(UNITS, key=lambda u: abs(np.log(height * UNITS[u] / TYPICAL_HEIGHT_M)))
        if PLAUSIBLE_HEIGHT_M[0] <= height * UNITS[name] <= PLAUSIBLE_HEIGHT_M[1]:
            return name, UNITS[name]
        scale = TYPICAL_HEIGHT_M / height
        return f"arbitrary ({scale:.4g} m per unit: a {TYPICAL_HEIGHT_M:g} m rest skeleton)", scale
    if isinstance(units, str):
        if units not in UNITS:
            raise BVHError(f"{path}: unknown units {units!r}; known: auto, {', '.join(UNITS)} or a number of metres per unit")
        return units, UNITS[units]
    scale = float(units)
    if not np.isfinite(scale) or scale <= 0:
        raise BVHError(f"{path}: metres per unit must be positive, got {units!r}")
    return f"{scale:g} m per unit", scale


def _starts_with_rest_pose(motion: BVHMotion) -> bool:
    """Whether frame 0 is the skeleton's rest pose (every non-root rotation zero) and the motion
    jumps from it (frame 0 to 1 changes far more than frame 1 to 2): the calibration T-pose many
    tools write first, not a motion that happens to start at rest."""
    columns, column = [], 0
    for j, channels in enumerate(motion.channels):
        for ch in channels:
            if motion.parents[j] >= 0 and ch.endswith("rotation"):
                columns.append(column)
            column += 1
    if not columns or motion.frames.shape[0] < 3:
        return False
    if np.abs(motion.frames[0, columns]).max() >= 1e-6:
        return False
    # compared in joint positions: an Euler angle that wraps round makes a large step of a channel
    pos = bvh_positions(replace(motion, frames=motion.frames[:3]))
    jump, next_step = np.linalg.norm(np.diff(pos, axis=0), axis=-1).max(axis=1)
    return bool(jump > REST_JUMP_RATIO * next_step + 1e-9)


def load_bvh_person(
    path: str | os.PathLike, joint_map: dict[str, str] | None = None, units: str | float = "auto", up: str = "auto",
    fps: float = FPS,
) -> tuple[np.ndarray, dict]:
    """One BVH file as SMPL joint positions [T, 22, 3] (Z-up metres, resampled to ``fps``) and
    what was chosen (units, up axis, the file's fps, the joints used, notes).

    units: 'auto' (the unit of ``UNITS`` giving the rest skeleton a height nearest 1.7 m, or an
    arbitrary scale making it 1.7 m tall when none is within ``PLAUSIBLE_HEIGHT_M``), a unit name of
    ``UNITS``, or metres per file unit. up: 'auto', 'y' or 'z'. A T-pose first frame is dropped.
    """
    motion = parse_bvh(path)
    notes = []
    if _starts_with_rest_pose(motion):
        motion = replace(motion, frames=motion.frames[1:])
        notes.append(f"{path}: dropped the first frame, a rest pose (T-pose) before the motion")
    if motion.frames.shape[0] < 2:
        raise BVHError(f"{path}: a clip needs at least 2 frames, got {motion.frames.shape[0]}")
    mapping = joint_mapping(motion, joint_map)
    rest = bvh_positions(replace(motion, frames=np.zeros((1, motion.frames.shape[1]))))[0]
    if up not in ("auto", "y", "z"):
        raise BVHError(f"{path}: up axis must be 'auto', 'y' or 'z', got {up!r}")
    up_axis = detect_up_axis(rest, mapping) if up == "auto" else up
    rest_z = _to_z_up(rest, up_axis)
    unit_name, scale = _scale(path, float(rest_z[:, 2].max() - rest_z[:, 2].min()), units)
    file_fps = 1.0 / motion.frame_time
    trans, rot = local_transforms(motion)
    if not np.isclose(file_fps, fps, rtol=1e-6):
        trans, rot = resample(trans, rot, file_fps, fps)
        if trans.shape[0] < 2:
            raise BVHError(f"{path}: shorter than one frame at {fps:g} fps")
    world = _to_z_up(forward_kinematics(motion.parents, trans, rot), up_axis) * scale
    positions = np.stack([world[:, idx].mean(axis=1) for idx in mapping], axis=1)
    info = {"file": str(path), "units": unit_name, "metres_per_unit": scale, "up": up_axis, "fps": file_fps,
            "frames": int(motion.frames.shape[0]), "joints": [[motion.names[i] for i in idx] for idx in mapping], "notes": notes}
    return positions, info


def load_bvh_pair(
    path_a: str | os.PathLike,
    path_b: str | os.PathLike,
    joint_map: dict[str, str] | None = None,
    units: str | float = "auto",
    up: str = "auto",
    canonical: bool = False,
    scene: str = "bvh",
    fps: float = FPS,
) -> InteractionClip:
    """Two BVH files (person 1, person 2) as one clip [T, 2, 22, 3], Z-up metres at ``fps``.

    Files of different lengths or frame rates give the span both cover (said in
    ``meta["notes"]``). ``canonical`` moves the pair as ``scenes.interhuman.canonical_frame``
    does. Raises ``BVHError`` naming the file.
    """
    a, info_a = load_bvh_person(path_a, joint_map, units, up, fps)
    b, info_b = load_bvh_person(path_b, joint_map, units, up, fps)
    notes = info_a["notes"] + info_b["notes"]
    if a.shape[0] != b.shape[0]:
        shorter = path_a if a.shape[0] < b.shape[0] else path_b
        frames = min(a.shape[0], b.shape[0])
        notes.append(f"{path_a} covers {(a.shape[0] - 1) / fps:.2f} s and {path_b} {(b.shape[0] - 1) / fps:.2f} s: "
                     f"using the first {(frames - 1) / fps:.2f} s, the length of {shorter}")
        a, b = a[:frames], b[:frames]
    for info in (info_a, info_b):
        if not np.isclose(info["fps"], fps, rtol=1e-6):
            notes.append(f"{info['file']}: resampled from {info['fps']:g} to {fps:g} fps")
        notes.append(f"{info['file']}: units {info['units']}, {info['up'].upper()} up")
    positions = np.stack([a, b], axis=1)
    if canonical:
        positions = canonical_frame(positions)
    meta = {"source": "bvh", "canonical": bool(canonical), "people": [info_a, info_b], "notes": notes}
    return InteractionClip(positions=positions, fps=fps, scene=scene, meta=meta, source=str(path_a))


__all__ = ["BVHError", "BVHMotion", "JOINT_NAME_TABLE", "parse_bvh", "bvh_positions", "local_transforms", "forward_kinematics",
           "resample", "joint_mapping", "load_joint_map", "load_bvh_person", "load_bvh_pair"]
