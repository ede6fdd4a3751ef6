"""The Stretch: a Hello Robot Stretch-class mobile manipulator (``assets/stretch.xml``).

Two velocity-driven wheels, a lift and three telescoping arm slides on position drives.
"""

from __future__ import annotations

from buddy_warp.embodiments.embodiment import Embodiment, EndEffector, GraphVertex
from buddy_warp.embodiments.mjcf import ASSET_DIR


def stretch() -> Embodiment:
    """The Stretch, its graph vertices on the base, wheels, lift and arm."""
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
        mjcf=(ASSET_DIR / "stretch.xml").read_text,
        contact_capacity=16,
        constraint_capacity=96,
    )
