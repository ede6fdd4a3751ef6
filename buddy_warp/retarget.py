"""The IK-retargeting baseline: a kinematic joint trajectory that puts an embodiment where the demonstrator is.

Per frame, damped least squares over Newton's forward kinematics places the embodiment's root and the
end effectors corresponded to the demonstrator's (:mod:`buddy_warp.correspondence`) at the
demonstrator's positions scaled by ``L_embodiment / L_human`` (about the world origin, so two agents
keep their scaled spacing), and turns the root to the demonstrator's pelvis orientation (humanoids:
full orientation; robots: heading only, kept upright). Jacobians are finite differences evaluated in
one batched ``newton.eval_fk`` call (one world per perturbed variable). Each frame starts from the
last; joints stay inside their limits; a weak pull to the neutral pose fixes joints the targets leave
free (the Go2's rear legs). The Stretch's root is planar (x, y, heading; its height and tilt stay
neutral) and its wheel angles are derived from the base motion (rolling without slip), so a player can
drive the wheels to follow it as best it can. The result is kinematic; the simulator tracks it.
"""

from __future__ import annotations

import functools
import math

import numpy as np

from buddy_warp import skeleton
from buddy_warp.clip import InteractionClip
from buddy_warp.correspondence import correspond
from buddy_warp.embodiments import ROOT_COORDS, Embodiment, get_embodiment, quat_rotate
from buddy_warp.errors import BuddyError

_FD_STEP = 1e-3  # rad or m: large against float32 FK noise, small against the joint curvature
_DAMPING = 1e-3
_NEUTRAL_PULL = 0.03  # weight of (neutral - q) rows against metres of end-effector error
_ROOT_WEIGHT = 3.0  # the root leads: a body that cannot reach every end effector still goes where the person goes
_ORIENTATION_WEIGHT = {"humanoid": 0.3, "child": 0.3, "go2ar": 0.3, "stretch": 0.05}


def body_scale(embodiment: Embodiment, positions: np.ndarray) -> float:
    """L_body / L_human: the factor that maps a demonstrator's positions [T, 22, 3] to the body's size."""
    return embodiment.morphology_length / human_morphology_length(positions)


def human_morphology_length(positions: np.ndarray) -> float:
    """L of a demonstrator: the SMPL rest pelvis height scaled by its bone lengths. positions [T, 22, 3]."""
    scale = np.median(skeleton.bone_lengths(positions).sum(-1)) / skeleton.rest_bone_lengths().sum()
    return float(skeleton.REST_OFFSETS[0, 2] * scale)


def pelvis_rotation(positions: np.ndarray) -> np.ndarray:
    """Root rotation [T, 3, 3] of a demonstrator relative to the rest T-pose, from hips and spine."""

    def frame(p: np.ndarray) -> np.ndarray:
        y = p[..., skeleton.JOINT_INDEX["l_hip"], :] - p[..., skeleton.JOINT_INDEX["r_hip"], :]
        y = y / np.linalg.norm(y, axis=-1, keepdims=True)
        up = p[..., skeleton.JOINT_INDEX["spine1"], :] - p[..., 0, :]
        x = np.cross(y, up)
        x = x / np.linalg.norm(x, axis=-1, keepdims=True)
        return np.stack([x, y, np.cross(x, y)], axis=-1)

    return frame(positions) @ frame(skeleton.rest_positions()).T


def _matrix_to_quat(m: np.ndarray) -> np.ndarray:
    """Rotation matrix [3, 3] -> quaternion (x, y, z, w)."""
    t = np.trace(m)
    if t > 0:
        s = math.sqrt(t + 1.0) * 2
        q = [(m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, 0.25 * s]
    else:
        i = int(np.argmax(np.diag(m)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = math.sqrt(1.0 + m[i, i] - m[j, j] - m[k, k]) * 2
        q = [0.0, 0.0, 0.0, (m[k, j] - m[j, k]) / s]
        q[i] = 0.25 * s
        q[j] = (m[j, i] + m[i, j]) / s
        q[k] = (m[k, i] + m[i, k]) / s
    q = np.array(q)
    return q / np.linalg.norm(q)


def _quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return np.array(
        [aw * bx + ax * bw + ay * bz - az * by, aw * by - ax * bz + ay * bw + az * bx,
         aw * bz + ax * by - ay * bx + az * bw, aw * bw - ax * bx - ay * by - az * bz]
    )  # fmt: skip


def _axis_angle_quat(v: np.ndarray) -> np.ndarray:
    angle = float(np.linalg.norm(v))
    if angle < 1e-12:
        return np.array([0.0, 0.0, 0.0, 1.0])
    return np.concatenate([np.sin(angle / 2) * v / angle, [np.cos(angle / 2)]])


def _rotation_error(target: np.ndarray, current: np.ndarray) -> np.ndarray:
    """Rotation vector [3] taking quaternion ``current`` to ``target`` (world frame)."""
    cx, cy, cz, cw = current
    d = _quat_mul(target, np.array([-cx, -cy, -cz, cw]))
    if d[3] < 0:
        d = -d
    s = np.linalg.norm(d[:3])
    return np.zeros(3) if s < 1e-12 else d[:3] / s * 2.0 * math.atan2(s, d[3])


class _IKModel:
    """A Newton model of one embodiment replicated once per IK variable plus once for the base pose."""

    def __init__(self, embodiment: Embodiment):
        import newton

        self.embodiment = embodiment
        self.planar = embodiment.name == "stretch"
        joints = embodiment.actuated_joints
        # Variables: root translation (3, or x, y), root rotation (3, or heading), position-driven joints.
        self.root_translation = [0, 1] if self.planar else [0, 1, 2]
        self.root_rotation = [2] if self.planar else [0, 1, 2]
        self.joint_vars = [i for i, j in enumerate(joints) if j.mode == "position"]
        self.n_vars = len(self.root_translation) + len(self.root_rotation) + len(self.joint_vars)
        agent = newton.ModelBuilder()
        embodiment.add_to_builder(agent)
        scene = newton.ModelBuilder()
        scene.replicate(agent, self.n_vars + 1)
        self.model = scene.finalize(device="cpu")
        self.state = self.model.state()
        self.lower = np.array([joints[i].lower for i in self.joint_vars])
        self.upper = np.array([joints[i].upper for i in self.joint_vars])

    def perturbed(self, q: np.ndarray) -> np.ndarray:
        """[n_vars + 1, coords] copies of q, copy 1 + k moved by the FD step along variable k."""
        qs = np.repeat(q[None], self.n_vars + 1, axis=0)
        row = 1
        for axis in self.root_translation:
            qs[row, axis] += _FD_STEP
            row += 1
        for axis in self.root_rotation:
            qs[row, 3:7] = _quat_mul(_axis_angle_quat(np.eye(3)[axis] * _FD_STEP), q[3:7])
            row += 1
        for i in self.joint_vars:
            qs[row, ROOT_COORDS + i] += _FD_STEP
            row += 1
        return qs

    def apply(self, q: np.ndarray, dx: np.ndarray) -> np.ndarray:
        """q moved by the variable step dx, joint limits respected."""
        q = q.copy()
        k = 0
        for axis in self.root_translation:
            q[axis] += dx[k]
            k += 1
        rot = np.zeros(3)
        for axis in self.root_rotation:
            rot[axis] = dx[k]
            k += 1
        q[3:7] = _quat_mul(_axis_angle_quat(rot), q[3:7])
        q[3:7] /= np.linalg.norm(q[3:7])
        idx = ROOT_COORDS + np.array(self.joint_vars, dtype=np.int64)
        q[idx] = np.clip(q[idx] + dx[k:], self.lower, self.upper)
        return q

    def body_poses(self, qs: np.ndarray) -> np.ndarray:
        """Forward kinematics of [n_vars + 1, coords] joint vectors -> body_q [n_vars + 1, bodies, 7]."""
        import newton
        import warp as wp

        joint_q = wp.array(qs.reshape(-1).astype(np.float32), dtype=float, device="cpu")
        newton.eval_fk(self.model, joint_q, self.model.joint_qd, self.state)
        return self.state.body_q.numpy().astype(np.float64).reshape(self.n_vars + 1, -1, 7)


@functools.lru_cache(maxsize=4)
def _ik_model(name: str) -> _IKModel:
    return _IKModel(get_embodiment(name))


def ik_retarget(
    clip: InteractionClip,
    person: int,
    embodiment: Embodiment | str,
    *,
    iterations: int = 4,
    first_iterations: int = 30,
    stride: int = 1,
) -> np.ndarray:
    """Joint coordinates [T, coords] (float32, Newton layout of one agent) that follow ``person`` of ``clip``.

    ``person``: 0 or 1. ``iterations``: damped-least-squares steps per frame, warm-started from the
    previous frame (``first_iterations`` for the first). ``stride``: solve every stride-th frame and
    interpolate linearly between (root quaternion normalised), for long clips.
    """
    if isinstance(embodiment, str):
        embodiment = get_embodiment(embodiment)
    if person not in (0, 1):
        raise BuddyError(f"person must be 0 or 1, got {person!r}")
    if stride < 1:
        raise BuddyError(f"stride must be >= 1, got {stride}")
    positions = np.asarray(clip.positions[:, person], dtype=np.float64)  # [T, 22, 3]
    ik = _ik_model(embodiment.name)
    corr = correspond(embodiment)
    scale = body_scale(embodiment, positions)

    # Targets: the root and each SMPL end effector, at the demonstrator's scaled positions.
    targets = [0] + [skeleton.JOINT_INDEX[e] for e in skeleton.END_EFFECTORS]
    target_pos = positions[:, targets] * scale  # [T, 6, 3]
    bodies = corr.body_index[targets]
    offsets = corr.offset[targets].astype(np.float64)
    point_weight = np.ones((len(targets), 3))
    point_weight[0] = _ROOT_WEIGHT
    if ik.planar:
        point_weight[0, 2] = 0.0  # a wheeled base stays on the floor: only its x, y follow the pelvis
    rotation = pelvis_rotation(positions)
    humanoid = embodiment.humanoid_scale is not None
    orientation_weight = _ORIENTATION_WEIGHT[embodiment.name]
    neutral = embodiment.neutral_joint_q.copy()
    joint_idx = ROOT_COORDS + np.array(ik.joint_vars, dtype=np.int64)
    n_root = len(ik.root_translation) + len(ik.root_rotation)

    def root_target(t: int) -> np.ndarray:
        m = rotation[t]
        if not humanoid:
            yaw = math.atan2(m[1, 0], m[0, 0])
            m = np.array([[math.cos(yaw), -math.sin(yaw), 0.0], [math.sin(yaw), math.cos(yaw), 0.0], [0.0, 0.0, 1.0]])
        return _matrix_to_quat(m)

    def residual(body_q: np.ndarray, t: int, q_target: np.ndarray) -> np.ndarray:
        """[..., rows] weighted residual of every copy: points, root orientation, neutral pull."""
        b = body_q[:, bodies]  # [copies, 6, 7]
        points = b[..., :3] + quat_rotate(b[..., 3:], offsets)
        rows = [(point_weight * (target_pos[t][None] - points)).reshape(len(body_q), -1)]
        rows.append(orientation_weight * np.stack([_rotation_error(q_target, bq[3:7]) for bq in body_q[:, 0]]))
        return np.concatenate(rows, axis=1)

    solve_frames = list(range(0, len(positions), stride))
    if solve_frames[-1] != len(positions) - 1:
        solve_frames.append(len(positions) - 1)
    q = neutral.copy()
    q[:2] = target_pos[0, 0, :2]
    if not ik.planar:
        q[2] = target_pos[0, 0, 2]
    q[3:7] = root_target(0)
    solved = {}
    for n, t in enumerate(solve_frames):
        q_target = root_target(t)
        for _ in range(first_iterations if n == 0 else iterations):
            body_q = ik.body_poses(ik.perturbed(q))
            res = residual(body_q, t, q_target)
            jac = (res[0][None] - res[1:]) / _FD_STEP  # d(target - point)/dx = -d point/dx, so J = -dres/dx
            r = res[0]
            pull = np.zeros(ik.n_vars)
            pull[n_root:] = neutral[joint_idx] - q[joint_idx]
            lhs = jac @ jac.T + (_DAMPING + _NEUTRAL_PULL**2) * np.eye(ik.n_vars)
            lhs[:n_root, :n_root] -= _NEUTRAL_PULL**2 * np.eye(n_root)  # the root is not pulled
            rhs = jac @ r + _NEUTRAL_PULL**2 * pull
            q = ik.apply(q, np.linalg.solve(lhs, rhs))
        solved[t] = q.copy()

    out = np.empty((len(positions), embodiment.coord_count))
    for a, b in zip(solve_frames[:-1], solve_frames[1:]):
        for t in range(a, b):
            w = (t - a) / (b - a)
            qa, qb = solved[a], solved[b]
            out[t] = (1 - w) * qa + w * qb
            if np.dot(qa[3:7], qb[3:7]) < 0:
                out[t, 3:7] = (1 - w) * qa[3:7] - w * qb[3:7]
            out[t, 3:7] /= np.linalg.norm(out[t, 3:7])
    out[solve_frames[-1]] = solved[solve_frames[-1]]
    if ik.planar:
        _fill_wheel_angles(out, embodiment)
    return out.astype(np.float32)


def _fill_wheel_angles(joint_q: np.ndarray, embodiment: Embodiment) -> None:
    """Wheel coordinates of a planar base trajectory, rolling without slip (in place). joint_q [T, coords]."""
    names = [j.name for j in embodiment.actuated_joints]
    left, right = ROOT_COORDS + names.index("left_wheel"), ROOT_COORDS + names.index("right_wheel")
    radius, half_track = 0.0508, 0.17035  # wheel radius and half the wheel separation (assets/stretch.xml)
    q = joint_q[:, 3:7]
    yaw = np.unwrap(np.arctan2(2 * (q[:, 3] * q[:, 2] + q[:, 0] * q[:, 1]), 1 - 2 * (q[:, 1] ** 2 + q[:, 2] ** 2)))
    step = np.diff(joint_q[:, :2], axis=0)
    forward = step[:, 0] * np.cos(yaw[:-1]) + step[:, 1] * np.sin(yaw[:-1])
    turn = np.diff(yaw)
    joint_q[:, left] = np.concatenate([[0.0], np.cumsum((forward - turn * half_track) / radius)])
    joint_q[:, right] = np.concatenate([[0.0], np.cumsum((forward + turn * half_track) / radius)])
