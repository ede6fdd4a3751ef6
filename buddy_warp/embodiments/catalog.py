"""The four embodiments by name, and the JSON summary of one."""

from __future__ import annotations

import functools

from buddy_warp.embodiments.embodiment import Embodiment
from buddy_warp.embodiments.go2ar import go2ar
from buddy_warp.embodiments.humanoid import child, humanoid
from buddy_warp.embodiments.stretch import stretch
from buddy_warp.errors import BuddyError

EMBODIMENT_NAMES: tuple[str, ...] = ("humanoid", "child", "go2ar", "stretch")
_FACTORIES = {"humanoid": humanoid, "child": child, "go2ar": go2ar, "stretch": stretch}


@functools.lru_cache(maxsize=None)
def get_embodiment(name: str) -> Embodiment:
    """The embodiment called ``name``; unknown names raise a :class:`BuddyError` listing the known ones."""
    factory = _FACTORIES.get(name)
    if factory is None:
        raise BuddyError(f"unknown embodiment {name!r}; known: {', '.join(EMBODIMENT_NAMES)}")
    return factory()


def describe(embodiment: Embodiment) -> dict:
    """The JSON summary of one embodiment, measured on the built model; a joint's ``exploration_std``
    is ``None`` where the body leaves it to the policy's default."""
    stds = embodiment.exploration_std_array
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
        "command_spread": None if embodiment.command_spread is None else list(embodiment.command_spread),
        "gait": None if embodiment.gait is None else [list(group) for group in embodiment.gait],
        "gait_frequency_hz": None if embodiment.gait is None else embodiment.gait_frequency,
        "bodies": list(embodiment.body_names),
        "end_effectors": {e.vertex: e.role for e in embodiment.end_effectors},
        "vertices": {
            v.name: {"body": v.body, "offset": list(v.offset), "parent": v.parent} for v in embodiment.vertices
        },
        "actuated_joints": [
            {"name": j.name, "mode": j.mode, "kp": j.kp, "kd": j.kd, "effort_limit": j.effort_limit,
             "neutral": j.neutral, "action_scale": round(j.action_scale, 4),
             "exploration_std": None if stds is None else float(stds[k])}
            for k, j in enumerate(embodiment.actuated_joints)
        ],
    }  # fmt: skip
