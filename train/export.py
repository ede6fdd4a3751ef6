"""Export a scene as a USD animation and a rerun recording of the demonstration and the simulated pair.

Both files hold the demonstration (two skeletons and the embedded graph's edges over time) and the
two embodiments re-enacting it in simulation. ``python -m train.export --scene circling --usd
out.usda --rrd out.rrd`` plays the IK-retargeting baseline through the simulator (PD controllers
tracking the retargeted demonstration; ``--kinematic`` poses it without physics instead);
``--run DIR`` plays the trained policy of a ``train.transfer`` run, on the run's own graph.
Without ``--usd``/``--rrd`` both files go to ``RUN/export.{usda,rrd}`` or
``exports/<scene>-<A>-<B>.{usda,rrd}``. Nothing starts a viewer unless ``--spawn`` is given.
The transfer job calls ``export_run(run_dir)`` at the end of training.
"""

from __future__ import annotations

import argparse
import json
import os
import pickle
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from buddy_warp.eig import EmbeddedGraph, load_eig
from buddy_warp.errors import BuddyError, report_errors
from buddy_warp.export import write_rrd, write_usd
from buddy_warp.export.playback import Playback, play_kinematic, playback_of_world, record_env
from buddy_warp.rl.runner import CHECKPOINT_NAME
from train.transfer import RUN_NAME, parse_agents

DEFAULT_SCENE = "circling"
EXPORT_DIR = Path("exports")

USD_SUFFIXES = (".usda", ".usdc", ".usd")
# Seconds of episode beyond the clip, so the env's time limit never cuts a playback short.
EPISODE_MARGIN_S = 1.0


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


def read_run(run_dir: Path) -> dict:
    """The run description (``run.json``) of a transfer run folder, checked for what export needs."""
    if not run_dir.is_dir():
        raise BuddyError(f"--run {run_dir}: no such folder")
    for name in (RUN_NAME, "eig.npz", CHECKPOINT_NAME):
        if not (run_dir / name).is_file():
            raise BuddyError(f"--run {run_dir}: not a transfer run (no {name})")
    try:
        info = json.loads((run_dir / RUN_NAME).read_text())
    except (OSError, ValueError) as exc:
        raise BuddyError(f"{run_dir / RUN_NAME}: not readable JSON ({exc})") from None
    if not isinstance(info, dict) or "scene" not in info or len(info.get("agents", ())) != 2:
        raise BuddyError(f"{run_dir / RUN_NAME}: needs 'scene' and two 'agents'")
    return info


def make_env(agents: tuple[str, str], graph: EmbeddedGraph, device: str, seed: int):
    """One world of the pair, with an episode as long as the whole clip."""
    from train.transfer import make_env as transfer_env

    return transfer_env(agents, graph, 1, device, seed, episode_seconds=graph.clip.duration + EPISODE_MARGIN_S)


def playback_from_env(env, advance, reset_joint_q, source: str, progress: bool) -> Playback:
    body_q, terms, fell = record_env(env, advance, reset_joint_q, progress)
    notes = [] if fell is None else [f"world ended early (fall) at frame {fell}; its last pose is held"]
    return playback_of_world(env.world, body_q, terms, source, notes)


def first_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__


def policy_playback(run_dir: Path, graph: EmbeddedGraph, agents: tuple[str, str], device: str, progress: bool) -> Playback:
    """The trained policy of ``run_dir`` (mean actions) played through the simulator."""
    import torch

    from train.transfer import make_policy

    checkpoint = run_dir / CHECKPOINT_NAME
    try:
        state = torch.load(checkpoint, map_location=device, weights_only=False)
        parameters = state["policy"]
    except (RuntimeError, KeyError, TypeError, EOFError, OSError, ValueError, pickle.UnpicklingError) as exc:
        raise BuddyError(f"{checkpoint}: not a policy checkpoint ({first_line(exc)})") from None
    env = make_env(agents, graph, device, seed=0)
    policy = make_policy(env, agents).to(device)
    try:
        policy.load_state_dict(parameters)
    except RuntimeError as exc:
        raise BuddyError(f"{checkpoint}: its policy does not fit this env ({first_line(exc)})") from None
    policy.eval()

    def advance(obs: dict, step: int):
        mean = policy.act(torch.cat(obs["agent"], dim=-1), deterministic=True)
        return env.step([a.clamp(-1.0, 1.0) for a in policy.split_actions(mean)])

    return playback_from_env(env, advance, None, f"policy {run_dir} (iteration {int(state.get('iteration', -1))})", progress)


def ik_joint_q(clip, embodiments) -> list[np.ndarray] | None:
    """The IK-retargeting baseline: joint coordinates [T, coords_a] of each agent following its
    person of ``clip``; None where the retargeting module is missing."""
    try:
        from buddy_warp.retarget import ik_retarget
    except ImportError:
        return None
    return [np.asarray(ik_retarget(clip, person, embodiments[person]), dtype=np.float32) for person in range(2)]


def ik_playback(graph: EmbeddedGraph, agents: tuple[str, str], device: str, progress: bool) -> Playback:
    """The IK-retargeting baseline tracked by the PD controllers in the simulator; where the
    retargeting module is missing, the zero action (neutral pose), labelled as such."""
    import torch

    env = make_env(agents, graph, device, seed=0)
    targets = ik_joint_q(graph.clip, env.embodiments)
    if targets is None:
        print("note: buddy_warp.retarget is not available; playing the ZERO ACTION instead of the IK baseline", file=sys.stderr)
        zero = [torch.zeros(1, d, device=device) for d in env.action_dims]
        source = "zero action (no IK retargeting available)"
        return playback_from_env(env, lambda obs, step: env.step(zero), None, source, progress)
    clip = graph.clip
    joint_q = [torch.as_tensor(q, device=device) for q in targets]
    frames_per_step = clip.fps * env.policy_dt

    def advance(obs: dict, step: int):
        # the step ends at time step * policy_dt: track the retargeted pose of that moment
        f = min(int(round(step * frames_per_step)), clip.num_frames - 1)
        return env.step_targets([joint_q[0][f : f + 1], joint_q[1][f : f + 1]])

    source = "IK-retargeting baseline, PD-tracked in the simulator"
    return playback_from_env(env, advance, (joint_q[0][0], joint_q[1][0]), source, progress)


def ik_kinematic_playback(graph: EmbeddedGraph, agents: tuple[str, str], device: str, progress: bool) -> Playback:
    """The IK-retargeting baseline posed frame by frame without physics (roots follow the
    demonstration exactly, wheels or not); no reward terms."""
    from buddy_warp.embodiments import get_embodiment
    from buddy_warp.world import build_pair_world

    embodiments = (get_embodiment(agents[0]), get_embodiment(agents[1]))
    targets = ik_joint_q(graph.clip, embodiments)
    if targets is None:
        raise BuddyError("--kinematic: buddy_warp.retarget (the IK baseline) is not available")
    world = build_pair_world(embodiments, 1, device)
    body_q = play_kinematic(world, np.concatenate(targets, axis=1), progress)
    return playback_of_world(world, body_q, {}, "IK-retargeting baseline, kinematic (no physics)")


def scene_graph(scene: str, seed: int, eig_path: Path | None) -> tuple[EmbeddedGraph, str]:
    """The graph to export: ``--eig FILE``, else the scene's cached or newly built EIG (see
    ``train.transfer.scene_eig``: the learned one, or a labelled fallback)."""
    if eig_path is not None:
        graph = load_eig(eig_path)
        if graph.scene != scene:
            raise BuddyError(f"--eig {eig_path}: holds scene {graph.scene!r}, not {scene!r}")
        return graph, f"file {eig_path}"
    from train.transfer import scene_eig

    return scene_eig(scene, seed)


def write_exports(
    graph: EmbeddedGraph, playback: Playback, usd: Path | None, rrd: Path | None, metadata: dict, progress: bool = True
) -> dict[str, Path]:
    """Write the USD stage and/or the rerun recording; returns {"usd": path, "rrd": path} of those written."""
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
    return written


def export_run(
    run_dir: str | os.PathLike,
    usd: str | os.PathLike | None = None,
    rrd: str | os.PathLike | None = None,
    device: str = "cpu",
    progress: bool = True,
) -> dict[str, Path]:
    """Export a finished (or checkpointed) transfer run: its trained policy on its own graph.

    Writes ``usd`` and ``rrd`` (default ``run_dir/export.usda`` and ``run_dir/export.rrd``) and
    returns the paths written. Raises ``BuddyError`` for a folder that is not a run or an unwritable
    output, before any simulation.
    """
    run_dir = Path(run_dir)
    info = read_run(run_dir)
    usd_path = check_output(Path(usd) if usd is not None else run_dir / "export.usda", "--usd", USD_SUFFIXES)
    rrd_path = check_output(Path(rrd) if rrd is not None else run_dir / "export.rrd", "--rrd", (".rrd",))
    return export_policy(run_dir, info, usd_path, rrd_path, device, progress)


def export_policy(
    run_dir: Path, info: dict, usd: Path | None, rrd: Path | None, device: str = "cpu", progress: bool = True
) -> dict[str, Path]:
    """Export the policy of a run folder already read (``read_run``) to the checked outputs."""
    agents = (str(info["agents"][0]), str(info["agents"][1]))
    graph = load_eig(run_dir / "eig.npz")
    playback = policy_playback(run_dir, graph, agents, device, progress)
    meta = {"scene": info["scene"], "agents": list(agents), "run": str(run_dir), "eig": info.get("eig", "run eig.npz")}
    return write_exports(graph, playback, usd, rrd, meta, progress)


def export_scene(
    scene: str,
    agents: tuple[str, str],
    usd: Path | None,
    rrd: Path | None,
    seed: int = 0,
    eig_path: Path | None = None,
    device: str = "cpu",
    progress: bool = True,
    kinematic: bool = False,
) -> dict[str, Path]:
    """Export ``scene`` (seed ``seed``) with the IK-retargeting baseline of ``agents``, played
    through the simulator, or posed without physics where ``kinematic``."""
    graph, eig_method = scene_graph(scene, seed, eig_path)
    play = ik_kinematic_playback if kinematic else ik_playback
    playback = play(graph, agents, device, progress)
    meta = {"scene": scene, "seed": seed, "agents": list(agents), "eig": eig_method}
    return write_exports(graph, playback, usd, rrd, meta, progress)


def spawn_viewer(rrd: Path) -> None:
    """Open the recording in the rerun viewer (for a person at a screen; never in tests)."""
    subprocess.Popen([sys.executable, "-m", "rerun_cli", str(rrd)])


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m train.export", description=__doc__.splitlines()[0])
    p.add_argument("--scene", default=None, help=f"scene name (default: the run's, else {DEFAULT_SCENE})")
    p.add_argument("--agents", default=None, help="two embodiments 'A,B' (default: the run's, else the scene's pair)")
    p.add_argument("--seed", type=int, default=0, help="scene variant (without --run)")
    p.add_argument("--run", default=None, help="train.transfer run folder: export its trained policy")
    p.add_argument("--eig", default=None, help="eig.npz to use instead of the scene's cached/built graph (without --run)")
    p.add_argument("--usd", default=None, help="USD output (.usda/.usdc/.usd)")
    p.add_argument("--rrd", default=None, help="rerun recording output (.rrd)")
    p.add_argument("--kinematic", action="store_true",
                   help="pose the IK baseline without physics instead of tracking it in the simulator (without --run)")
    p.add_argument("--device", default="cpu", help="cpu or cuda")
    p.add_argument("--spawn", action="store_true", help="open the recording in the rerun viewer afterwards")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    return p


@report_errors
def main(argv: list[str] | None = None) -> None:
    args = build_parser().parse_args(argv)
    import scenes

    run_dir = Path(args.run) if args.run is not None else None
    info = read_run(run_dir) if run_dir is not None else None
    scene = args.scene or (info["scene"] if info else DEFAULT_SCENE)
    if scene not in scenes.SCENE_NAMES:
        raise BuddyError(f"--scene: unknown scene {scene!r}; known: {', '.join(scenes.SCENE_NAMES)}")
    if info is not None:
        agents = (str(info["agents"][0]), str(info["agents"][1]))
        if scene != info["scene"] or (args.agents is not None and parse_agents(args.agents, scene) != agents):
            raise BuddyError(f"--run {run_dir}: trained {info['scene']} with {','.join(agents)}, not what --scene/--agents ask")
        if args.eig is not None or args.kinematic:
            raise BuddyError("--eig/--kinematic: a run is exported with its policy on its own graph; drop them or --run")
    else:
        agents = parse_agents(args.agents, scene)
    if args.seed < 0:
        raise BuddyError(f"--seed {args.seed}: must be non-negative")
    eig_path = Path(args.eig) if args.eig is not None else None
    if eig_path is not None and not eig_path.is_file():
        raise BuddyError(f"--eig {eig_path}: no such file")
    if args.usd is None and args.rrd is None:
        stem = run_dir / "export" if run_dir is not None else EXPORT_DIR / f"{scene}-{agents[0]}-{agents[1]}"
        args.usd, args.rrd = f"{stem}.usda", f"{stem}.rrd"
    usd = check_output(Path(args.usd), "--usd", USD_SUFFIXES) if args.usd is not None else None
    rrd = check_output(Path(args.rrd), "--rrd", (".rrd",)) if args.rrd is not None else None

    import torch

    torch.set_num_threads(1)
    progress = not args.no_progress
    if run_dir is not None:
        written = export_policy(run_dir, info, usd, rrd, args.device, progress)
    else:
        written = export_scene(scene, agents, usd, rrd, args.seed, eig_path, args.device, progress, args.kinematic)
    for kind, path in written.items():
        print(f"wrote {kind}: {path}", file=sys.stderr)
    if args.spawn and "rrd" in written:
        spawn_viewer(written["rrd"])


if __name__ == "__main__":
    main()
