"""Exports of a demonstration and its simulated re-enactment: USD stages and rerun recordings.

``trajectory`` defines what is drawn of the simulation (``AgentTrajectory``: bodies, collision
shapes, per-frame body transforms); ``usd.write_usd`` and ``recording.write_rrd`` write one file
each from an ``EmbeddedGraph`` (with its clip) and the agents' trajectories; ``playback`` makes
those trajectories by stepping an environment (policy, IK baseline) or posing a model kinematically.
The command line and ``export_run`` (for the transfer job) live in ``train/export.py``.
"""

from buddy_warp.export.recording import write_rrd
from buddy_warp.export.trajectory import AgentTrajectory, agent_trajectory_from_model, articulation_bodies
from buddy_warp.export.usd import ExportError, validate_usd, write_usd

__all__ = [
    "AgentTrajectory",
    "ExportError",
    "agent_trajectory_from_model",
    "articulation_bodies",
    "validate_usd",
    "write_rrd",
    "write_usd",
]
