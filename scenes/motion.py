"""Building blocks of the procedural demonstrations: timing curves, a stepping gait, two-bone IK.

A person's motion is built in two stages. ``build_trunk`` turns a root path (xy, heading), a crouch
curve and torso angles into planted footsteps, leg IK, a pelvis height the legs can reach, and the
world rotations of the spine, neck and collars. ``finish_pose`` then solves both arms toward hand
targets (which may depend on the partner's trunk) and runs ``forward_kinematics`` on the local
rotations, so every bone keeps its rest length exactly. All arrays are per frame: [T, ...].
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from buddy_warp.skeleton import JOINT_INDEX, NUM_JOINTS, PARENTS, REST_OFFSETS, forward_kinematics

FPS = 30.0
LEFT, RIGHT = 0, 1
#: +1 for the left side (+Y in the body frame), -1 for the right.
SIDE_SIGN = (1.0, -1.0)
#: Height of the toe joint above the floor while its foot is planted, metres.
TOE_CLEARANCE = 0.008

_J = JOINT_INDEX
_LEG = ((_J["l_hip"], _J["l_knee"], _J["l_ankle"], _J["l_foot"]), (_J["r_hip"], _J["r_knee"], _J["r_ankle"], _J["r_foot"]))
_ARM = ((_J["l_collar"], _J["l_shoulder"], _J["l_elbow"], _J["l_wrist"]), (_J["r_collar"], _J["r_shoulder"], _J["r_elbow"], _J["r_wrist"]))
_SPINE = (_J["spine1"], _J["spine2"], _J["spine3"])


# ----------------------------------------------------------------------------- timing curves


def minimum_jerk(u: np.ndarray) -> np.ndarray:
    """The minimum-jerk profile 10u^3 - 15u^4 + 6u^5 on [0, 1], clamped outside."""
    u = np.clip(u, 0.0, 1.0)
    return u**3 * (10.0 - 15.0 * u + 6.0 * u * u)


def ramp(t: np.ndarray, t0: float, t1: float) -> np.ndarray:
    """0 before ``t0``, 1 after ``t1``, a minimum-jerk rise between."""
    return minimum_jerk((np.asarray(t) - t0) / max(t1 - t0, 1e-9))


def pulse(t: np.ndarray, t0: float, rise: float, hold: float, fall: float) -> np.ndarray:
    """0 -> 1 over ``rise`` from ``t0``, hold 1 for ``hold``, back to 0 over ``fall``."""
    return ramp(t, t0, t0 + rise) * (1.0 - ramp(t, t0 + rise + hold, t0 + rise + hold + fall))


def bump(u: np.ndarray) -> np.ndarray:
    """A smooth 0 -> 1 -> 0 bump on [0, 1] with zero slope at both ends: 64 u^3 (1-u)^3."""
    u = np.clip(u, 0.0, 1.0)
    return 64.0 * u**3 * (1.0 - u) ** 3


def smooth_noise(rng: np.random.Generator, t: np.ndarray, amplitude: float, period: float) -> np.ndarray:
    """A smooth random curve [T]: a sum of three sines near ``period`` with random phases."""
    out = np.zeros_like(t)
    for k in range(3):
        f = (1.0 + 0.6 * k) / period * rng.uniform(0.8, 1.25)
        out += np.sin(2 * np.pi * f * t + rng.uniform(0, 2 * np.pi)) / (k + 1.0)
    return amplitude * out / 1.83


# ----------------------------------------------------------------------------- rotations


def rot_z(angle: np.ndarray) -> np.ndarray:
    """Rotations about +Z: [...] -> [..., 3, 3]."""
    c, s = np.cos(angle), np.sin(angle)
    z, o = np.zeros_like(c), np.ones_like(c)
    return np.stack([c, -s, z, s, c, z, z, z, o], axis=-1).reshape(np.shape(c) + (3, 3))


def rot_y(angle: np.ndarray) -> np.ndarray:
    """Rotations about +Y (positive tips +Z toward +X: a forward lean)."""
    c, s = np.cos(angle), np.sin(angle)
    z, o = np.zeros_like(c), np.ones_like(c)
    return np.stack([c, z, s, z, o, z, -s, z, c], axis=-1).reshape(np.shape(c) + (3, 3))


def rot_x(angle: np.ndarray) -> np.ndarray:
    """Rotations about +X (positive tips +Z toward -Y: a lean to the right)."""
    c, s = np.cos(angle), np.sin(angle)
    z, o = np.zeros_like(c), np.ones_like(c)
    return np.stack([o, z, z, z, c, -s, z, s, c], axis=-1).reshape(np.shape(c) + (3, 3))


def _normalize(v: np.ndarray) -> np.ndarray:
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-12)


def _frame(direction: np.ndarray, secondary: np.ndarray) -> np.ndarray:
    """Orthonormal frame [..., 3, 3] with columns (direction, secondary made orthogonal, their cross)."""
    d = _normalize(direction)
    s = _normalize(secondary - np.sum(secondary * d, axis=-1, keepdims=True) * d)
    return np.stack([d, s, np.cross(d, s)], axis=-1)


def aim(rest_dir: np.ndarray, target_dir: np.ndarray, rest_secondary: np.ndarray, target_secondary: np.ndarray) -> np.ndarray:
    """The rotation [..., 3, 3] that maps ``rest_dir`` exactly onto ``target_dir`` and turns
    ``rest_secondary`` toward ``target_secondary`` about it."""
    rest = _frame(np.broadcast_to(rest_dir, np.shape(target_dir)), np.broadcast_to(rest_secondary, np.shape(target_dir)))
    return _frame(target_dir, target_secondary) @ np.swapaxes(rest, -1, -2)


def _apply(rot: np.ndarray, v: np.ndarray) -> np.ndarray:
    return np.einsum("...ij,...j->...i", rot, v)


def two_bone_ik(root: np.ndarray, target: np.ndarray, upper: float, lower: float, pole: np.ndarray, max_reach: float = 0.97):
    """Analytic two-bone IK. root, target, pole: [T, 3] (pole: the direction the middle joint bends to).

    The reach is clamped to [0.3, max_reach] of the chain length so the solution stays exact and
    well conditioned. Returns (middle joint [T, 3], reached end [T, 3], bend direction [T, 3]).
    """
    offset = target - root
    dist = np.linalg.norm(offset, axis=-1, keepdims=True)
    e = offset / np.maximum(dist, 1e-9)
    d = np.clip(dist, 0.3 * (upper + lower), max_reach * (upper + lower))
    cos_a = np.clip((upper**2 + d**2 - lower**2) / (2 * upper * d), -1.0, 1.0)
    n = _normalize(pole - np.sum(pole * e, axis=-1, keepdims=True) * e)
    middle = root + upper * (cos_a * e + np.sqrt(1 - cos_a**2) * n)
    return middle, root + d * e, n


def box_smooth(x: np.ndarray, width: int) -> np.ndarray:
    """Moving average over ``width`` frames along axis 0, edges padded with the end values."""
    if width <= 1:
        return x.copy()
    pad = width // 2
    xp = np.concatenate([np.repeat(x[:1], pad, 0), x, np.repeat(x[-1:], width - 1 - pad, 0)], axis=0)
    c = np.cumsum(np.concatenate([np.zeros_like(x[:1]), xp], axis=0), axis=0)
    return (c[width:] - c[:-width]) / width


def unwrap_toward(angle: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """``angle`` shifted by multiples of 2 pi to lie within pi of ``reference``."""
    return reference + (angle - reference + np.pi) % (2 * np.pi) - np.pi


# ----------------------------------------------------------------------------- bodies and gait


@dataclass(frozen=True)
class Body:
    """One person's proportions: the rest offsets scaled uniformly by ``scale``."""

    scale: float

    @property
    def offsets(self) -> np.ndarray:
        return REST_OFFSETS * self.scale

    def length(self, joint: int) -> float:
        """Length of the bone ending at ``joint``."""
        return float(np.linalg.norm(self.offsets[joint]))

    @property
    def arm_reach(self) -> float:
        return self.length(_J["r_elbow"]) + self.length(_J["r_wrist"])


@dataclass(frozen=True)
class Stance:
    """How a person stands and steps. Distances are for scale 1 (multiplied by the body scale)."""

    width: float = 0.10  # lateral distance of each ankle from the root line
    forward: tuple[float, float] = (-0.03, -0.03)  # ankle ahead of the root (left, right): a stagger
    toe_out: float = 0.12  # rad, each foot turned outward
    step_time: float = 0.45  # seconds between step starts
    swing_time: float = 0.36
    lift: float = 0.07
    threshold: float = 0.035  # a foot steps once its home is this far away (metres)
    yaw_threshold: float = 0.18  # ... or turned this much (rad)
    knee_bend: float = 0.02  # standing pelvis drop that keeps the knees soft


@dataclass
class Feet:
    """Planned feet: ankle positions [T, 2, 3], foot headings [T, 2], and the swing events."""

    ankle: np.ndarray
    yaw: np.ndarray
    steps: list[tuple[int, float, float]]  # (foot, lift-off time, touch-down time)


def _interp_path(t: np.ndarray, times: np.ndarray, values: np.ndarray) -> np.ndarray:
    return np.stack([np.interp(t, times, values[:, k]) for k in range(values.shape[1])], axis=-1)


def plan_feet(t: np.ndarray, root_xy: np.ndarray, yaw: np.ndarray, body: Body, stance: Stance) -> Feet:
    """A stepping gait that follows the root: feet stay planted until their home (the stance spot
    under the moving root) drifts away, then swing there, alternating left and right.

    t: [T] seconds, root_xy: [T, 2], yaw: [T] (unwrapped). Returns ``Feet``.
    """
    s = body.scale
    path = np.concatenate([root_xy, yaw[:, None]], axis=1)
    ankle_z = -body.offsets[_J["l_foot"], 2] + TOE_CLEARANCE

    def home(foot: int, when: float) -> tuple[np.ndarray, float]:
        x, y, th = _interp_path(np.array([min(max(when, t[0]), t[-1])]), t, path)[0]
        local = np.array([stance.forward[foot] * s, SIDE_SIGN[foot] * stance.width * s])
        c, si = np.cos(th), np.sin(th)
        return np.array([x + c * local[0] - si * local[1], y + si * local[0] + c * local[1]]), th + SIDE_SIGN[foot] * stance.toe_out

    planted = [home(f, t[0]) for f in (LEFT, RIGHT)]
    events: list[tuple[int, float, float, np.ndarray, np.ndarray, float, float]] = []
    lead = stance.step_time - stance.swing_time / 2
    last = RIGHT
    when = t[0] + 0.1
    while when + stance.swing_time <= t[-1]:
        land = when + stance.swing_time
        errors, targets = [], []
        for f in (LEFT, RIGHT):
            xy, th = home(f, land + lead)
            th = unwrap_toward(th, planted[f][1])
            targets.append((xy, th))
            errors.append(max(np.linalg.norm(xy - planted[f][0]) / (stance.threshold * s), abs(th - planted[f][1]) / stance.yaw_threshold))
        order = (1 - last, last)
        foot = next((f for f in order if errors[f] > 1.0), None)
        if foot is not None:
            xy, th = targets[foot]
            events.append((foot, when, land, planted[foot][0], xy, planted[foot][1], th))
            planted[foot] = (xy, th)
            last = foot
        when += stance.step_time

    ankle = np.zeros((len(t), 2, 3))
    foot_yaw = np.zeros((len(t), 2))
    for f in (LEFT, RIGHT):
        xy0, th0 = home(f, t[0])
        ankle[:, f, :2] = xy0
        foot_yaw[:, f] = th0
    ankle[:, :, 2] = ankle_z
    for foot, t0, t1, p0, p1, th0, th1 in events:
        u = (t - t0) / (t1 - t0)
        swing = (u > 0) & (u < 1)
        # Lift first, travel in the middle, set down last: the toe never slides on the floor.
        travel = minimum_jerk((u[swing] - 0.15) / 0.7)[:, None]
        ankle[swing, foot, :2] = p0 + (p1 - p0) * travel
        ankle[swing, foot, 2] = ankle_z + stance.lift * s * bump(u[swing])
        foot_yaw[swing, foot] = th0 + (th1 - th0) * travel[:, 0]
        after = u >= 1
        ankle[after, foot, :2] = p1
        foot_yaw[after, foot] = th1
    return Feet(ankle=ankle, yaw=foot_yaw, steps=[(e[0], e[1], e[2]) for e in events])


# ----------------------------------------------------------------------------- the trunk stage


@dataclass
class Trunk:
    """A person after the first stage: legs, pelvis, spine, neck and collars are set.

    ``world_rot`` [T, 22, 3, 3] holds each joint's world rotation (arms still unset) and
    ``positions`` [T, 22, 3] the joint positions found so far (arms: shoulders only).
    """

    body: Body
    t: np.ndarray
    world_rot: np.ndarray
    positions: np.ndarray
    feet: Feet

    @property
    def chest_rot(self) -> np.ndarray:
        """World rotation [T, 3, 3] of spine3: the frame of the upper body."""
        return self.world_rot[:, _J["spine3"]]

    def joint(self, name: str) -> np.ndarray:
        return self.positions[:, _J[name]]

    def shoulder(self, side: int) -> np.ndarray:
        return self.positions[:, _ARM[side][1]]

    def chest_point(self, local: np.ndarray) -> np.ndarray:
        """World points [T, 3] of ``local`` [3] or [T, 3] (upper-body frame, scale-1 metres) from spine3."""
        return self.positions[:, _J["spine3"]] + _apply(self.chest_rot, np.asarray(local) * self.body.scale)

    def shoulder_point(self, side: int, local: np.ndarray) -> np.ndarray:
        """World points [T, 3]: ``local`` (upper-body frame, y mirrored for the right side, scale-1
        metres) from the shoulder of ``side``."""
        local = np.array(local, dtype=np.float64)
        local[..., 1] *= SIDE_SIGN[side]
        return self.shoulder(side) + _apply(self.chest_rot, local * self.body.scale)

    def idle_hand(self, side: int, swing: float = 0.5) -> np.ndarray:
        """Hand target [T, 3] of a relaxed arm hanging at the side, swinging against the opposite foot."""
        other = self.feet.ankle[:, 1 - side, :2] - self.positions[:, 0, :2]
        heading = self.chest_rot[:, :2, 0]
        fore = np.clip(np.sum(other * heading, axis=-1), -0.3, 0.3)
        local = np.stack([0.04 + swing * fore / self.body.scale, np.full_like(fore, 0.05), np.full_like(fore, -0.485)], axis=-1)
        return self.shoulder_point(side, local)


def build_trunk(
    t: np.ndarray,
    body: Body,
    root_xy: np.ndarray,
    yaw: np.ndarray,
    stance: Stance = Stance(),
    crouch: np.ndarray | float = 0.0,
    pitch: np.ndarray | float = 0.0,
    roll: np.ndarray | float = 0.0,
    twist: np.ndarray | float = 0.0,
    head_pitch: np.ndarray | float = 0.0,
) -> Trunk:
    """Stage one of a person's pose.

    root_xy [T, 2], yaw [T] (heading of the pelvis, unwrapped), crouch [T] (extra pelvis drop,
    metres at scale 1), pitch/roll/twist [T] (forward lean, lean to the left, turn to the left of
    the upper body relative to the pelvis, rad), head_pitch [T] (nod, rad).
    """
    n = len(t)
    s = body.scale
    off = body.offsets
    crouch, pitch, roll, twist, head_pitch = (np.broadcast_to(np.asarray(v, dtype=np.float64), (n,)) for v in (crouch, pitch, roll, twist, head_pitch))
    feet = plan_feet(t, root_xy, yaw, body, stance)
    rot = np.broadcast_to(np.eye(3), (n, NUM_JOINTS, 3, 3)).copy()
    pos = np.zeros((n, NUM_JOINTS, 3))

    # The pelvis turns with the heading and carries a fifth of the lean.
    rot[:, 0] = rot_z(yaw) @ rot_y(0.2 * pitch) @ rot_x(-0.2 * roll)
    thigh, shin = body.length(_J["l_knee"]), body.length(_J["l_ankle"])
    wanted = off[0, 2] - (stance.knee_bend + crouch) * s
    # The highest pelvis each leg still reaches with a slightly bent knee: the root dips as the
    # feet spread, and smoothing keeps the dip gentle.
    cap = np.full(n, np.inf)
    for side in (LEFT, RIGHT):
        hip_off = _apply(rot[:, 0], np.broadcast_to(off[_LEG[side][0]], (n, 3)))
        horizontal = np.linalg.norm(root_xy + hip_off[:, :2] - feet.ankle[:, side, :2], axis=-1)
        reach = 0.985 * (thigh + shin)
        vertical = np.sqrt(np.maximum(reach**2 - horizontal**2, 0.0))
        cap = np.minimum(cap, feet.ankle[:, side, 2] + vertical - hip_off[:, 2])
    z = np.minimum(wanted, cap)
    width = 9
    windows = np.lib.stride_tricks.sliding_window_view(np.pad(z, width // 2, mode="edge"), width)
    z = np.minimum(box_smooth(box_smooth(windows.min(axis=-1), 7), 7), cap)
    pos[:, 0] = np.concatenate([root_xy, z[:, None]], axis=1)

    for side in (LEFT, RIGHT):
        hip_j, knee_j, ankle_j, toe_j = _LEG[side]
        hip = pos[:, 0] + _apply(rot[:, 0], np.broadcast_to(off[hip_j], (n, 3)))
        heading = np.stack([np.cos(feet.yaw[:, side]), np.sin(feet.yaw[:, side]), np.zeros(n)], axis=-1)
        knee, ankle, bend = two_bone_ik(hip, feet.ankle[:, side], thigh, shin, heading, max_reach=0.9995)
        lateral = np.cross(bend, _normalize(ankle - hip))
        rot[:, hip_j] = aim(off[knee_j] / thigh, (knee - hip) / thigh, np.array([0.0, 1.0, 0.0]), lateral)
        rot[:, knee_j] = aim(off[ankle_j] / shin, (ankle - knee) / shin, np.array([0.0, 1.0, 0.0]), lateral)
        rot[:, ankle_j] = rot_z(feet.yaw[:, side])
        pos[:, hip_j], pos[:, knee_j], pos[:, ankle_j] = hip, knee, ankle

    for k, j in enumerate(_SPINE):
        f = (k + 1) / 3.0
        rot[:, j] = rot_z(yaw + f * twist) @ rot_y((0.2 + 0.8 * f) * pitch) @ rot_x(-(0.2 + 0.8 * f) * roll)
    for j in _SPINE:
        pos[:, j] = pos[:, PARENTS[j]] + _apply(rot[:, PARENTS[j]], np.broadcast_to(off[j], (n, 3)))
    neck, head = _J["neck"], _J["head"]
    rot[:, neck] = rot[:, _J["spine3"]] @ rot_y(head_pitch)
    pos[:, neck] = pos[:, _J["spine3"]] + _apply(rot[:, _J["spine3"]], np.broadcast_to(off[neck], (n, 3)))
    pos[:, head] = pos[:, neck] + _apply(rot[:, neck], np.broadcast_to(off[head], (n, 3)))
    for side in (LEFT, RIGHT):
        collar, shoulder = _ARM[side][0], _ARM[side][1]
        rot[:, collar] = rot[:, _J["spine3"]]
        pos[:, collar] = pos[:, _J["spine3"]] + _apply(rot[:, _J["spine3"]], np.broadcast_to(off[collar], (n, 3)))
        pos[:, shoulder] = pos[:, collar] + _apply(rot[:, collar], np.broadcast_to(off[shoulder], (n, 3)))
    return Trunk(body=body, t=t, world_rot=rot, positions=pos, feet=feet)


def default_elbow_pole(trunk: Trunk, side: int) -> np.ndarray:
    """World direction [T, 3] elbows bend toward by default: down, outward and a little back."""
    local = np.array([-0.35, 0.6 * SIDE_SIGN[side], -0.7])
    return _apply(trunk.chest_rot, local)


def finish_pose(trunk: Trunk, hand_targets: np.ndarray, elbow_poles: np.ndarray | None = None) -> np.ndarray:
    """Stage two: arm IK toward ``hand_targets`` [T, 2, 3] (left, right), then forward kinematics.

    elbow_poles: [T, 2, 3] world bend directions (default ``default_elbow_pole``). Returns the
    joint positions [T, 22, 3] of ``forward_kinematics`` on the local rotations.
    """
    rot = trunk.world_rot.copy()
    off = trunk.body.offsets
    upper, lower = trunk.body.length(_J["l_elbow"]), trunk.body.length(_J["l_wrist"])
    for side in (LEFT, RIGHT):
        _, shoulder_j, elbow_j, wrist_j = _ARM[side]
        shoulder = trunk.shoulder(side)
        pole = default_elbow_pole(trunk, side) if elbow_poles is None else elbow_poles[:, side]
        elbow, wrist, bend = two_bone_ik(shoulder, hand_targets[:, side], upper, lower, pole)
        rest_bend = np.array([0.0, 0.0, -1.0])
        rest_lateral = np.cross(rest_bend, off[elbow_j] / upper)
        lateral = np.cross(bend, _normalize(wrist - shoulder))
        rot[:, shoulder_j] = aim(off[elbow_j] / upper, (elbow - shoulder) / upper, rest_lateral, lateral)
        rot[:, elbow_j] = aim(off[wrist_j] / lower, (wrist - elbow) / lower, rest_lateral, lateral)
    local = rot.copy()
    for j in range(1, NUM_JOINTS):
        local[:, j] = np.swapaxes(rot[:, PARENTS[j]], -1, -2) @ rot[:, j]
    return forward_kinematics(local, root_pos=trunk.positions[:, 0], offsets=off)
