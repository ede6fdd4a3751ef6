"""The :class:`Embodiment` type: one body's description, read from its MJCF, and how one agent of it
is added to a Newton world and measured there.

Joint coordinates of one agent (Newton layout): 7 free-root coordinates (position, quaternion xyzw),
then one coordinate per actuated hinge or slide in MJCF order. Velocity: 6 root dofs, then one dof per
actuated joint, in the same order. Actions are in [-1, 1]: a position dof's target is
``action_offset + action_scale * a`` (the neutral pose plus a scaled excursion, inside the joint
limits); a velocity dof's (the Stretch wheels) target velocity is ``action_scale * a``.
"""

from __future__ import annotations

import functools
import hashlib
import math
from collections.abc import Callable
from dataclasses import dataclass, field

import mujoco
import numpy as np

from buddy_warp.embodiments.mjcf import body_order, compile_mjcf, joint_drives, neutral_coordinates
from buddy_warp.errors import BuddyError
from buddy_warp.quat import quat_rotate

ROOT_COORDS = 7
ROOT_DOFS = 6


def register_geom_priority(builder) -> None:
    """Let the MJCF import read a geom's MuJoCo contact ``priority``, and SolverMuJoCo pass it on.

    MuJoCo combines the friction of two touching geoms by their maximum unless one has the higher
    priority: without it the Stretch's low-friction caster drags over the floor at the floor's
    friction, its wheels slip, and it drives and turns well short of the commanded rates. Only this
    one attribute is registered (not all of SolverMuJoCo's), so nothing else of the imported models
    changes.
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


#: a gait generator's action columns, in order (``buddy_warp.gait``); ``exploration_std`` may name them
GAIT_COLUMNS = ("swing", "turn", "lateral", "lift")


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
    ``lowest``: bottom of the lowest one (m); ``mass``: total mass (kg); ``footprint``: [P, 2]
    points whose convex hull holds the outline seen from above of the collision shapes outside the
    body's arms (``Embodiment.arm_bodies``: what it can swing out of a partner's way), relative to
    the root's xy, in its heading frame (x forward): how close the body can stand to another.
    ``shape_outlines``: [S, P, 2] the same outline of each collision shape alone, arms included
    (shapes with fewer points repeat their last), and ``shape_heights``: [S, 2] the bottom and top of
    each (m): where the body in this pose may stand without touching another.
    """

    body_q: np.ndarray
    vertex_positions: dict[str, np.ndarray]
    height: float
    lowest: float
    mass: float
    footprint: np.ndarray
    shape_outlines: np.ndarray
    shape_heights: np.ndarray


@dataclass(frozen=True)
class Embodiment:
    """One body: model, graph vertices, end effectors, neutral pose, actuation, normalisers.

    ``mjcf`` returns the MJCF XML of one agent (no floor; primitive collision shapes only), read from
    an asset or generated. ``morphology_length`` (m) normalises the reward's edge lengths and
    heights: the neutral height of the root vertex (the one standing for the SMPL pelvis), measured
    on the built model, as for the demonstrators (their pelvis height). So a body standing in its
    neutral pose matches a standing demonstrator's normalised root height whatever its size; the
    Stretch's root vertex is therefore not its base origin (5 cm up) but the point of the base's axis
    at the lift carriage's neutral height. ``fall_height`` (m): the root body origin below it means
    fallen. ``nominal_mass`` (kg): the mass the model is built to. ``humanoid_scale``: the size of a
    generated SMPL humanoid (``None`` for the robots).

    ``contact_capacity`` and ``constraint_capacity``: what one agent may need at once in
    SolverMuJoCo's per-world buffers (a pair's buffers are the two agents' sums): contacts, and
    constraint rows (4 per pyramidal contact, plus joint limits). The humanoid's leave room for a
    body lying on the floor.

    ``exploration_std``: the policy's initial action std in the [-1, 1] action box per actuated joint
    name, or gait generator column (``GAIT_COLUMNS``), ``"default"`` for the rest, for a body that
    topples under the policy's default exploration noise (``None``: the policy's default for every
    joint).

    ``command_spread``: the standard deviations of the per-episode command offsets in the commands
    pretraining (planar velocity m/s, yaw rate rad/s, hand target m; ``rl.commands.CommandNoise``), for
    a body that must learn speeds and turns the demonstrations command too little of at its size
    (``None``: the task's defaults).

    ``gait``: groups of foot end effectors that step together, the groups in turn (a trot: the two
    diagonals), which the commands pretraining rewards while it commands motion (``None``: no
    gait term), and its gait generator trots (``buddy_warp.gait``) at ``gait_frequency`` strides a
    second.

    ``fine_tune_pretrained``: whether a transfer goes on training the body's pretrained low level
    with the high level (the paper's default) or keeps it as pretrained, the high level then steering
    it through the latent alone: for a body whose balance a small drift of its joint targets breaks.
    """

    name: str
    description: str
    root_body: str
    vertices: tuple[GraphVertex, ...]
    end_effectors: tuple[EndEffector, ...]
    fall_height: float
    nominal_mass: float
    action_scale: dict[str, float] = field(repr=False)
    mjcf: Callable[[], str] = field(repr=False, compare=False)
    humanoid_scale: float | None = None
    contact_capacity: int = 48
    constraint_capacity: int = 200
    exploration_std: dict[str, float] | None = field(default=None, repr=False)
    command_spread: tuple[float, float, float] | None = None
    gait: tuple[tuple[str, ...], ...] | None = None
    gait_frequency: float = 3.0
    fine_tune_pretrained: bool = True

    # -- the model -------------------------------------------------------------------------------
    def mjcf_text(self) -> str:
        """The MJCF XML of one agent (no floor); the same text Newton and C MuJoCo load."""
        return self.mjcf()

    @functools.cached_property
    def _compiled(self) -> mujoco.MjModel:
        return compile_mjcf(self.mjcf_text(), self.name)

    @functools.cached_property
    def content_key(self) -> str:
        """A digest of what a policy trained on this body depends on: its model (the MJCF), its
        action mapping (offset and scale per joint) and its gait. A pretrained low level records it,
        so that one trained on another version of the body is not taken for this one's."""
        digest = hashlib.sha256(self.mjcf_text().encode())
        for array in (self.action_offset, self.action_scale_array):
            digest.update(np.ascontiguousarray(array, dtype=np.float64).tobytes())
        digest.update(repr((self.gait, float(self.gait_frequency))).encode())
        return digest.hexdigest()[:16]

    @functools.cached_property
    def neutral_joint_q(self) -> np.ndarray:
        """Neutral joint coordinates [7 + action_dim] (free root x, y, z, qx, qy, qz, qw; then hinges)."""
        q = neutral_coordinates(self._compiled, self.name)
        q.setflags(write=False)  # cached and shared: callers copy before editing
        return q

    @functools.cached_property
    def actuated_joints(self) -> tuple[ActuatedJoint, ...]:
        """The actuated joints in coordinate order (MJCF order), as MuJoCo compiles them."""
        joints = []
        neutral = self.neutral_joint_q[ROOT_COORDS:]
        for drive in joint_drives(self._compiled, self.name):
            q0 = float(neutral[len(joints)])
            scale = self.action_scale.get(drive.name, self.action_scale["default"])
            if drive.mode == "position" and math.isfinite(drive.lower):
                # Full action reaches at most the farther joint limit; targets beyond a limit are clipped to it.
                scale = min(scale, max(drive.upper - q0, q0 - drive.lower))
            joints.append(ActuatedJoint(*drive, neutral=q0, action_scale=scale))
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
    def exploration_std_array(self) -> np.ndarray | None:
        """[action_dim] initial action std per actuated joint, or ``None`` (the policy's default)."""
        if self.exploration_std is None:
            return None
        return np.array([self.exploration_std.get(j.name, self.exploration_std["default"]) for j in self.actuated_joints])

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
        return body_order(self._compiled)

    @functools.cached_property
    def arm_bodies(self) -> frozenset[str]:
        """The bodies of the limbs that carry a hand end effector: from the hand's body up to the
        first body whose parent branches, and everything below that body."""
        m = self._compiled
        name = lambda i: mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, i)  # noqa: E731
        children = np.bincount(m.body_parentid[1:], minlength=m.nbody)
        arms = set()
        for effector in self.end_effectors:
            if effector.role != "hand":
                continue
            top = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, self.vertex(effector.vertex).body)
            while m.body_parentid[m.body_parentid[top]] != 0 and children[m.body_parentid[top]] == 1:
                top = m.body_parentid[top]
            arms.update(name(i) for i in range(1, m.nbody) if _descends(m.body_parentid, i, top))
        return frozenset(arms)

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
        # No contact-detection band beyond the MJCF's margins (Newton's default adds one): under
        # SolverMuJoCo a contact is active only below its margin, so the band only adds inactive
        # candidates.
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


def _descends(parent: np.ndarray, body: int, ancestor: int) -> bool:
    """Whether MuJoCo body ``body`` is ``ancestor`` or lies below it (``parent``: body_parentid)."""
    while body > 0:
        if body == ancestor:
            return True
        body = int(parent[body])
    return False


def _shape_outline_xy(kind: int, scale: np.ndarray, xform: np.ndarray) -> np.ndarray:
    """Points [P, 2] whose convex hull holds one primitive shape's outline seen from above."""
    import newton

    p, q = xform[:3], xform[3:]
    if kind == newton.GeoType.BOX:
        corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * scale[:3]
        return (p + quat_rotate(np.broadcast_to(q, corners.shape[:-1] + (4,)), corners))[:, :2]
    if kind == newton.GeoType.SPHERE:
        centres, radius = p[None], scale[0]
    elif kind in (newton.GeoType.CAPSULE, newton.GeoType.CYLINDER):
        axis = quat_rotate(q, np.array([0.0, 0.0, scale[1]]))
        centres, radius = np.stack([p + axis, p - axis]), scale[0]
    else:
        return np.zeros((0, 2))
    # a circle of radius r lies inside the 16-gon whose vertices are r / cos(pi / 16) out
    angle = np.arange(16) * (2 * math.pi / 16)
    ring = np.stack([np.cos(angle), np.sin(angle)], -1) * (radius / math.cos(math.pi / 16))
    return (centres[:, None, :2] + ring[None]).reshape(-1, 2)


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
    outline, shapes, heights = [], [], []
    root, arms = embodiment.body_index(embodiment.root_body), embodiment.arm_bodies
    for s in np.flatnonzero(collide):
        b = body_q[shape_body[s]]
        p = b[:3] + quat_rotate(b[3:], shape_xf[s, :3])
        xform = np.concatenate([p, np.array(wp.quat(*b[3:]) * wp.quat(*shape_xf[s, 3:]))])
        lo, hi = _shape_extent_z(int(shape_type[s]), shape_scale[s], xform)
        low, high = min(low, lo), max(high, hi)
        points = _shape_outline_xy(int(shape_type[s]), shape_scale[s], xform)
        if len(points):
            shapes.append(points - body_q[root, :2])
            heights.append((lo, hi))
        if embodiment.body_names[shape_body[s]] not in arms:
            outline.append(points)
    vertices = {}
    for v in embodiment.vertices:
        b = body_q[embodiment.body_index(v.body)]
        vertices[v.name] = b[:3] + quat_rotate(b[3:], np.array(v.offset))
    # the neutral root is at the origin, unturned (``add_to_builder`` with no xform)
    footprint = np.concatenate(outline) - body_q[root, :2]
    size = max(len(points) for points in shapes)
    shape_outlines = np.stack([np.concatenate([points, np.repeat(points[-1:], size - len(points), 0)]) for points in shapes])
    return NeutralPose(body_q, vertices, float(high), float(low), float(model.body_mass.numpy().sum()), footprint,
                       shape_outlines, np.asarray(heights, dtype=np.float64))
