"""The IK-retargeting baseline: a kinematic joint trajectory that puts an embodiment where the demonstrator is.

Newton's batched Levenberg-Marquardt IK (``newton.ik``, analytic Jacobians) places the embodiment's
root and the end effectors corresponded to the demonstrator's (``buddy_warp.embodiments.correspond``)
at the demonstrator's positions scaled by ``L_embodiment / L_human`` (about the world origin, so two
agents keep their scaled spacing), and turns the root to the demonstrator's pelvis orientation
(humanoids: full orientation; robots: heading only, at a per-body weight). The root leads (its
position weighs more than an end effector's); joint limits are a penalty during the solve and a
clip after it; a weak pull to the neutral pose fixes joints the targets leave free (the Go2's rear
legs). Frames are independent problems solved together: key frames first from the neutral pose,
then every frame from the key frames' interpolation, so a clip costs a few batched solves. The
Stretch's root stays planar (a penalty on its height and tilt, then projected to x, y, heading) and
its wheel angles are derived from the base motion (rolling without slip), so a player can drive
the wheels to follow it as best it can. The result is kinematic; the simulator tracks it.
``separate_pair`` moves two retargeted roots apart where the scaled spacing would put the bodies
inside each other (the IK baseline and the environment's resets both use it).
How it measures against a finite-difference solver of the project's own: ``docs/retarget.md``.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import newton
import newton.ik
import numpy as np
import torch
import warp as wp

from buddy_warp import skeleton
from buddy_warp.clip import InteractionClip
from buddy_warp.embodiments import ROOT_COORDS, Embodiment, correspond, get_embodiment
from buddy_warp.errors import BuddyError
from buddy_warp.quat import matrix_to_quat, quat_rotate, yaw_of, yaw_quat

_NEUTRAL_PULL = 0.03  # weight of (neutral - q) rows against metres of end-effector error
_ROOT_WEIGHT = 3.0  # the root leads: a body that cannot reach every end effector still goes where the person goes
_TARGET_NAMES = ("pelvis", *skeleton.END_EFFECTORS)  # the root, then the end effectors
_ORIENTATION_WEIGHT = {"humanoid": 0.3, "child": 0.3, "go2ar": 0.3, "stretch": 0.05}
_LIMIT_WEIGHT = 10.0  # per rad beyond a limit: steep against the pull, soft enough for LM to step back
_BATCH = 32  # frames solved together: small enough that padding the last batch costs little
_PLANAR_WEIGHT = 30.0  # per m of base height and per unit of tilt: a wheeled base stays on the floor


def body_scale(embodiment: Embodiment, positions: np.ndarray) -> float:
    """L_body / L_human: the factor that maps a demonstrator's positions [T, 22, 3] to the body's size."""
    return embodiment.morphology_length / human_morphology_length(positions)


#: Gap (m) that ``separate_pair`` leaves between two bodies' footprints.
CLEARANCE = 0.03


def standing_distance(
    u: torch.Tensor, yaw: torch.Tensor, footprints: tuple[torch.Tensor, torch.Tensor], clearance: float = CLEARANCE
) -> torch.Tensor:
    """The closest two agents' roots can stand along the unit direction ``u`` [..., 2] (from agent 0
    to agent 1) with ``clearance`` between their footprints (``NeutralPose.footprint``, [P, 2] each,
    in the root's heading frame), the roots facing ``yaw`` [..., 2]: how far agent 0's footprint
    reaches along ``u`` plus how far agent 1's reaches back. [...]"""

    def reach(a: int, direction: torch.Tensor) -> torch.Tensor:
        local = _heading_frame(direction, yaw[..., a])
        return (local @ footprints[a].to(local).T).amax(-1)

    return reach(0, u) + reach(1, -u) + clearance


def _heading_frame(direction: torch.Tensor, yaw: torch.Tensor) -> torch.Tensor:
    c, s = torch.cos(yaw), torch.sin(yaw)
    return torch.stack([c * direction[..., 0] + s * direction[..., 1], -s * direction[..., 0] + c * direction[..., 1]], -1)


def clearing_distance(
    u: torch.Tensor,
    yaw: torch.Tensor,
    shapes: tuple[tuple[torch.Tensor, torch.Tensor], tuple[torch.Tensor, torch.Tensor]],
    clearance: float = CLEARANCE,
) -> torch.Tensor:
    """The closest two agents' roots can stand along ``u`` [..., 2] (agent 0 to agent 1), facing
    ``yaw`` [..., 2], with no collision shape of one within ``clearance`` of one of the other.
    ``shapes``: per agent (outlines [S, P, 2], heights [S, 2]): ``NeutralPose.shape_outlines`` and
    ``shape_heights``, the pose the agents hold. Two shapes whose heights lie more than ``clearance``
    apart pass over each other; any other two are parted along ``u``, which leaves a slab of
    ``clearance`` between them. [...]"""
    (outline0, height0), (outline1, height1) = shapes
    reach0 = torch.einsum("...d,spd->...sp", _heading_frame(u, yaw[..., 0]), outline0.to(u)).amax(-1)  # [..., S0]
    reach1 = torch.einsum("...d,spd->...sp", _heading_frame(-u, yaw[..., 1]), outline1.to(u)).amax(-1)  # [..., S1]
    h0, h1 = height0.to(u), height1.to(u)
    level = (h0[:, None, 0] < h1[None, :, 1] + clearance) & (h1[None, :, 0] < h0[:, None, 1] + clearance)  # [S0, S1]
    need = reach0[..., :, None] + reach1[..., None, :] + clearance
    return need.masked_fill(~level, -torch.inf).flatten(-2).amax(-1)


def separate_pair(
    xy: torch.Tensor,
    yaw: torch.Tensor,
    footprints: tuple[torch.Tensor, torch.Tensor],
    clearance: float = CLEARANCE,
    shapes: tuple[tuple[torch.Tensor, torch.Tensor], tuple[torch.Tensor, torch.Tensor]] | None = None,
) -> torch.Tensor:
    """Root positions of two agents moved apart, each half the way, along the line between them,
    until they are ``standing_distance`` apart along it.

    Scaling two demonstrators' spacing by a body's L places a body longer than it is tall inside its
    partner (two go2ar face to face stand 0.2-0.5 m apart, for bodies 0.7 m long): the simulation
    would start them interpenetrating. ``xy`` [..., 2, 2] (agent, x y), ``yaw`` [..., 2]: the roots'
    headings. Pairs already that far apart are returned unchanged. Coincident roots separate along
    agent 0's heading. With ``shapes`` (``clearing_distance``'s) the pair is also parted until no
    shape of one, arms included, lies within ``clearance`` of the other's in the pose they hold."""
    d = xy[..., 1, :] - xy[..., 0, :]
    dist = torch.linalg.vector_norm(d, dim=-1)
    forward = torch.stack([torch.cos(yaw[..., 0]), torch.sin(yaw[..., 0])], -1)
    u = torch.where((dist > 1e-6)[..., None], d / dist.clamp_min(1e-6)[..., None], forward)
    need = standing_distance(u, yaw, footprints, clearance)
    if shapes is not None:
        need = torch.maximum(need, clearing_distance(u, yaw, shapes, clearance))
    push = (need - dist).clamp_min(0.0)
    return xy + torch.stack([-0.5 * push[..., None] * u, 0.5 * push[..., None] * u], -2)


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


@dataclass(frozen=True)
class RetargetTargets:
    """What the retargeting aims at for one demonstrator: ``points`` [T, 6, 3] (the root, then
    ``skeleton.END_EFFECTORS``) at the demonstrator's positions scaled by ``body_scale``, placed on
    the body's points ``bodies`` [6] (body index within one agent) + ``offsets`` [6, 3] (body frame);
    ``root_rotation`` [T, 4] (x, y, z, w): the pelvis orientation (robots: its heading only). A
    wheeled base's root point keeps its neutral height."""

    names: tuple[str, ...]
    points: np.ndarray
    bodies: np.ndarray
    offsets: np.ndarray
    root_rotation: np.ndarray


def retarget_targets(clip: InteractionClip, person: int, embodiment: Embodiment | str) -> RetargetTargets:
    """The :class:`RetargetTargets` of ``person`` (0 or 1) of ``clip`` for ``embodiment``."""
    if isinstance(embodiment, str):
        embodiment = get_embodiment(embodiment)
    if person not in (0, 1):
        raise BuddyError(f"person must be 0 or 1, got {person!r}")
    positions = np.asarray(clip.positions[:, person], dtype=np.float64)  # [T, 22, 3]
    corr = correspond(embodiment)
    joints = [skeleton.JOINT_INDEX[n] for n in _TARGET_NAMES]
    points = positions[:, joints] * body_scale(embodiment, positions)
    offsets = corr.offset[joints].astype(np.float64)
    rotation = pelvis_rotation(positions)
    if embodiment.humanoid_scale is not None:
        root_rotation = np.stack([matrix_to_quat(m) for m in rotation])
    else:
        root_rotation = yaw_quat(np.arctan2(rotation[:, 1, 0], rotation[:, 0, 0]))
    if _planar(embodiment):
        neutral = embodiment.neutral_joint_q
        points[:, 0, 2] = neutral[2] + quat_rotate(neutral[3:7], offsets[0])[2]
    return RetargetTargets(_TARGET_NAMES, points, corr.body_index[joints].copy(), offsets, root_rotation)


def _planar(embodiment: Embodiment) -> bool:
    return embodiment.name == "stretch"

@wp.kernel
def _neutral_residuals(
    joint_q: wp.array2d(dtype=float),  # [batch, coords]
    neutral: wp.array(dtype=float),  # [joints] hinge coordinates after the free root
    weight: float,
    start_idx: int,
    residuals: wp.array2d(dtype=float),  # [batch, residuals]
):
    row, k = wp.tid()
    residuals[row, start_idx + k] = weight * (neutral[k] - joint_q[row, 7 + k])


@wp.kernel
def _neutral_jacobian(
    weight: float,
    start_idx: int,
    jacobian: wp.array3d(dtype=float),  # [batch, residuals, dofs]
):
    row, k = wp.tid()
    jacobian[row, start_idx + k, 6 + k] = -weight


class _NeutralPull(newton.ik.IKObjective):
    """Rows weight * (neutral - q) of every hinge after the free root (one coordinate = one dof)."""

    def __init__(self, neutral: np.ndarray, weight: float):
        super().__init__()
        self.neutral_np = np.asarray(neutral, dtype=np.float32)
        self.weight = weight

    def bind_device(self, device) -> None:
        super().bind_device(device)
        self.neutral = wp.array(self.neutral_np, dtype=float, device=device)

    def residual_dim(self) -> int:
        return len(self.neutral_np)

    def supports_analytic(self) -> bool:
        return True

    def compute_residuals(self, body_q, joint_q, model, residuals, start_idx, problem_idx) -> None:
        wp.launch(
            _neutral_residuals,
            dim=(joint_q.shape[0], self.residual_dim()),
            inputs=[joint_q, self.neutral, self.weight, start_idx],
            outputs=[residuals],
            device=self.device,
        )

    def compute_jacobian_analytic(self, body_q, joint_q, model, jacobian, joint_S_s, start_idx) -> None:
        wp.launch(
            _neutral_jacobian,
            dim=(joint_q.shape[0], self.residual_dim()),
            inputs=[self.weight, start_idx],
            outputs=[jacobian],
            device=self.device,
        )


@wp.kernel
def _planar_residuals(
    body_q: wp.array2d(dtype=wp.transform),  # [batch, bodies]; body 0 is the root
    height: float,
    weight: float,
    start_idx: int,
    residuals: wp.array2d(dtype=float),
):
    row = wp.tid()
    root = body_q[row, 0]
    up = wp.quat_rotate(wp.transform_get_rotation(root), wp.vec3(0.0, 0.0, 1.0))
    residuals[row, start_idx + 0] = weight * (height - wp.transform_get_translation(root)[2])
    residuals[row, start_idx + 1] = -weight * up[0]
    residuals[row, start_idx + 2] = -weight * up[1]


@wp.kernel
def _planar_jacobian(
    body_q: wp.array2d(dtype=wp.transform),
    joint_S_s: wp.array2d(dtype=wp.spatial_vector),  # [batch, dofs]: (velocity at the origin, angular)
    weight: float,
    start_idx: int,
    jacobian: wp.array3d(dtype=float),
):
    row, dof = wp.tid()  # the free root's six dofs
    root = body_q[row, 0]
    p = wp.transform_get_translation(root)
    up = wp.quat_rotate(wp.transform_get_rotation(root), wp.vec3(0.0, 0.0, 1.0))
    s = joint_S_s[row, dof]
    omega = wp.vec3(s[3], s[4], s[5])
    dp = wp.vec3(s[0], s[1], s[2]) + wp.cross(omega, p)
    dup = wp.cross(omega, up)
    jacobian[row, start_idx + 0, dof] = -weight * dp[2]
    jacobian[row, start_idx + 1, dof] = -weight * dup[0]
    jacobian[row, start_idx + 2, dof] = -weight * dup[1]


class _PlanarRoot(newton.ik.IKObjective):
    """A wheeled base on the floor: rows for its root height and the tilt of its up axis."""

    def __init__(self, height: float, weight: float):
        super().__init__()
        self.height = height
        self.weight = weight

    def residual_dim(self) -> int:
        return 3

    def supports_analytic(self) -> bool:
        return True

    def compute_residuals(self, body_q, joint_q, model, residuals, start_idx, problem_idx) -> None:
        wp.launch(
            _planar_residuals,
            dim=body_q.shape[0],
            inputs=[body_q, self.height, self.weight, start_idx],
            outputs=[residuals],
            device=self.device,
        )

    def compute_jacobian_analytic(self, body_q, joint_q, model, jacobian, joint_S_s, start_idx) -> None:
        wp.launch(
            _planar_jacobian,
            dim=(body_q.shape[0], 6),
            inputs=[body_q, joint_S_s, self.weight, start_idx],
            outputs=[jacobian],
            device=self.device,
        )


class _NewtonRetarget:
    """``newton.ik`` problems for one embodiment: a fixed batch of ``_BATCH`` frames, one problem a
    frame, so memory stays bounded and one solver serves clips of any length."""

    def __init__(self, embodiment: Embodiment):
        frames = _BATCH
        builder = newton.ModelBuilder()
        embodiment.add_to_builder(builder)
        self.model = builder.finalize(device="cpu")
        corr = correspond(embodiment)
        joints = [skeleton.JOINT_INDEX[n] for n in _TARGET_NAMES]
        self.point_targets = [wp.zeros(frames, dtype=wp.vec3, device="cpu") for _ in joints]
        self.rotation_target = wp.zeros(frames, dtype=wp.vec4, device="cpu")
        objectives = [
            newton.ik.IKObjectivePosition(
                int(corr.body_index[j]), wp.vec3(*corr.offset[j]), target, weight=_ROOT_WEIGHT if k == 0 else 1.0
            )
            for k, (j, target) in enumerate(zip(joints, self.point_targets))
        ]
        objectives.append(
            newton.ik.IKObjectiveRotation(
                int(corr.body_index[0]), wp.quat_identity(), self.rotation_target,
                weight=_ORIENTATION_WEIGHT[embodiment.name],
            )
        )  # fmt: skip
        objectives.append(
            newton.ik.IKObjectiveJointLimit(self.model.joint_limit_lower, self.model.joint_limit_upper, _LIMIT_WEIGHT)
        )
        objectives.append(_NeutralPull(embodiment.neutral_joint_q[ROOT_COORDS:], _NEUTRAL_PULL))
        if _planar(embodiment):
            objectives.append(_PlanarRoot(float(embodiment.neutral_root_height), _PLANAR_WEIGHT))
        self.solver = newton.ik.IKSolver(self.model, frames, objectives, jacobian_mode=newton.ik.IKJacobianType.ANALYTIC)
        self.joint_q = wp.zeros((frames, self.model.joint_coord_count), dtype=float, device="cpu")

    def solve(self, targets: RetargetTargets, seed: np.ndarray, iterations: int) -> np.ndarray:
        """Joint coordinates [T, coords] that reach ``targets`` (T frames) from the seed [T, coords]."""
        out = np.empty(seed.shape)
        for start in range(0, len(seed), _BATCH):
            # the last batch is filled up with its final frame
            rows = np.minimum(np.arange(start, start + _BATCH), len(seed) - 1)
            for k, target in enumerate(self.point_targets):
                target.assign(targets.points[rows, k].astype(np.float32))
            self.rotation_target.assign(targets.root_rotation[rows].astype(np.float32))
            self.joint_q.assign(seed[rows].astype(np.float32))
            self.solver.step(self.joint_q, self.joint_q, iterations=iterations)
            n = min(_BATCH, len(seed) - start)
            out[start : start + n] = self.joint_q.numpy()[:n]
        return out


@functools.lru_cache(maxsize=4)
def _newton_retarget(name: str) -> _NewtonRetarget:
    return _NewtonRetarget(get_embodiment(name))


def _neutral_seed(targets: RetargetTargets, embodiment: Embodiment) -> np.ndarray:
    """[T, coords]: the neutral pose with its root point on the root target, turned to the root rotation."""
    seed = np.repeat(embodiment.neutral_joint_q[None], len(targets.points), axis=0)
    seed[:, 3:7] = targets.root_rotation
    seed[:, :3] = targets.points[:, 0] - quat_rotate(targets.root_rotation, targets.offsets[0])
    return seed


def _interpolate(keys: np.ndarray, key_q: np.ndarray, frames: int) -> np.ndarray:
    """Joint coordinates [frames, coords] linear between key frames ``keys`` [K] of key_q [K, coords]
    (root quaternions sign-aligned first, then normalised)."""
    key_q = key_q.copy()
    for k in range(1, len(key_q)):
        if np.dot(key_q[k, 3:7], key_q[k - 1, 3:7]) < 0:
            key_q[k, 3:7] *= -1.0
    t = np.arange(frames)
    q = np.stack([np.interp(t, keys, key_q[:, c]) for c in range(key_q.shape[1])], axis=-1)
    q[:, 3:7] /= np.linalg.norm(q[:, 3:7], axis=-1, keepdims=True)
    return q


def ik_retarget(
    clip: InteractionClip,
    person: int,
    embodiment: Embodiment | str,
    *,
    iterations: int = 15,
    first_iterations: int = 60,
    stride: int = 8,
) -> np.ndarray:
    """Joint coordinates [T, coords] (float32, Newton layout of one agent: free root x, y, z, qx, qy,
    qz, qw, then the hinges) that follow ``person`` (0 or 1) of ``clip``.

    Every ``stride``-th frame (and the last) is solved first, ``first_iterations`` LM iterations from
    the neutral pose; their linear interpolation seeds every frame, refined by ``iterations`` more.
    """
    if isinstance(embodiment, str):
        embodiment = get_embodiment(embodiment)
    if stride < 1:
        raise BuddyError(f"stride must be >= 1, got {stride}")
    if iterations < 0 or first_iterations < 1:
        raise BuddyError(f"iterations must be >= 0 and first_iterations >= 1, got {iterations}, {first_iterations}")
    targets = retarget_targets(clip, person, embodiment)
    frames = len(targets.points)
    keys = np.unique(np.r_[np.arange(0, frames, stride), frames - 1])
    key_targets = RetargetTargets(
        targets.names, targets.points[keys], targets.bodies, targets.offsets, targets.root_rotation[keys]
    )
    key_q = _newton_retarget(embodiment.name).solve(
        key_targets, _neutral_seed(key_targets, embodiment), first_iterations
    )
    q = _interpolate(keys, key_q, frames)
    if iterations and len(keys) < frames:
        q = _newton_retarget(embodiment.name).solve(targets, q, iterations)
    joints = embodiment.actuated_joints
    q[:, ROOT_COORDS:] = np.clip(q[:, ROOT_COORDS:], [j.lower for j in joints], [j.upper for j in joints])
    q[:, 3:7] /= np.linalg.norm(q[:, 3:7], axis=-1, keepdims=True)
    if _planar(embodiment):
        q[:, 2] = embodiment.neutral_root_height
        q[:, 3:7] = yaw_quat(yaw_of(q[:, 3:7]))
        fill_wheel_angles(q, embodiment)
    return q.astype(np.float32)


def fill_wheel_angles(joint_q: np.ndarray, embodiment: Embodiment) -> None:
    """Wheel coordinates of a wheeled base's trajectory, rolling without slip (in place; a body
    without wheels is left as it is). joint_q [T, coords]."""
    if not _planar(embodiment):
        return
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
