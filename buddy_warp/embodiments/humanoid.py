"""The SMPL humanoid and the child: an MJCF generated from the kinematic tree of
:mod:`buddy_warp.skeleton`.

22 bodies, 21 joints of three limited hinges each, generated from ``REST_OFFSETS``: capsules for bones,
a sphere head, box feet, masses proportional to segment volume, 70 kg. ``child``: the same at half the
size and half the mass.
"""

from __future__ import annotations

import functools
import math

import numpy as np

from buddy_warp import skeleton
from buddy_warp.embodiments.embodiment import Embodiment, EndEffector, GraphVertex

# Per body: (hinge ranges x, y, z in rad; kp N m/rad; kd N m s/rad; effort N m) for the adult.
_HUMANOID_JOINTS: dict[str, tuple[tuple[tuple[float, float], ...], float, float, float]] = {
    "hip": (((-1.2, 1.2), (-2.2, 0.8), (-0.8, 0.8)), 800.0, 60.0, 400.0),
    "knee": (((-0.2, 0.2), (-0.05, 2.6), (-0.3, 0.3)), 800.0, 60.0, 400.0),
    "ankle": (((-0.5, 0.5), (-0.9, 0.9), (-0.5, 0.5)), 1200.0, 75.0, 300.0),
    "foot": (((-0.2, 0.2), (-0.6, 0.6), (-0.2, 0.2)), 200.0, 10.0, 100.0),
    "spine": (((-0.6, 0.6), (-0.6, 0.6), (-0.6, 0.6)), 800.0, 60.0, 400.0),
    "neck": (((-0.8, 0.8), (-0.8, 0.8), (-0.8, 0.8)), 400.0, 21.0, 100.0),
    "head": (((-0.8, 0.8), (-0.8, 0.8), (-0.8, 0.8)), 200.0, 11.0, 50.0),
    "collar": (((-0.5, 0.5), (-0.5, 0.5), (-0.5, 0.5)), 2500.0, 67.0, 200.0),
    "shoulder": (((-2.8, 2.8), (-2.8, 2.8), (-2.8, 2.8)), 1500.0, 58.0, 200.0),
    "elbow": (((-2.7, 2.7), (-2.7, 2.7), (-2.7, 2.7)), 400.0, 21.0, 100.0),
    "wrist": (((-1.5, 1.5), (-1.5, 1.5), (-1.5, 1.5)), 50.0, 4.0, 30.0),
}


def _joint_class(body: str) -> str:
    for key in _HUMANOID_JOINTS:
        if key in body:
            return key
    raise KeyError(body)


Geom = tuple[str, dict[str, np.ndarray | float]]


def _capsule(start, end, radius: float) -> Geom:
    return ("capsule", {"from": np.asarray(start, dtype=np.float64), "to": np.asarray(end, dtype=np.float64), "r": radius})


def _box(centre, half) -> Geom:
    return ("box", {"pos": np.asarray(centre, dtype=np.float64), "half": np.asarray(half, dtype=np.float64)})


def _humanoid_geoms(scale: float) -> dict[str, list[Geom]]:
    """The collision shapes of each body of the SMPL humanoid, in the body's frame (m).

    Capsules run along the bones to the child joint; the pelvis and chest are transverse capsules,
    the head a sphere above the head joint, each foot a box from the ankle to the toe joint whose
    sole lies on the floor in the rest pose, the toes a small box, each hand a short capsule.
    """
    off = skeleton.REST_OFFSETS * scale
    rest = skeleton.rest_positions(scale)
    j = skeleton.JOINT_INDEX
    s = scale

    def bone(child: str, radius: float, trim: float = 0.0) -> Geom:
        o = off[j[child]]
        return _capsule(trim * o, (1.0 - trim) * o, radius * s)

    geoms: dict[str, list[Geom]] = {
        "pelvis": [_capsule(np.array([0, 0.07, -0.04]) * s, np.array([0, -0.07, -0.04]) * s, 0.09 * s)],
        "spine1": [bone("spine2", 0.085)],
        "spine2": [bone("spine3", 0.09)],
        "spine3": [_capsule(np.array([-0.01, 0.07, 0.08]) * s, np.array([-0.01, -0.07, 0.08]) * s, 0.10 * s)],
        "neck": [bone("head", 0.045)],
        "head": [("sphere", {"pos": np.array([0.02, 0.0, 0.05]) * s, "r": 0.095 * s})],
    }
    for side in ("l", "r"):
        geoms[f"{side}_hip"] = [bone(f"{side}_knee", 0.065, 0.08)]
        geoms[f"{side}_knee"] = [bone(f"{side}_ankle", 0.05, 0.05)]
        ankle_height = rest[j[f"{side}_ankle"], 2]
        toe = off[j[f"{side}_foot"]]
        heel_x = -0.05 * s
        top = toe[2] + 0.02 * s
        geoms[f"{side}_ankle"] = [
            _box(
                [(heel_x + toe[0]) / 2, toe[1] / 2, (top - ankle_height) / 2],
                [(toe[0] - heel_x) / 2, 0.045 * s, (top + ankle_height) / 2],
            )
        ]
        toe_height = rest[j[f"{side}_foot"], 2]
        geoms[f"{side}_foot"] = [_box([0.025 * s, 0.0, 0.0], [0.025 * s, 0.045 * s, toe_height])]
        geoms[f"{side}_collar"] = [bone(f"{side}_shoulder", 0.05)]
        geoms[f"{side}_shoulder"] = [bone(f"{side}_elbow", 0.045, 0.05)]
        geoms[f"{side}_elbow"] = [bone(f"{side}_wrist", 0.037, 0.03)]
        direction = off[j[f"{side}_wrist"]] / np.linalg.norm(off[j[f"{side}_wrist"]])
        geoms[f"{side}_wrist"] = [_capsule(0.02 * s * direction, 0.10 * s * direction, 0.03 * s)]
    return geoms


def _geom_volume(kind: str, g: dict) -> float:
    if kind == "capsule":
        length = float(np.linalg.norm(np.asarray(g["to"]) - np.asarray(g["from"])))
        return math.pi * g["r"] ** 2 * length + 4.0 / 3.0 * math.pi * g["r"] ** 3
    if kind == "sphere":
        return 4.0 / 3.0 * math.pi * g["r"] ** 3
    return 8.0 * float(np.prod(g["half"]))


def _fmt(values) -> str:
    return " ".join(f"{float(v):.6g}" for v in np.atleast_1d(values))


@functools.lru_cache(maxsize=4)
def humanoid_mjcf(scale: float = 1.0, mass: float = 70.0) -> str:
    """MJCF XML of the SMPL humanoid at ``scale`` (1.0: ~1.70 m) with total ``mass`` (kg).

    Bodies are named after the SMPL joints and sit at the joints of the rest T-pose; every non-root
    body has three limited hinges about its x, y and z axes (``<body>_x/_y/_z``) driven by position
    actuators; one density over all shapes makes the masses proportional to segment volume. Gains
    scale with mass x length (gravity torque), damping with mass x length^1.5 (same damping ratio) and
    the joints' armature with the gains (same servo frequency).
    """
    geoms = _humanoid_geoms(scale)
    total_volume = sum(_geom_volume(k, g) for body in geoms.values() for k, g in body)
    density = mass / total_volume
    mass_scale = mass / 70.0
    gain_scale = mass_scale * scale
    damp_scale = mass_scale * scale**1.5
    off = skeleton.REST_OFFSETS * scale
    children: dict[int, list[int]] = {i: [] for i in range(skeleton.NUM_JOINTS)}
    for i, p in enumerate(skeleton.PARENTS):
        if p >= 0:
            children[p].append(i)

    lines: list[str] = []
    actuators: list[str] = []
    neutral: list[float] = [0.0, 0.0, float(off[0, 2]), 1.0, 0.0, 0.0, 0.0]

    def emit(i: int, depth: int) -> None:
        name = skeleton.JOINT_NAMES[i]
        pad = "  " * depth
        lines.append(f'{pad}<body name="{name}" pos="{_fmt(off[i])}">')
        if i == 0:
            lines.append(f'{pad}  <freejoint name="root"/>')
        else:
            ranges, kp, kd, effort = _HUMANOID_JOINTS[_joint_class(name)]
            for axis, (lo, hi) in zip("xyz", ranges):
                vec = {"x": "1 0 0", "y": "0 1 0", "z": "0 0 1"}[axis]
                lines.append(
                    f'{pad}  <joint name="{name}_{axis}" axis="{vec}" range="{lo:g} {hi:g}" '
                    f'actuatorfrcrange="{-effort * gain_scale:.6g} {effort * gain_scale:.6g}"/>'
                )
                actuators.append(
                    f'    <position name="{name}_{axis}" joint="{name}_{axis}" '
                    f'kp="{kp * gain_scale:.6g}" kv="{kd * damp_scale:.6g}"/>'
                )
                neutral.append(0.0)
        for kind, g in geoms[name]:
            if kind == "capsule":
                shape = f'type="capsule" fromto="{_fmt(g["from"])} {_fmt(g["to"])}" size="{g["r"]:.6g}"'
            elif kind == "sphere":
                shape = f'type="sphere" pos="{_fmt(g["pos"])}" size="{g["r"]:.6g}"'
            else:
                shape = f'type="box" pos="{_fmt(g["pos"])}" size="{_fmt(g["half"])}"'
            lines.append(f'{pad}  <geom name="{name}" {shape} density="{density:.6g}"/>')
        for c in children[i]:
            emit(c, depth + 1)
        lines.append(f"{pad}</body>")

    emit(0, 2)
    # The position servos are integrated at the env's fixed sim step, where a joint's servo frequency
    # sqrt(kp / armature) bounds the stable step: armature scales with the gains (mass x length), so
    # that frequency is the adult's at every size (with mass x length^2 a half-size body's servos
    # ring faster than the step allows and it topples from small perturbations).
    armature = 0.02 * gain_scale
    return "\n".join(
        [
            f'<mujoco model="smpl_humanoid_{scale:g}">',
            "  <!-- Generated by buddy_warp.embodiments.humanoid_mjcf from buddy_warp.skeleton.REST_OFFSETS. -->",
            '  <compiler angle="radian" autolimits="true"/>',
            '  <option timestep="0.004166667" integrator="implicitfast"/>',
            "  <default>",
            f'    <joint type="hinge" armature="{armature:.6g}" damping="{0.5 * damp_scale:.6g}"/>',
            '    <geom friction="1.0 0.005 0.0001" condim="3"/>',
            "  </default>",
            "  <worldbody>",
            *lines,
            "  </worldbody>",
            "  <contact>",  # no self-collision, as Newton imports it (enable_self_collisions=False)
            *(
                f'    <exclude body1="{a}" body2="{b}"/>'
                for i, a in enumerate(skeleton.JOINT_NAMES)
                for b in skeleton.JOINT_NAMES[i + 1 :]
            ),
            "  </contact>",
            "  <actuator>",
            *actuators,
            "  </actuator>",
            "  <keyframe>",
            f'    <key name="neutral" qpos="{_fmt(neutral)}"/>',
            "  </keyframe>",
            "</mujoco>",
            "",
        ]
    )


def _humanoid_vertices() -> tuple[GraphVertex, ...]:
    return tuple(
        GraphVertex(name, name, (0.0, 0.0, 0.0), None if p < 0 else skeleton.JOINT_NAMES[p])
        for name, p in zip(skeleton.JOINT_NAMES, skeleton.PARENTS)
    )


#: Role of each SMPL end effector (the robots declare roles for their own).
HUMAN_END_EFFECTOR_ROLES: dict[str, str] = {
    "head": "head",
    "l_wrist": "hand",
    "r_wrist": "hand",
    "l_foot": "foot",
    "r_foot": "foot",
}


_ARM_BODIES = ("collar", "shoulder", "elbow", "wrist")


def _exploration_std() -> dict[str, float]:
    """Initial action std per hinge: small for the legs and trunk, four times larger for the arms.

    Standing in the neutral pose is open loop, so the policy's default noise on the legs topples the
    body before an episode lasts long enough to learn balance; the arms take the larger noise without
    a fall (docs/results.md). A step that PPO holds to its KL target moves each action's mean by a
    fraction of that action's std, so one small std everywhere would hold the arms to the ankles' pace.
    """
    arms = {
        f"{body}_{axis}": 0.2
        for body in skeleton.JOINT_NAMES[1:]
        if any(part in body for part in _ARM_BODIES)
        for axis in "xyz"
    }
    return {"default": 0.05, **arms}


def _humanoid(name: str, scale: float, mass: float, description: str) -> Embodiment:
    return Embodiment(
        name=name,
        description=description,
        root_body="pelvis",
        vertices=_humanoid_vertices(),
        end_effectors=tuple(EndEffector(e, HUMAN_END_EFFECTOR_ROLES[e]) for e in skeleton.END_EFFECTORS),
        fall_height=0.55 * skeleton.REST_OFFSETS[0, 2] * scale,
        nominal_mass=mass,
        action_scale={"default": 1.0},
        mjcf=functools.partial(humanoid_mjcf, scale, mass),
        humanoid_scale=scale,
        exploration_std=_exploration_std(),
        # PPO's first updates in a transfer, before its fresh critic knows falls, move the ankles'
        # targets by enough to tip the feet (docs/results.md): the pretrained balance stays as it is
        fine_tune_pretrained=False,
    )


def humanoid() -> Embodiment:
    """The adult SMPL humanoid."""
    return _humanoid("humanoid", 1.0, 70.0, "SMPL humanoid, adult (~1.7 m, 70 kg), 21 x 3 hinges")


def child() -> Embodiment:
    """The SMPL humanoid at half the adult's size and mass."""
    return _humanoid("child", 0.5, 35.0, "SMPL humanoid at half size and half mass, 21 x 3 hinges")
