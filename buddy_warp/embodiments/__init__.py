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
  (:mod:`.humanoid`)
- ``go2ar``: a Unitree Go2-class quadruped (12 hinges) with a six-hinge ARX5-class arm on its back
  (``assets/go2ar.xml``, :mod:`.go2ar`).
- ``stretch``: a Hello Robot Stretch-class mobile manipulator: two velocity-driven wheels, a lift and
  three telescoping arm slides on position drives (``assets/stretch.xml``, :mod:`.stretch`).

The type and the Newton side are in :mod:`.embodiment`, the MJCF as MuJoCo compiles it in
:mod:`.mjcf`, the SMPL-to-body vertex assignment in :mod:`.correspondence`, the names in
:mod:`.catalog`. ``python -m buddy_warp.embodiments`` prints them.
"""

from buddy_warp.embodiments.catalog import EMBODIMENT_NAMES, describe, get_embodiment
from buddy_warp.embodiments.correspondence import VertexCorrespondence, correspond
from buddy_warp.embodiments.embodiment import (
    ROOT_COORDS,
    ROOT_DOFS,
    ActuatedJoint,
    AgentLayout,
    Embodiment,
    EndEffector,
    GraphVertex,
    NeutralPose,
    register_geom_priority,
)
from buddy_warp.embodiments.humanoid import humanoid_mjcf
from buddy_warp.embodiments.mjcf import ASSET_DIR

__all__ = [
    "ASSET_DIR",
    "EMBODIMENT_NAMES",
    "ROOT_COORDS",
    "ROOT_DOFS",
    "ActuatedJoint",
    "AgentLayout",
    "Embodiment",
    "EndEffector",
    "GraphVertex",
    "NeutralPose",
    "VertexCorrespondence",
    "correspond",
    "describe",
    "get_embodiment",
    "humanoid_mjcf",
    "register_geom_priority",
]
