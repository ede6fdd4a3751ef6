"""Exports of a transfer run or a scene: the demonstration and the simulated pair in one USD stage, one
rerun recording and one video.

``export_run(run_dir)`` plays a run's trained policy (mean actions) on its own graph through the
simulator, the env rebuilt from the run's own configuration; ``export_scene(...)`` plays a scene's
IK-retargeting baseline, tracked by the PD controllers in the simulator or posed without physics
(``kinematic``). Both play world 0 over the whole clip from its first frame. Outputs are checked
before any simulation (``check_output``) and written atomically.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np
import torch

from buddy_warp.baselines import ik_controller, ik_trajectories, policy_controller
from buddy_warp.eig import EmbeddedGraph
from buddy_warp.embodiments import get_embodiment
from buddy_warp.env import EnvConfig
from buddy_warp.errors import BuddyError
from buddy_warp.export.playback import Playback, play_kinematic, playback_of_world, record_env
from buddy_warp.export.recording import write_rrd
from buddy_warp.export.usd import write_usd
from buddy_warp.export.video import DEFAULT_VIDEO_SIZE, VIDEO_SUFFIXES, write_video
from buddy_warp.pipeline import RunFolder, make_env, whole_clip_config
from buddy_warp.world import build_pair_world

USD_SUFFIXES = (".usda", ".usdc", ".usd")
RRD_SUFFIXES = (".rrd",)
RUN_VIDEO = "video.mp4"  # a run's video, beside its export.usda and export.rrd


def check_output(path: Path, flag: str, suffixes: tuple[str, ...]) -> Path:
    """A writable output path with a known suffix, checked before any work is done: its folder is
    created and a probe file written there (permission bits alone say nothing to root)."""
    if path.suffix.lower() not in suffixes:
        raise BuddyError(f"{flag} {path}: expected a file ending in {' or '.join(suffixes)}")
    if path.is_dir():
        raise BuddyError(f"{flag} {path}: is a folder")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise BuddyError(f"{flag} {path}: cannot write there ({exc.strerror or exc})") from None
    return path


def _playback_from_env(env, advance, reset_joint_q, source: str, progress: bool) -> Playback:
    body_q, terms, fell = record_env(env, advance, reset_joint_q, progress)
    notes = [] if fell is None else [f"world ended early (fall) at frame {fell}; its last pose is held"]
    return playback_of_world(env.world, body_q, terms, source, notes)


def policy_playback(folder: RunFolder, device: str = "cpu", progress: bool = True) -> Playback:
    """The trained policy of a run (mean actions) played over the whole clip in one world."""
    _, env, policy, state = folder.rebuild(1, device, 0, whole_clip=True)

    act, step = policy_controller(env, policy)
    source = f"policy {folder.path} (iteration {int(state.get('iteration', -1))})"
    return _playback_from_env(env, lambda obs, s: step(act(obs)), None, source, progress)


def ik_playback(graph: EmbeddedGraph, agents: tuple[str, str], device: str = "cpu", progress: bool = True) -> Playback:
    """The IK-retargeting baseline tracked by the PD controllers, over the whole clip in one world."""
    env = make_env(agents, graph, 1, device, 0, whole_clip_config(EnvConfig(), graph))
    trajectories = ik_trajectories(graph.clip, env.embodiments)
    targets, step = ik_controller(env, trajectories)
    start = tuple(torch.as_tensor(t[0], device=device) for t in trajectories)
    source = "IK-retargeting baseline, PD-tracked in the simulator"
    return _playback_from_env(env, lambda obs, s: step(targets(obs)), start, source, progress)


def ik_kinematic_playback(graph: EmbeddedGraph, agents: tuple[str, str], device: str = "cpu", progress: bool = True) -> Playback:
    """The IK-retargeting baseline posed frame by frame without physics (roots follow the
    demonstration exactly, wheels or not); no reward terms."""
    embodiments = (get_embodiment(agents[0]), get_embodiment(agents[1]))
    trajectories = ik_trajectories(graph.clip, embodiments)
    world = build_pair_world(embodiments, 1, device)
    body_q = play_kinematic(world, np.concatenate(trajectories, axis=1), progress)
    return playback_of_world(world, body_q, {}, "IK-retargeting baseline, kinematic (no physics)")


def write_exports(
    graph: EmbeddedGraph,
    playback: Playback,
    usd: Path | None,
    rrd: Path | None,
    metadata: dict,
    progress: bool = True,
    video: Path | None = None,
    video_size: tuple[int, int] = DEFAULT_VIDEO_SIZE,
) -> dict[str, Path]:
    """Write the USD stage, the rerun recording and/or the video (.mp4/.gif, ``video_size`` width,
    height); returns {"usd": path, "rrd": path, "video": path} of those written."""
    meta = dict(metadata)
    meta.update(motion=playback.source, notes=playback.notes, clip_source=graph.clip.source, edges=graph.num_edges)
    written = {}
    if usd is not None:
        written["usd"] = write_usd(
            usd, graph, playback.agents, simulated_vertices=playback.vertices, metadata=meta, progress=progress
        )
    if rrd is not None:
        written["rrd"] = write_rrd(
            rrd, graph, playback.agents, reward_terms=playback.reward_terms, simulated_vertices=playback.vertices, metadata=meta
        )
    if video is not None:
        width, height = video_size
        written["video"] = write_video(video, graph, playback, width=width, height=height, progress=progress)
    return written


def export_run(
    run_dir: str | os.PathLike,
    usd: str | os.PathLike | None = None,
    rrd: str | os.PathLike | None = None,
    device: str = "cpu",
    progress: bool = True,
    video: str | os.PathLike | None = None,
) -> dict[str, Path]:
    """Export a finished (or checkpointed) transfer run: its trained policy on its own graph.

    Writes ``usd``, ``rrd`` and ``video`` (default ``run_dir/export.usda``, ``run_dir/export.rrd``
    and ``run_dir/video.mp4``) and returns the paths written. Raises ``BuddyError`` for a folder that
    is not a run or an unwritable output, before any simulation.
    """
    folder = RunFolder(Path(run_dir))
    folder.check()
    info = folder.info()
    usd_path = check_output(Path(usd) if usd is not None else folder.path / "export.usda", "--usd", USD_SUFFIXES)
    rrd_path = check_output(Path(rrd) if rrd is not None else folder.path / "export.rrd", "--rrd", RRD_SUFFIXES)
    video_path = check_output(Path(video) if video is not None else folder.path / RUN_VIDEO, "--video", VIDEO_SUFFIXES)
    return export_checked_run(folder, info, usd_path, rrd_path, device, progress, video_path)


def export_checked_run(
    folder: RunFolder,
    info: dict,
    usd: Path | None,
    rrd: Path | None,
    device: str = "cpu",
    progress: bool = True,
    video: Path | None = None,
    video_size: tuple[int, int] = DEFAULT_VIDEO_SIZE,
) -> dict[str, Path]:
    """Export the policy of a run folder already checked, to outputs already checked."""
    playback = policy_playback(folder, device, progress)
    meta = {"scene": info["scene"], "agents": list(info["agents"]), "run": str(folder.path), "eig": info.get("eig", "run eig.npz")}
    return write_exports(folder.eig(), playback, usd, rrd, meta, progress, video, video_size)


def export_scene(
    graph: EmbeddedGraph,
    eig_origin: str,
    agents: tuple[str, str],
    usd: Path | None,
    rrd: Path | None,
    seed: int = 0,
    device: str = "cpu",
    progress: bool = True,
    kinematic: bool = False,
    video: Path | None = None,
    video_size: tuple[int, int] = DEFAULT_VIDEO_SIZE,
) -> dict[str, Path]:
    """Export a scene's ``graph`` with the IK-retargeting baseline of ``agents``, played through the
    simulator, or posed without physics where ``kinematic``."""
    play = ik_kinematic_playback if kinematic else ik_playback
    playback = play(graph, agents, device, progress)
    meta = {"scene": graph.scene, "seed": seed, "agents": list(agents), "eig": eig_origin}
    return write_exports(graph, playback, usd, rrd, meta, progress, video, video_size)
