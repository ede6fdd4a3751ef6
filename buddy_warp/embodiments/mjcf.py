"""An agent's MJCF as MuJoCo compiles it: the neutral keyframe, the bodies, and each actuated joint's
drive, limits and effort.

MuJoCo's compiler resolves the default classes, ``autolimits`` and the angle unit, so these values
are the ones C MuJoCo simulates the file with.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import NamedTuple

import mujoco
import numpy as np

from buddy_warp.errors import BuddyError

#: The hand-written robots' MJCF files.
ASSET_DIR = Path(__file__).resolve().parent.parent / "assets"


class JointDrive(NamedTuple):
    """One actuated hinge or slide: its actuator's servo and its joint's limits.

    ``mode``: ``"position"`` or ``"velocity"``; ``kp`` (0 for velocity servos) and ``kd``: the
    actuator's position and velocity gains; ``effort_limit``: the joint's ``actuatorfrcrange``
    bound; ``lower``/``upper``: its range (infinite where it has none).
    """

    name: str
    mode: str
    kp: float
    kd: float
    effort_limit: float
    lower: float
    upper: float


def compile_mjcf(xml: str, label: str) -> mujoco.MjModel:
    """The compiled C MuJoCo model of the MJCF text ``xml``; ``label`` names it in errors."""
    try:
        return mujoco.MjModel.from_xml_string(xml)
    except ValueError as exc:
        raise BuddyError(f"{label}: MuJoCo cannot compile its MJCF: {exc}") from None


def neutral_coordinates(model: mujoco.MjModel, label: str) -> np.ndarray:
    """The keyframe ``neutral`` as [nq] coordinates in Newton's order: the free root's quaternion
    turned from MuJoCo's (w, x, y, z) to (x, y, z, w), the joints after it unchanged."""
    key = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_KEY, "neutral")
    if key < 0:
        raise BuddyError(f"{label}: its MJCF has no keyframe 'neutral'")
    qpos = np.array(model.key_qpos[key], dtype=np.float64)
    w, x, y, z = qpos[3:7]
    return np.concatenate([qpos[:3], [x, y, z, w], qpos[7:]])


def body_order(model: mujoco.MjModel) -> tuple[str, ...]:
    """The body names after the world body, in MuJoCo's (depth-first, file) order."""
    return tuple(model.body(b).name for b in range(1, model.nbody))


def joint_drives(model: mujoco.MjModel, label: str) -> tuple[JointDrive, ...]:
    """Every joint but the free root, in file order, with the servo of the actuator driving it."""
    actuator_of = {
        int(model.actuator_trnid[a, 0]): a
        for a in range(model.nu)
        if mujoco.mjtTrn(model.actuator_trntype[a]) == mujoco.mjtTrn.mjTRN_JOINT
    }
    drives = []
    for j in range(model.njnt):
        kind = mujoco.mjtJoint(model.jnt_type[j])
        if kind == mujoco.mjtJoint.mjJNT_FREE:
            continue
        name = model.joint(j).name
        if kind not in (mujoco.mjtJoint.mjJNT_HINGE, mujoco.mjtJoint.mjJNT_SLIDE):
            raise BuddyError(f"{label}: joint {name!r} is neither a hinge nor a slide")
        if j not in actuator_of:
            raise BuddyError(f"{label}: joint {name!r} has no actuator in its MJCF")
        if not model.jnt_actfrclimited[j]:
            raise BuddyError(f"{label}: joint {name!r} has no actuatorfrcrange")
        mode, kp, kd = _servo(model, actuator_of[j], label)
        lower, upper = (float(v) for v in model.jnt_range[j]) if model.jnt_limited[j] else (-math.inf, math.inf)
        effort = float(np.abs(model.jnt_actfrcrange[j]).max())
        drives.append(JointDrive(name, mode, kp, kd, effort, lower, upper))
    return tuple(drives)


def _servo(model: mujoco.MjModel, actuator: int, label: str) -> tuple[str, float, float]:
    """(mode, kp, kd) of a position or velocity actuator, from its compiled gain and bias.

    MuJoCo compiles ``<position kp kv>`` to the force ``kp ctrl - kp q - kv qdot`` (gain kp, bias
    (0, -kp, -kv)) and ``<velocity kv>`` to ``kv ctrl - kv qdot`` (gain kv, bias (0, 0, -kv)).
    """
    gain, bias = model.actuator_gainprm[actuator], model.actuator_biasprm[actuator]
    affine = (
        mujoco.mjtGain(model.actuator_gaintype[actuator]) == mujoco.mjtGain.mjGAIN_FIXED
        and mujoco.mjtBias(model.actuator_biastype[actuator]) == mujoco.mjtBias.mjBIAS_AFFINE
    )
    if affine and bias[1] < 0.0:
        return "position", float(gain[0]), 0.0 - float(bias[2])
    if affine and bias[1] == 0.0 and bias[2] < 0.0:
        return "velocity", 0.0, float(gain[0])
    name = model.actuator(actuator).name
    raise BuddyError(f"{label}: actuator {name!r} is neither a position nor a velocity servo")
