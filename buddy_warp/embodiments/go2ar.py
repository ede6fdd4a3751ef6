"""The Go2Ar: a Unitree Go2-class quadruped (12 hinges) with a six-hinge ARX5-class arm on its back
(``assets/go2ar.xml``).
"""

from __future__ import annotations

from buddy_warp.embodiments.embodiment import GAIT_COLUMNS, Embodiment, EndEffector, GraphVertex
from buddy_warp.embodiments.mjcf import ASSET_DIR

LEGS = ("FL", "FR", "RL", "RR")


def go2ar() -> Embodiment:
    """The Go2Ar, its graph vertices on the trunk, the legs' joints and feet, and the arm."""
    legs = []
    for leg in LEGS:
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
        # Legs: 0.3 rad of target excursion at full action. Stiff leg drives under the policy's
        # initial exploration noise at a wider scale tip the body over within a few seconds in most
        # episodes, before it has learned anything; the arm keeps its reach.
        action_scale={**{f"{leg}_{j}": 0.3 for leg in LEGS for j in ("hip", "thigh", "calf")}, "default": 0.8},
        # The legs and the gait generator's amplitudes (held a whole stride) explore at 0.15: at the
        # policy's default 0.37, the commands pretraining falls under its own noise once it trots and
        # learns to lift its feet less rather than to walk where it is told (docs/results.md).
        exploration_std={"default": 0.37, **{f"{leg}_{j}": 0.15 for leg in LEGS for j in ("hip", "thigh", "calf")},
                         **dict.fromkeys(GAIT_COLUMNS, 0.15)},
        mjcf=(ASSET_DIR / "go2ar.xml").read_text,
        # The demonstrations scaled to its size command a few cm/s: around them standing still earns
        # nearly all the velocity reward, so the low level would never learn to walk.
        command_spread=(0.4, 0.6, 0.05),
        # A trot of its diagonals; at 3 Hz its open-loop trot within the action space walks at up
        # to 1 m/s without a fall (bench.gait), faster than any command.
        gait=(("FL_foot", "RR_foot"), ("FR_foot", "RL_foot")),
        gait_frequency=3.0,
        contact_capacity=48,
        constraint_capacity=160,
    )
