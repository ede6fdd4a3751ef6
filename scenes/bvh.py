"""BVH motion capture: a parser, forward kinematics, and a loader of two-person captures.

Two BVH files (one per person, e.g. a two-subject capture exported per subject) are read
(HIERARCHY + MOTION, channels in any order, Euler rotations applied in channel order), posed by
forward kinematics, converted to Z-up metres and mapped onto the 22 SMPL joints by joint names.
The default name map covers CMU-style names (Hips, LeftUpLeg, LeftLeg, LeftFoot, LeftToeBase,
Spine, Spine1, Neck, Head, LeftShoulder, LeftArm, LeftForeArm, LeftHand, ...) and namespaced
ones such as Mixamo's ``mixamorig:`` prefix.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from buddy_warp.clip import InteractionClip
from buddy_warp.errors import BuddyError
from buddy_warp.skeleton import JOINT_NAMES
from scenes.interhuman import canonical_frame

#: Metres per file unit, by unit name.
UNITS: dict[str, float] = {"m": 1.0, "cm": 0.01, "mm": 0.001, "in": 0.0254}
#: Height of a typical adult, used to guess a file's unit.
TYPICAL_HEIGHT_M = 1.7

#: SMPL joint -> candidate BVH joint names (compared without namespace prefix, case-insensitive).
#: The spine joints are found along the chain from the pelvis to the neck unless mapped here.
DEFAULT_JOINT_NAMES: dict[str, tuple[str, ...]] = {
    "pelvis": ("Hips", "Hip", "Pelvis", "Root"),
    "neck": ("Neck", "Neck1"),
    "head": ("Head",),
}
for _side, _s in (("l", "Left"), ("r", "Right")):
    DEFAULT_JOINT_NAMES |= {
        f"{_side}_hip": (f"{_s}UpLeg", f"{_s}Thigh", f"{_s}Hip", f"{_s}UpperLeg"),
        f"{_side}_knee": (f"{_s}Leg", f"{_s}Knee", f"{_s}Shin", f"{_s}LowerLeg"),
        f"{_side}_ankle": (f"{_s}Foot", f"{_s}Ankle"),
        f"{_side}_foot": (f"{_s}ToeBase", f"{_s}Toe", f"{_s}Toes", f"{_s}Toe_End"),
        f"{_side}_collar": (f"{_s}Shoulder", f"{_s}Collar", f"{_s}Clavicle"),
        f"{_side}_shoulder": (f"{_s}Arm", f"{_s}UpArm", f"{_s}UpperArm"),
        f"{_side}_elbow": (f"{_s}ForeArm", f"{_s}Elbow", f"{_s}LowerArm"),
        f"{_side}_wrist": (f"{_s}Hand", f"{_s}Wrist"),
    }
_SPINE = ("spine1", "spine2", "spine3")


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
    name = tokens.next("a joint name")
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


def _axis_rotation(axis: str, degrees: np.ndarray) -> np.ndarray:
    a = np.radians(degrees)
    c, s = np.cos(a), np.sin(a)
    z, o = np.zeros_like(c), np.ones_like(c)
    rows = {
        "X": [o, z, z, z, c, -s, z, s, c],
        "Y": [c, z, s, z, o, z, -s, z, c],
        "Z": [c, -s, z, s, c, z, z, z, o],
    }[axis]
    return np.stack(rows, axis=-1).reshape(a.shape + (3, 3))


def bvh_positions(motion: BVHMotion) -> np.ndarray:
    """World positions [T, joints, 3] in file units and axes. Each joint's local transform is a
    translation by OFFSET (plus any position channels) then the rotation channels multiplied in
    file order (``Zrotation Xrotation Yrotation`` -> Rz @ Rx @ Ry)."""
    n_frames = motion.frames.shape[0]
    n = len(motion.names)
    pos = np.zeros((n_frames, n, 3))
    rot = np.zeros((n_frames, n, 3, 3))
    column = 0
    for j in range(n):
        local_t = np.broadcast_to(motion.offsets[j], (n_frames, 3)).copy()
        local_r = np.broadcast_to(np.eye(3), (n_frames, 3, 3)).copy()
        for ch in motion.channels[j]:
            value = motion.frames[:, column]
            column += 1
            axis = ch[0]
            if ch.endswith("position"):
                local_t[:, "XYZ".index(axis)] += value
            else:
                local_r = local_r @ _axis_rotation(axis, value)
        p = motion.parents[j]
        if p < 0:
            pos[:, j], rot[:, j] = local_t, local_r
        else:
            pos[:, j] = pos[:, p] + np.einsum("tij,tj->ti", rot[:, p], local_t)
            rot[:, j] = rot[:, p] @ local_r
    return pos


def _bare(name: str) -> str:
    return name.rsplit(":", 1)[-1].lower()


def joint_mapping(motion: BVHMotion, joint_map: dict[str, str] | None = None) -> list[list[int]]:
    """For each SMPL joint, the BVH joint indices whose mean position it takes: [22][1 or 2].

    ``joint_map`` (SMPL name -> BVH name) overrides the defaults. Spine joints not mapped come
    from the chain between the pelvis and the neck (interpolated when it is shorter than 3).
    """
    joint_map = dict(joint_map or {})
    unknown = sorted(set(joint_map) - set(JOINT_NAMES))
    if unknown:
        raise BVHError(f"{motion.path}: joint map names unknown skeleton joints {', '.join(unknown)}; known: {', '.join(JOINT_NAMES)}")
    by_name = {_bare(n): i for i, n in enumerate(motion.names)}
    found: dict[str, list[int]] = {}
    for smpl, bvh_name in joint_map.items():
        if _bare(bvh_name) not in by_name:
            raise BVHError(f"{motion.path}: joint map names {bvh_name!r} for {smpl}, but the file has no such joint")
        found[smpl] = [by_name[_bare(bvh_name)]]
    for smpl, candidates in DEFAULT_JOINT_NAMES.items():
        if smpl in found:
            continue
        hit = next((by_name[c.lower()] for c in candidates if c.lower() in by_name), None)
        if hit is not None:
            found[smpl] = [hit]
    missing = [n for n in JOINT_NAMES if n not in found and n not in _SPINE]
    if missing:
        raise BVHError(
            f"{motion.path}: cannot find joints for {', '.join(missing)} (pass a joint map); the file has {', '.join(motion.names)}"
        )
    chain = []
    j = motion.parents[found["neck"][0]]
    while j >= 0 and j != found["pelvis"][0]:
        chain.append(j)
        j = motion.parents[j]
    chain.reverse()
    if j != found["pelvis"][0]:
        raise BVHError(f"{motion.path}: the neck joint is not below the pelvis joint in the hierarchy")
    if not chain:
        chain = [found["pelvis"][0], found["neck"][0]]
    if len(chain) == 1:
        auto = [[found["pelvis"][0], chain[0]], chain, [chain[0], found["neck"][0]]]
    elif len(chain) == 2:
        auto = [[chain[0]], chain, [chain[1]]]
    else:
        auto = [[chain[0]], [chain[len(chain) // 2]], [chain[-1]]]
    for k, name in enumerate(_SPINE):
        found.setdefault(name, auto[k])
    return [found[n] for n in JOINT_NAMES]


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


def load_bvh_person(
    path: str | os.PathLike, joint_map: dict[str, str] | None = None, units: str | float = "auto", up: str = "auto"
) -> tuple[np.ndarray, float, dict]:
    """One BVH file as SMPL joint positions [T, 22, 3] (Z-up metres), its fps and what was chosen.

    units: 'auto' (the unit of ``UNITS`` giving the rest skeleton a height nearest 1.7 m), a unit
    name of ``UNITS``, or metres per file unit. up: 'auto', 'y' or 'z'.
    """
    motion = parse_bvh(path)
    if motion.frames.shape[0] < 2:
        raise BVHError(f"{path}: a clip needs at least 2 frames, got {motion.frames.shape[0]}")
    mapping = joint_mapping(motion, joint_map)
    zero = BVHMotion(motion.path, motion.names, motion.parents, motion.offsets, motion.channels, motion.frame_time, np.zeros((1, motion.frames.shape[1])))
    rest = bvh_positions(zero)[0]
    if up not in ("auto", "y", "z"):
        raise BVHError(f"{path}: up axis must be 'auto', 'y' or 'z', got {up!r}")
    up_axis = detect_up_axis(rest, mapping) if up == "auto" else up
    rest_z = _to_z_up(rest, up_axis)
    if isinstance(units, str) and units == "auto":
        height = float(rest_z[:, 2].max() - rest_z[:, 2].min())
        if height <= 0:
            raise BVHError(f"{path}: the rest skeleton has no height; pass the units explicitly")
        unit_name = min(UNITS, key=lambda u: abs(np.log(height * UNITS[u] / TYPICAL_HEIGHT_M)))
        scale = UNITS[unit_name]
    elif isinstance(units, str):
        if units not in UNITS:
            raise BVHError(f"{path}: unknown units {units!r}; known: auto, {', '.join(UNITS)} or a number of metres per unit")
        unit_name, scale = units, UNITS[units]
    else:
        scale = float(units)
        if not np.isfinite(scale) or scale <= 0:
            raise BVHError(f"{path}: metres per unit must be positive, got {units!r}")
        unit_name = f"{scale:g} m"
    world = _to_z_up(bvh_positions(motion), up_axis) * scale
    positions = np.stack([world[:, idx].mean(axis=1) for idx in mapping], axis=1)
    info = {"file": str(path), "units": unit_name, "metres_per_unit": scale, "up": up_axis, "joints": [[motion.names[i] for i in idx] for idx in mapping]}
    return positions, 1.0 / motion.frame_time, info


def load_bvh_pair(
    path_a: str | os.PathLike,
    path_b: str | os.PathLike,
    joint_map: dict[str, str] | None = None,
    units: str | float = "auto",
    up: str = "auto",
    canonical: bool = False,
    scene: str = "bvh",
) -> InteractionClip:
    """Two BVH files (person 1, person 2) as one clip [T, 2, 22, 3], Z-up metres.

    Both files must have the same frame count and frame time. ``canonical`` moves the pair as
    ``scenes.interhuman.canonical_frame`` does. Raises ``BVHError`` naming the file.
    """
    a, fps_a, info_a = load_bvh_person(path_a, joint_map, units, up)
    b, fps_b, info_b = load_bvh_person(path_b, joint_map, units, up)
    if a.shape[0] != b.shape[0]:
        raise BVHError(f"{path_b}: {b.shape[0]} frames, but {path_a} has {a.shape[0]}")
    if not np.isclose(fps_a, fps_b, rtol=1e-6):
        raise BVHError(f"{path_b}: {fps_b:g} fps, but {path_a} has {fps_a:g} fps")
    positions = np.stack([a, b], axis=1)
    if canonical:
        positions = canonical_frame(positions)
    meta = {"source": "bvh", "canonical": bool(canonical), "people": [info_a, info_b]}
    return InteractionClip(positions=positions, fps=fps_a, scene=scene, meta=meta, source=str(path_a))


__all__ = ["BVHError", "BVHMotion", "parse_bvh", "bvh_positions", "joint_mapping", "load_bvh_person", "load_bvh_pair", "DEFAULT_JOINT_NAMES"]
