"""The four bodies that learn the interactions: what each is made of and how one is added to a world.

An :class:`Embodiment` is the one description of a body that the rest of the project reads: its
MJCF model (primitive collision shapes only; loadable by C MuJoCo and by Newton's importer), the
graph vertices that stand for joints of the SMPL interaction graph (each with a parent vertex, so
chains are known), its end effectors, the neutral pose (the MJCF keyframe ``neutral``), the
morphology length L that normalises the interaction reward, the fall height, and the PD actuation
(the MJCF's position/velocity actuators, which Newton turns into joint targets).

- ``humanoid``: the SMPL kinematic tree of :mod:`buddy_warp.skeleton` (22 bodies, 21 joints of three
  limited hinges each), generated from ``REST_OFFSETS``: capsules for bones, a sphere head, box feet,
  masses proportional to segment volume, 70 kg. ``child``: the same at half the size and half the mass.
- ``go2ar``: a Unitree Go2-class quadruped (12 hinges) with a six-hinge ARX5-class arm on its back
  (``assets/go2ar.xml``).
- ``stretch``: a Hello Robot Stretch-class mobile manipulator: two velocity-driven wheels, a lift and
  three telescoping arm slides on position drives (``assets/stretch.xml``).

Joint coordinates of one agent (Newton layout): 7 free-root coordinates (position, quaternion xyzw),
then one coordinate per actuated hinge or slide in MJCF order. Velocity: 6 root dofs, then one dof per
actuated joint, in the same order. Actions are in [-1, 1]: a position dof's target is
``action_offset + action_scale * a`` (the neutral pose plus a scaled excursion, inside the joint
limits); a velocity dof's (the Stretch wheels) target velocity is ``action_scale * a``.
"""

from __future__ import annotations

import functools
import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from buddy_warp import skeleton
from buddy_warp.errors import BuddyError

EMBODIMENT_NAMES: tuple[str, ...] = ("humanoid", "child", "go2ar", "stretch")
ASSET_DIR = Path(__file__).resolve().parent / "assets"
ROOT_COORDS = 7
ROOT_DOFS = 6


def register_geom_priority(builder) -> None:
    """Let the MJCF import read a geom's MuJoCo contact ``priority``, and SolverMuJoCo pass it on.

    MuJoCo combines the friction of two touching geoms by their maximum unless one has the higher
    priority: without it the Stretch's low-friction caster drags over the floor at the floor's
    friction (1.0), its wheels slip, and it drives at ~half the commanded speed and turns at a third
    of the commanded rate. Only this one attribute is registered (not all of SolverMuJoCo's), so
    nothing else of the imported models changes.
    """
    import warp as wp
    from newton import Model, ModelBuilder

    if "mujoco:geom_priority" in getattr(builder, "custom_attributes", {}):
        return
    builder.add_custom_attribute(
        ModelBuilder.CustomAttribute(
            name="geom_priority",
            frequency=Model.AttributeFrequency.SHAPE,
            assignment=Model.AttributeAssignment.MODEL,
            dtype=wp.int32,
            default=0,
            namespace="mujoco",
            mjcf_attribute_name="priority",
        )
    )


@dataclass(frozen=True)
class GraphVertex:
    """A point of the embodiment that stands for a joint of the interaction graph.

    ``body``: the MJCF body name; ``offset``: [3] position in that body's frame (m); ``parent``: the
    name of the vertex one step closer to the root (``None`` for the root vertex).
    """

    name: str
    body: str
    offset: tuple[float, float, float]
    parent: str | None


@dataclass(frozen=True)
class EndEffector:
    """An end-effector vertex with its role: ``"head"``, ``"hand"`` or ``"foot"``."""

    vertex: str
    role: str


@dataclass(frozen=True)
class ActuatedJoint:
    """One actuated MJCF joint (hinge or slide): one coordinate and one dof of the agent.

    ``kp`` (N m/rad or N/m; 0 for velocity drives) and ``kd`` come from the MJCF actuator,
    ``effort_limit`` from the joint's ``actuatorfrcrange``, ``lower``/``upper`` from its range
    (infinite for the wheels), ``neutral`` from the keyframe; ``action_scale``: target change per
    unit action (rad, m, or rad/s).
    """

    name: str
    mode: str  # "position" or "velocity"
    kp: float
    kd: float
    effort_limit: float
    lower: float
    upper: float
    neutral: float
    action_scale: float


@dataclass(frozen=True)
class AgentLayout:
    """Where one agent added by :meth:`Embodiment.add_to_builder` lies in the builder's arrays.

    All fields are absolute indices into the builder (and so into the finalized model, for a builder
    that is finalized as is; ``replicate`` offsets them per world by the agent builder's counts).
    """

    body_start: int
    body_count: int
    joint_start: int
    joint_count: int
    coord_start: int  # first joint coordinate (the free root's x)
    coord_count: int
    dof_start: int  # first velocity dof (the free root's vx)
    dof_count: int
    shape_start: int
    shape_count: int
    articulation: int


@dataclass(frozen=True)
class NeutralPose:
    """One agent at the origin in its neutral pose, measured on the Newton model.

    ``body_q``: [bodies, 7] world transforms (position, quaternion xyzw); ``vertex_positions``:
    graph vertex name -> [3] world position; ``height``: top of the highest collision shape (m);
    ``lowest``: bottom of the lowest one (m); ``mass``: total mass (kg).
    """

    body_q: np.ndarray
    vertex_positions: dict[str, np.ndarray]
    height: float
    lowest: float
    mass: float


@dataclass(frozen=True)
class Embodiment:
    """One body: model, graph vertices, end effectors, neutral pose, actuation, normalisers.

    ``morphology_length`` (m) normalises the reward's edge lengths and heights: the neutral height of
    the root vertex (the one standing for the SMPL pelvis), measured on the built model, as for the
    demonstrators (their pelvis height). So a body standing in its neutral pose matches a standing
    demonstrator's normalised root height whatever its size; the Stretch's root vertex is therefore
    not its base origin (5 cm up) but the point of the base's axis at the lift carriage's neutral
    height. ``fall_height`` (m): the root
    body origin below it means fallen. ``nominal_mass`` (kg): the mass the model is built to.
    """

    name: str
    description: str
    root_body: str
    vertices: tuple[GraphVertex, ...]
    end_effectors: tuple[EndEffector, ...]
    fall_height: float
    nominal_mass: float
    action_scale: dict[str, float] = field(repr=False)
    mjcf_path: Path | None = None
    humanoid_scale: float | None = None
    # What one agent may need at once in SolverMuJoCo's per-world buffers (a pair's buffers are the
    # two agents' sums): contacts, and constraint rows (4 per pyramidal contact, plus joint limits).
    # Measured with 64 worlds of random actions for 300 policy steps (the most in any world):
    # humanoid pair 21 contacts / 85 rows, child + humanoid 23 / 92, go2ar pair 35 / 140, Stretch
    # pair 10 / 41 (88 rows once trained to circle hand in hand). The humanoid's leave room for a
    # body lying on the floor (~40 contacts).
    contact_capacity: int = 48
    constraint_capacity: int = 200

    # -- the model -------------------------------------------------------------------------------
    def mjcf_text(self) -> str:
        """The MJCF XML of one agent (no floor); the same text Newton and C MuJoCo load."""
        if self.humanoid_scale is not None:
            return humanoid_mjcf(self.humanoid_scale, self.nominal_mass)
        return self.mjcf_path.read_text()

    @functools.cached_property
    def _mjcf_tree(self) -> ET.Element:
        return ET.fromstring(self.mjcf_text())

    @functools.cached_property
    def neutral_joint_q(self) -> np.ndarray:
        """Neutral joint coordinates [7 + action_dim] (free root x, y, z, qx, qy, qz, qw; then hinges)."""
        key = self._mjcf_tree.find("keyframe/key[@name='neutral']")
        qpos = np.array([float(v) for v in key.get("qpos").split()], dtype=np.float64)
        w, x, y, z = qpos[3:7]
        q = np.concatenate([qpos[:3], [x, y, z, w], qpos[7:]])
        q.setflags(write=False)  # cached and shared: callers copy before editing
        return q

    @functools.cached_property
    def actuated_joints(self) -> tuple[ActuatedJoint, ...]:
        """The actuated joints in coordinate order (MJCF order), class defaults resolved."""
        tree = self._mjcf_tree
        defaults = _mjcf_defaults(tree)
        actuators = {}
        for act in tree.find("actuator"):
            attrib = _resolved(act, defaults)
            actuators[attrib["joint"]] = (act.tag, attrib)
        joints = []
        neutral = self.neutral_joint_q[ROOT_COORDS:]
        for element in tree.find("worldbody").iter("joint"):
            joint = _resolved(element, defaults)
            name = joint["name"]
            if name not in actuators:
                raise BuddyError(f"{self.name}: joint {name!r} has no actuator in its MJCF")
            mode, act = actuators[name]
            kp = float(act.get("kp", "1")) if mode == "position" else 0.0
            kd = float(act.get("kv", "0" if mode == "position" else "1"))
            effort = max(abs(float(v)) for v in joint["actuatorfrcrange"].split())
            lower, upper = (float(v) for v in joint["range"].split()) if "range" in joint else (-math.inf, math.inf)
            q0 = float(neutral[len(joints)])
            scale = self.action_scale.get(name, self.action_scale["default"])
            if mode == "position" and math.isfinite(lower):
                # Full action reaches at most the farther joint limit; targets beyond a limit are clipped to it.
                scale = min(scale, max(upper - q0, q0 - lower))
            joints.append(ActuatedJoint(name, mode, kp, kd, effort, lower, upper, q0, scale))
        return tuple(joints)

    # -- what the world and the reward need ------------------------------------------------------
    @property
    def action_dim(self) -> int:
        return len(self.actuated_joints)

    @property
    def coord_count(self) -> int:
        return ROOT_COORDS + self.action_dim

    @property
    def dof_count(self) -> int:
        return ROOT_DOFS + self.action_dim

    @property
    def action_offset(self) -> np.ndarray:
        """[action_dim] target at action 0: the neutral coordinate (position) or 0 (velocity)."""
        return np.array([j.neutral if j.mode == "position" else 0.0 for j in self.actuated_joints])

    @property
    def action_scale_array(self) -> np.ndarray:
        """[action_dim] target change per unit action (rad, m, or rad/s for velocity dofs)."""
        return np.array([j.action_scale for j in self.actuated_joints])

    @property
    def velocity_controlled(self) -> np.ndarray:
        """[action_dim] bool: True where the action is a target velocity (the Stretch wheels)."""
        return np.array([j.mode == "velocity" for j in self.actuated_joints])

    @property
    def end_effector_names(self) -> tuple[str, ...]:
        return tuple(e.vertex for e in self.end_effectors)

    def vertex(self, name: str) -> GraphVertex:
        for v in self.vertices:
            if v.name == name:
                return v
        raise KeyError(f"{self.name} has no graph vertex {name!r}")

    @functools.cached_property
    def body_names(self) -> tuple[str, ...]:
        """MJCF body names in the order Newton adds them (body index within the agent)."""
        return tuple(b.get("name") for b in self._mjcf_tree.find("worldbody").iter("body"))

    def body_index(self, body: str) -> int:
        """Index of a body within the agent (add ``layout.body_start`` for the builder index)."""
        try:
            return self.body_names.index(body)
        except ValueError:
            raise KeyError(f"{self.name} has no body {body!r}; bodies: {', '.join(self.body_names)}") from None

    @property
    def neutral_root_height(self) -> float:
        return float(self.neutral_joint_q[2])

    @functools.cached_property
    def neutral(self) -> NeutralPose:
        """The built Newton model of one agent at the origin in its neutral pose, measured."""
        return _measure_neutral(self)

    @property
    def height(self) -> float:
        """Top of the highest collision shape in the neutral pose (m), from the built model."""
        return self.neutral.height

    @property
    def mass(self) -> float:
        """Total mass of the built model (kg)."""
        return self.neutral.mass

    @property
    def morphology_length(self) -> float:
        """L of the reward: neutral height of the root vertex (m), from the built model."""
        return float(self.neutral.vertex_positions[self.root_vertex][2])

    @property
    def root_vertex(self) -> str:
        """The graph vertex without a parent: the one standing for the SMPL pelvis."""
        return next(v.name for v in self.vertices if v.parent is None)

    # -- building --------------------------------------------------------------------------------
    def add_to_builder(self, builder, xform=None) -> AgentLayout:
        """Add one agent to a ``newton.ModelBuilder`` in its neutral pose, PD drives set.

        ``xform``: a ``wp.transform`` placing the agent on the floor (its z is added to the neutral
        root height; its rotation turns the agent, normally a yaw). Position dofs get POSITION target
        mode with the MJCF's kp/kv, velocity dofs VELOCITY mode with its kv; targets are set to the
        neutral pose. After ``finalize`` call ``newton.eval_fk`` once so body poses match joint_q.
        Returns the agent's :class:`AgentLayout`.
        """
        import newton
        import warp as wp

        if xform is None:
            xform = wp.transform_identity()
        start = dict(
            body=builder.body_count,
            joint=builder.joint_count,
            coord=builder.joint_coord_count,
            dof=builder.joint_dof_count,
            shape=builder.shape_count,
            art=builder.articulation_count,
        )
        register_geom_priority(builder)
        # No contact-detection band beyond the MJCF's margins (Newton's default adds 0.1 m): under
        # SolverMuJoCo a contact is active only below its margin, so the band only adds inactive
        # candidates (a standing humanoid pair: 68 a world instead of 24, the same constraints).
        rigid_gap, builder.rigid_gap = builder.rigid_gap, 0.0
        try:
            builder.add_mjcf(self.mjcf_text(), xform=xform, enable_self_collisions=False, parse_visuals=False)
        finally:
            builder.rigid_gap = rigid_gap
        layout = AgentLayout(
            body_start=start["body"],
            body_count=builder.body_count - start["body"],
            joint_start=start["joint"],
            joint_count=builder.joint_count - start["joint"],
            coord_start=start["coord"],
            coord_count=builder.joint_coord_count - start["coord"],
            dof_start=start["dof"],
            dof_count=builder.joint_dof_count - start["dof"],
            shape_start=start["shape"],
            shape_count=builder.shape_count - start["shape"],
            articulation=start["art"],
        )
        if layout.coord_count != self.coord_count or layout.dof_count != self.dof_count:
            raise BuddyError(
                f"{self.name}: Newton imported {layout.coord_count} coordinates / {layout.dof_count} dofs, "
                f"expected {self.coord_count} / {self.dof_count}"
            )
        q = self.neutral_joint_q
        root = wp.transform_multiply(xform, wp.transform(wp.vec3(*q[:3]), wp.quat(*q[3:7])))
        c0, d0 = layout.coord_start, layout.dof_start
        builder.joint_q[c0 : c0 + 3] = [float(v) for v in root.p]
        builder.joint_q[c0 + 3 : c0 + 7] = [float(v) for v in root.q]
        for i, joint in enumerate(self.actuated_joints):
            builder.joint_q[c0 + ROOT_COORDS + i] = joint.neutral
            dof = d0 + ROOT_DOFS + i
            builder.joint_target_kd[dof] = joint.kd
            builder.joint_effort_limit[dof] = joint.effort_limit
            if joint.mode == "position":
                builder.joint_target_mode[dof] = int(newton.JointTargetMode.POSITION)
                builder.joint_target_ke[dof] = joint.kp
                builder.joint_target_q[c0 + ROOT_COORDS + i] = joint.neutral
            else:
                builder.joint_target_mode[dof] = int(newton.JointTargetMode.VELOCITY)
                builder.joint_target_ke[dof] = 0.0
                builder.joint_target_qd[dof] = 0.0
        return layout


def quat_rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate vectors v [..., 3] by unit quaternions q [..., 4] (x, y, z, w)."""
    q = np.asarray(q, dtype=np.float64)
    v = np.asarray(v, dtype=np.float64)
    u, w = q[..., :3], q[..., 3:4]
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


def _shape_extent_z(kind: int, scale: np.ndarray, xform: np.ndarray) -> tuple[float, float]:
    """Lowest and highest world z of one primitive shape (Newton's shape conventions: axis z)."""
    import newton

    p, q = xform[:3], xform[3:]
    if kind == newton.GeoType.SPHERE:
        return p[2] - scale[0], p[2] + scale[0]
    if kind in (newton.GeoType.CAPSULE, newton.GeoType.CYLINDER):
        axis = quat_rotate(q, np.array([0.0, 0.0, scale[1]]))
        ends = np.array([p[2] + axis[2], p[2] - axis[2]])
        if kind == newton.GeoType.CAPSULE:
            radial = scale[0]
        else:  # a cylinder's rim reaches r times the sine of its axis tilt above its end centres
            radial = scale[0] * math.sqrt(max(0.0, 1 - (axis[2] / scale[1]) ** 2))
        return ends.min() - radial, ends.max() + radial
    if kind == newton.GeoType.BOX:
        corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * scale[:3]
        z = p[2] + quat_rotate(np.broadcast_to(q, corners.shape[:-1] + (4,)), corners)[:, 2]
        return z.min(), z.max()
    return math.inf, -math.inf


def _measure_neutral(embodiment: Embodiment) -> NeutralPose:
    import newton
    import warp as wp

    builder = newton.ModelBuilder()
    embodiment.add_to_builder(builder)
    model = builder.finalize(device="cpu")
    state = model.state()
    newton.eval_fk(model, model.joint_q, model.joint_qd, state)
    body_q = state.body_q.numpy().astype(np.float64)
    shape_body = model.shape_body.numpy()
    shape_xf = model.shape_transform.numpy().astype(np.float64)
    shape_scale = model.shape_scale.numpy().astype(np.float64)
    shape_type = model.shape_type.numpy()
    collide = (model.shape_flags.numpy() & int(newton.ShapeFlags.COLLIDE_SHAPES)) != 0
    low, high = math.inf, -math.inf
    for s in np.flatnonzero(collide):
        b = body_q[shape_body[s]]
        p = b[:3] + quat_rotate(b[3:], shape_xf[s, :3])
        q = np.array(wp.quat(*b[3:]) * wp.quat(*shape_xf[s, 3:]))
        lo, hi = _shape_extent_z(int(shape_type[s]), shape_scale[s], np.concatenate([p, q]))
        low, high = min(low, lo), max(high, hi)
    vertices = {}
    for v in embodiment.vertices:
        b = body_q[embodiment.body_index(v.body)]
        vertices[v.name] = b[:3] + quat_rotate(b[3:], np.array(v.offset))
    return NeutralPose(body_q, vertices, float(high), float(low), float(model.body_mass.numpy().sum()))


def _mjcf_defaults(tree: ET.Element) -> dict[str, dict[str, dict[str, str]]]:
    """MJCF default classes: class name -> element tag -> attributes, nested classes inheriting."""
    classes: dict[str, dict[str, dict[str, str]]] = {}

    def walk(node: ET.Element, inherited: dict[str, dict[str, str]]) -> None:
        own = {tag: dict(attrib) for tag, attrib in inherited.items()}
        for child in node:
            if child.tag != "default":
                own[child.tag] = {**own.get(child.tag, {}), **child.attrib}
        classes[node.get("class", "main")] = own
        for child in node:
            if child.tag == "default":
                walk(child, own)

    top = tree.find("default")
    if top is not None:
        walk(top, {})
    return classes


def _resolved(element: ET.Element, defaults: dict[str, dict[str, dict[str, str]]]) -> dict[str, str]:
    """An element's attributes with its class defaults filled in (no childclass in our files)."""
    cls = defaults.get(element.get("class", "main"), defaults.get("main", {}))
    return {**cls.get(element.tag, {}), **element.attrib}


# ---------------------------------------------------------------------------------------------
# The SMPL humanoid, generated from the skeleton table.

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
    scale with mass x length (gravity torque) and damping with mass x length^1.5 (same damping ratio).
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
    armature = 0.02 * mass_scale * scale**2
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


_HUMAN_ROLES = {"head": "head", "l_wrist": "hand", "r_wrist": "hand", "l_foot": "foot", "r_foot": "foot"}


def _humanoid(name: str, scale: float, mass: float, description: str) -> Embodiment:
    return Embodiment(
        name=name,
        description=description,
        root_body="pelvis",
        vertices=_humanoid_vertices(),
        end_effectors=tuple(EndEffector(e, _HUMAN_ROLES[e]) for e in skeleton.END_EFFECTORS),
        fall_height=0.55 * skeleton.REST_OFFSETS[0, 2] * scale,
        nominal_mass=mass,
        action_scale={"default": 1.0},
        humanoid_scale=scale,
    )


# ---------------------------------------------------------------------------------------------
# The handwritten robots.


def _stretch() -> Embodiment:
    return Embodiment(
        name="stretch",
        description="Hello Robot Stretch: differential drive, lift and telescoping arm (6 DOF)",
        root_body="base",
        vertices=(
            # the root vertex: on the base's axis at the lift carriage's neutral height (the lift's
            # origin 0.1442 m plus its neutral 0.5 m above the base origin); see morphology_length
            GraphVertex("base", "base", (0.0, 0.0, 0.6442), None),
            GraphVertex("mast", "base", (-0.067, 0.135, 0.70), "base"),
            GraphVertex("head", "base", (-0.03, 0.10, 1.31), "mast"),
            GraphVertex("left_wheel", "left_wheel", (0.0, 0.0, 0.0), "base"),
            GraphVertex("right_wheel", "right_wheel", (0.0, 0.0, 0.0), "base"),
            GraphVertex("lift", "lift", (0.0, 0.0, 0.0), "base"),
            GraphVertex("arm", "arm_1", (0.0, 0.0, 0.0), "lift"),
            GraphVertex("gripper", "arm_3", (0.083, -0.2054, -0.169), "arm"),
        ),
        end_effectors=(
            EndEffector("head", "head"),
            EndEffector("gripper", "hand"),
            EndEffector("left_wheel", "foot"),
            EndEffector("right_wheel", "foot"),
        ),
        fall_height=0.02,
        nominal_mass=24.0,
        # Wheels: rad/s at full action (0.3 m/s of the real base); lift and slides: their full range.
        action_scale={"left_wheel": 6.0, "right_wheel": 6.0, "default": 1.1},
        mjcf_path=ASSET_DIR / "stretch.xml",
        contact_capacity=16,
        constraint_capacity=96,  # a trained circling pair reached 88 rows in a world
    )


def _go2ar() -> Embodiment:
    legs = []
    for leg in ("FL", "FR", "RL", "RR"):
        legs += [
            GraphVertex(f"{leg}_hip", f"{leg}_hip", (0.0, 0.0, 0.0), "trunk"),
            GraphVertex(f"{leg}_thigh", f"{leg}_thigh", (0.0, 0.0, 0.0), f"{leg}_hip"),
            GraphVertex(f"{leg}_knee", f"{leg}_calf", (0.0, 0.0, 0.0), f"{leg}_thigh"),
            GraphVertex(f"{leg}_foot", f"{leg}_calf", (-0.002, 0.0, -0.213), f"{leg}_knee"),
        ]
    return Embodiment(
        name="go2ar",
        description="Unitree Go2-class quadruped (12 hinges) with a 6-hinge ARX5-class arm on its back",
        root_body="trunk",
        vertices=(
            GraphVertex("trunk", "trunk", (0.0, 0.0, 0.0), None),
            GraphVertex("spine", "trunk", (0.12, 0.0, 0.057), "trunk"),
            GraphVertex("head", "trunk", (0.285, 0.0, 0.01), "spine"),
            *legs,
            GraphVertex("arm_base", "arm_link1", (0.0, 0.0, 0.0), "trunk"),
            GraphVertex("arm_shoulder", "arm_link2", (0.0, 0.0, 0.0), "arm_base"),
            GraphVertex("arm_elbow", "arm_link3", (0.0, 0.0, 0.0), "arm_shoulder"),
            # No vertex at the wrist pitch: the tool and wrist stack (0.28 m) play the human forearm.
            GraphVertex("gripper", "arm_link6", (0.185, 0.0, 0.0), "arm_elbow"),
        ),
        end_effectors=(
            EndEffector("head", "head"),
            EndEffector("gripper", "hand"),
            EndEffector("FL_foot", "foot"),
            EndEffector("FR_foot", "foot"),
            EndEffector("RL_foot", "foot"),
            EndEffector("RR_foot", "foot"),
        ),
        fall_height=0.15,
        nominal_mass=18.3,
        action_scale={"default": 0.8},
        mjcf_path=ASSET_DIR / "go2ar.xml",
        contact_capacity=48,
        constraint_capacity=160,
    )


_FACTORIES = {
    "humanoid": lambda: _humanoid("humanoid", 1.0, 70.0, "SMPL humanoid, adult (~1.7 m, 70 kg), 21 x 3 hinges"),
    "child": lambda: _humanoid("child", 0.5, 35.0, "SMPL humanoid at half size and half mass, 21 x 3 hinges"),
    "go2ar": _go2ar,
    "stretch": _stretch,
}


@functools.lru_cache(maxsize=None)
def get_embodiment(name: str) -> Embodiment:
    """The embodiment called ``name``; unknown names raise a :class:`BuddyError` listing the known ones."""
    factory = _FACTORIES.get(name)
    if factory is None:
        raise BuddyError(f"unknown embodiment {name!r}; known: {', '.join(EMBODIMENT_NAMES)}")
    return factory()


def describe(embodiment: Embodiment) -> dict:
    """The JSON summary of one embodiment, measured on the built model."""
    return {
        "name": embodiment.name,
        "description": embodiment.description,
        "action_dim": embodiment.action_dim,
        "coord_count": embodiment.coord_count,
        "dof_count": embodiment.dof_count,
        "height": round(embodiment.height, 4),
        "mass": round(embodiment.mass, 3),
        "nominal_mass": embodiment.nominal_mass,
        "morphology_length": round(embodiment.morphology_length, 4),
        "fall_height": embodiment.fall_height,
        "root_body": embodiment.root_body,
        "bodies": list(embodiment.body_names),
        "end_effectors": {e.vertex: e.role for e in embodiment.end_effectors},
        "vertices": {
            v.name: {"body": v.body, "offset": list(v.offset), "parent": v.parent} for v in embodiment.vertices
        },
        "actuated_joints": [
            {"name": j.name, "mode": j.mode, "kp": j.kp, "kd": j.kd, "effort_limit": j.effort_limit,
             "neutral": j.neutral, "action_scale": round(j.action_scale, 4)}
            for j in embodiment.actuated_joints
        ],
    }  # fmt: skip


if __name__ == "__main__":
    import argparse
    import json

    from buddy_warp.errors import report_errors

    @report_errors
    def main() -> None:
        # The canonical module, not this __main__ copy, so the correspondence sees the same classes.
        import warp

        from buddy_warp import embodiments
        from buddy_warp.correspondence import correspond

        warp.config.log_level = warp.LOG_WARNING

        parser = argparse.ArgumentParser(prog="python -m buddy_warp.embodiments", description=__doc__.splitlines()[0])
        parser.add_argument("--json", action="store_true", help="print every embodiment as a JSON list")
        parser.add_argument("--correspondence", metavar="NAME", help="print the SMPL -> NAME vertex table")
        parser.add_argument(
            "names", nargs="*", help=f"embodiments to describe (default: all of {', '.join(EMBODIMENT_NAMES)})"
        )
        args = parser.parse_args()
        if args.correspondence:
            table = correspond(embodiments.get_embodiment(args.correspondence))
            print(f"SMPL -> {table.embodiment}; end effectors: {table.end_effectors}")
            print(table.table())
            return
        names = args.names or list(EMBODIMENT_NAMES)
        found = [embodiments.get_embodiment(n) for n in names]
        if args.json:
            print(json.dumps([embodiments.describe(e) for e in found], indent=1))
            return
        for e in found:
            print(
                f"{e.name:<9} action_dim {e.action_dim:>3}  height {e.height:.3f} m  mass {e.mass:.2f} kg  "
                f"L {e.morphology_length:.3f} m  end effectors {', '.join(e.end_effector_names)}"
            )

    main()
