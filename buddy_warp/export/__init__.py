"""Exports of a demonstration and its simulated re-enactment: USD stages and rerun recordings.

``trajectory`` defines what is drawn of the simulation (``AgentTrajectory``: bodies, collision
shapes, per-frame body transforms); ``usd.write_usd`` and ``recording.write_rrd`` write one file
each from an ``EmbeddedGraph`` (with its clip) and the agents' trajectories; ``playback`` makes
those trajectories by stepping an environment (policy, IK baseline) or posing a model kinematically;
``runs`` exports a transfer run or a scene (``export_run``, ``export_scene``). Import what you use
from its module: the package itself loads none of them, so code that only plays an env back needs
neither USD nor rerun.
"""
