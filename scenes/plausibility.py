"""Whether a two-person clip is a plausible demonstration: the checks every built-in scene passes.

``plausibility(clip)`` measures, from the joint positions alone: how far bone lengths stray from
each bone's median (rigid bones), each person's standing height, how high the feet are, and the
fastest joint (teleports). ``problems(figures)`` says which of ``LIMITS`` a clip breaks.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from buddy_warp.clip import InteractionClip
from buddy_warp.skeleton import BONES, JOINT_INDEX, height, rest_positions

_FEET = [JOINT_INDEX[n] for n in ("l_ankle", "r_ankle", "l_foot", "r_foot")]
_TOES = [JOINT_INDEX["l_foot"], JOINT_INDEX["r_foot"]]

#: The limits of a plausible adult demonstration.
LIMITS = {
    "bone_error": 1e-3,  # largest |length - median| / median of any bone, relative
    "height": (1.4, 2.1),  # standing height (stature) of each person, m
    "foot_min": -0.02,  # no joint below the floor by more than this, m
    "toe_median": 0.05,  # the lowest toe of a frame, median over the frames, at most this high, m
    "max_speed": 12.0,  # no joint faster than this, m/s
}
#: Quantile of the frames' heights taken as the standing height (a crouch or a glitch does not count).
STANDING_QUANTILE = 0.9
#: Stature over the head joint's height above the lowest foot joint, of the SMPL rest skeleton (the
#: head joint sits below the top of the head).
STATURE_PER_HEAD_JOINT = 1.70 / height(rest_positions())


@dataclass(frozen=True)
class Plausibility:
    """What ``plausibility`` measures of a clip."""

    bone_error: float  # relative
    heights: tuple[float, float]  # m, person 1 and person 2
    foot_min: float  # lowest joint of the clip, m
    toe_median: float  # median over frames of the lowest toe, m
    max_speed: float  # fastest joint, m/s
    max_jump: float  # largest displacement of a joint between two frames, m

    def to_dict(self) -> dict:
        return asdict(self)

    def summary(self) -> str:
        """One line, e.g. for a command's stderr."""
        return (f"bones rigid within {self.bone_error:.2g} (relative), standing heights {self.heights[0]:.2f} m and "
                f"{self.heights[1]:.2f} m, lowest joint {self.foot_min:+.3f} m, median lowest toe {self.toe_median:.3f} m, "
                f"fastest joint {self.max_speed:.1f} m/s (largest jump {self.max_jump * 100:.1f} cm a frame)")


def plausibility(clip: InteractionClip) -> Plausibility:
    """Measure ``clip`` (positions [T, 2, 22, 3], Z-up metres)."""
    p = clip.positions.astype(np.float64)
    lengths = np.linalg.norm(p[:, :, BONES[:, 1]] - p[:, :, BONES[:, 0]], axis=-1)  # [T, 2, 21]
    median = np.median(lengths, axis=0)
    bone_error = float(np.max(np.abs(lengths - median) / np.maximum(median, 1e-9)))
    heights = tuple(float(np.quantile([height(pose) for pose in p[:, k]], STANDING_QUANTILE) * STATURE_PER_HEAD_JOINT)
                    for k in range(2))
    jump = np.linalg.norm(np.diff(p, axis=0), axis=-1)
    return Plausibility(
        bone_error=bone_error,
        heights=heights,
        foot_min=float(p[..., 2].min()),
        toe_median=float(np.median(p[:, :, _TOES, 2].min(axis=(1, 2)))),
        max_speed=float(jump.max() * clip.fps),
        max_jump=float(jump.max()),
    )


def problems(figures: Plausibility, adults: bool = True) -> list[str]:
    """The limits of ``LIMITS`` that ``figures`` break, one sentence each (empty: plausible).
    ``adults``: check the standing height range too."""
    out = []
    if figures.bone_error > LIMITS["bone_error"]:
        out.append(f"bone lengths vary by up to {figures.bone_error:.2g} of their length (limit {LIMITS['bone_error']:g})")
    low, high = LIMITS["height"]
    if adults:
        for k, h in enumerate(figures.heights):
            if not low <= h <= high:
                out.append(f"person {k + 1} stands {h:.2f} m tall, outside {low:g}-{high:g} m")
    if figures.foot_min < LIMITS["foot_min"]:
        out.append(f"a joint goes {-figures.foot_min * 100:.0f} cm below the floor")
    if figures.toe_median > LIMITS["toe_median"]:
        out.append(f"the lowest toe is {figures.toe_median * 100:.0f} cm above the floor in half the frames")
    if figures.max_speed > LIMITS["max_speed"]:
        out.append(f"a joint moves {figures.max_speed:.0f} m/s (limit {LIMITS['max_speed']:g}: a teleport)")
    return out
