"""Benchmark of the world batch: Newton (SolverMuJoCo) against C MuJoCo.

Steps N worlds of one agent pair with zero actions (PD targets at the neutral pose) and reports
world-steps per second (one world advanced by one sim step of 1/120 s), in the same run as the same
pair composed into one C MuJoCo model (``mujoco.MjSpec.attach``) stepped by ``mujoco.rollout`` with one
thread and with every core. Newton runs on ``--device`` (cpu, or cuda through a captured CUDA graph of
two steps) with ``--physics``: "mujoco_c" (the CPU default: ``buddy_warp.mujoco_c``, SolverMuJoCo's
conversions around C MuJoCo's step of each world, on every core) or "mujoco_warp" (mujoco_warp's
kernels; the GPU default). A full run on the CPU with mujoco_c also times mujoco_warp, for
comparison. C MuJoCo always runs on the CPU.
``--solver-options`` (JSON) changes the solver on both sides alike (same model, same dt, same
solver settings), so the ratio compares like with like. Also measured: the full environment step
(reward and observations included), Newton split over ``--processes`` processes (CPU only), the PD
tracking error after ``--seconds``
(against the targets, and against C MuJoCo from the same start), and where Newton's step spends its
time (per-kernel wall time and launches per step, CPU only).

    python -m bench.sim --agents humanoid,humanoid --worlds 64 --seconds 5 --json out/sim.json
    python -m bench.sim --physics mujoco_warp --worlds 64            # mujoco_warp's kernels on the CPU
    python -m bench.sim --device cuda --worlds 4096 --json out/sim_cuda.json
    python -m bench.sim --solver-options '{"solver": "cg", "iterations": 6}' --seconds 1
    python -m bench.sim --sweep --seconds 0.5 --json out/sim_sweep.json   # every pairing, N = 1 ... 1024
    python -m bench.sim --sweep --agents humanoid,humanoid --device cuda --max-worlds 4096 --json out/cuda.json
"""

from __future__ import annotations

import argparse
import collections
import itertools
import json
import multiprocessing as mp
import os
import queue as queue_module
import sys
import time

import numpy as np
import torch

from buddy_warp.atomic import write_text_atomic
from buddy_warp.embodiments import EMBODIMENT_NAMES, Embodiment, get_embodiment
from buddy_warp.errors import BuddyError, report_errors
from buddy_warp.mujoco_c import PHYSICS, default_threads, resolve_physics
from buddy_warp.pipeline import parse_agents
from buddy_warp.world import WorldBatch, build_world_batch, check_solver_options, pair_solver_options

DEFAULT_PAIR = ("humanoid", "humanoid")

SIM_DT = 1.0 / 120.0
SWEEP_WORLDS = (1, 4, 16, 64, 256, 1024, 4096)
#: SolverMuJoCo arguments that are also fields of C MuJoCo's ``mjOption`` (applied to both sides);
#: string values map to MuJoCo's enums. Others (njmax, nconmax, ...) size Newton's buffers only.
_MJ_ENUMS = {
    "solver": {"cg": 1, "newton": 2},
    "cone": {"pyramidal": 0, "elliptic": 1},
    "integrator": {"euler": 0, "rk4": 1, "implicit": 2, "implicitfast": 3},
    "jacobian": {"dense": 0, "sparse": 1, "auto": 2},
}
_MJ_OPTIONS = ("solver", "cone", "integrator", "jacobian", "iterations", "ls_iterations", "tolerance", "ls_tolerance", "impratio")


def world_batch(
    agents: tuple[str, str], worlds: int, device: str = "cpu", options: dict | None = None,
    physics: str = "mujoco_warp", threads: int | None = None,
) -> WorldBatch:
    """``build_world_batch`` of the pair named by ``agents`` (at the neutral pose)."""
    return build_world_batch((get_embodiment(agents[0]), get_embodiment(agents[1])), worlds, device, physics, options, threads)


class PairStepper:
    """Advances a batch two sim steps at a time (state_0 -> state_1 -> state_0, so the result is
    always in ``state_0``). On a CUDA device the two steps are one captured CUDA graph: what is timed
    is then the GPU's work, not Python's launch loop; on the CPU Warp runs each launch synchronously
    and there is nothing to capture."""

    def __init__(self, solver, state_0, state_1, control, device: str) -> None:
        import warp as wp

        self.solver, self.state_0, self.state_1, self.control = solver, state_0, state_1, control
        self.graph = None
        self.capture_error = None
        if wp.get_device(device).is_cuda:
            self._two_steps()  # compiles every kernel before the capture
            try:
                with wp.ScopedCapture(device=device) as capture:
                    self._two_steps()
                self.graph = capture.graph
            except Exception as e:  # not capturable: time the launch loop instead, and say so
                self.capture_error = f"{type(e).__name__}: {e}"

    def _two_steps(self) -> None:
        self.solver.step(self.state_0, self.state_1, self.control, None, SIM_DT)
        self.solver.step(self.state_1, self.state_0, self.control, None, SIM_DT)

    def run(self, steps: int) -> None:
        """Advance by ``steps`` (even) sim steps and wait for the device."""
        import warp as wp

        for _ in range(steps // 2):
            if self.graph is not None:
                wp.capture_launch(self.graph)
            else:
                self._two_steps()
        wp.synchronize()


def newton_rate(
    agents: tuple[str, str], worlds: int, steps: int, device: str = "cpu", options: dict | None = None,
    physics: str = "mujoco_warp", threads: int | None = None,
) -> dict:
    """World-steps/s of the bare Newton batch, and the hinge tracking error after ``steps`` (even)."""
    import warp as wp

    batch = world_batch(agents, worlds, device, options, physics, threads)
    s0, control, world = batch.state_0, batch.control, batch.world
    stepper = PairStepper(batch.solver, s0, batch.state_1, control, device)
    stepper.run(4)  # warm-up (and, on CPU, the first launches of every kernel)
    start = time.perf_counter()
    stepper.run(steps)
    elapsed = time.perf_counter() - start
    q = wp.to_torch(s0.joint_q).view(worlds, -1).cpu()
    target = wp.to_torch(control.joint_target_q).view(worlds, -1).cpu()
    errors = []
    for slot in world.agents:
        position = torch.as_tensor(~slot.embodiment.velocity_controlled)
        errors.append((q[:, slot.joint_coords] - target[:, slot.joint_coords]).abs()[:, position])
    err = torch.cat(errors, dim=1)
    return {
        "world_steps_per_s": worlds * steps / elapsed,
        "seconds": elapsed,
        "cuda_graph": stepper.graph is not None,
        "cuda_graph_error": stepper.capture_error,
        "tracking_error_max_rad": float(err.max()),
        "tracking_error_mean_rad": float(err.mean()),
        "final_joint_q": q[0].numpy().astype(np.float64),
    }


def _stand_graph():
    """A demonstration of two adults standing 1.2 m apart facing each other (root edge only + hands)."""
    from buddy_warp import skeleton
    from buddy_warp.clip import InteractionClip
    from buddy_warp.eig import EmbeddedGraph

    frames = 600
    rest = skeleton.rest_positions()
    facing = rest * np.array([-1.0, -1.0, 1.0]) + np.array([1.2, 0.0, 0.0])
    positions = np.stack([np.broadcast_to(rest, (frames, 22, 3)), np.broadcast_to(facing, (frames, 22, 3))], axis=1)
    clip = InteractionClip(positions.astype(np.float32), 30.0, "stand")
    j = skeleton.JOINT_INDEX
    edges = np.array([(0, 0), (j["r_wrist"], j["r_wrist"]), (j["l_wrist"], j["l_wrist"]), (j["head"], j["head"])], np.int32)
    return EmbeddedGraph.from_edges(clip, np.broadcast_to(edges, (frames, 4, 2)).copy())


def time_env_steps(env, warmup: int, steps: int) -> float:
    """Seconds that ``steps`` zero-action policy steps of ``env`` take after ``warmup`` untimed ones
    (the device synchronised before and after)."""
    import warp as wp

    zero = [torch.zeros(env.num_worlds, n, device=env.device) for n in env.action_dims]
    for _ in range(warmup):
        env.step(zero)
    wp.synchronize()
    start = time.perf_counter()
    for _ in range(steps):
        env.step(zero)
    wp.synchronize()
    return time.perf_counter() - start


def env_rate(
    agents: tuple[str, str], worlds: int, steps: int, device: str = "cpu", options: dict | None = None,
    physics: str = "mujoco_warp",
) -> dict:
    """Sim world-steps/s of ``InteractionEnv.step`` (physics, reward, observations, resets)."""
    from buddy_warp.env import EnvConfig, InteractionEnv

    config = EnvConfig(episode_seconds=5.0, solver_options=dict(options or {}), physics=physics)
    env = InteractionEnv(agents, _stand_graph(), worlds, device, seed=0, config=config)
    env.reset()
    policy_steps = max(1, steps // env.decimation)
    elapsed = time_env_steps(env, 2, policy_steps)
    return {"world_steps_per_s": worlds * policy_steps * env.decimation / elapsed, "policy_steps_per_s": worlds * policy_steps / elapsed}


_PROCESS_TIMEOUT_S = 900.0  # build + compile + warm-up + the timed steps of one process, at most


def _process_worker(index: int, agents, worlds: int, steps: int, options: dict, barrier, queue, physics: str = "mujoco_warp") -> None:
    """One process of ``processes_rate``: build and warm up its own batch, wait for the others, time
    ``steps`` steps, send (index, worlds, start, end) or (index, "error", message)."""
    try:
        torch.set_num_threads(1)
        import warp as wp

        wp.config.quiet = True
        batch = world_batch(agents, worlds, "cpu", options, physics, 1)
        stepper = PairStepper(batch.solver, batch.state_0, batch.state_1, batch.control, "cpu")
        stepper.run(4)
        barrier.wait(timeout=_PROCESS_TIMEOUT_S)
        start = time.monotonic()  # CLOCK_MONOTONIC: one clock for every process of the machine
        stepper.run(steps)
        queue.put((index, worlds, start, time.monotonic()))
    except BaseException as e:  # the parent reports it; a broken barrier releases the others
        barrier.abort()
        queue.put((index, "error", f"{type(e).__name__}: {e}"))


def processes_rate(
    agents: tuple[str, str], worlds: int, steps: int, options: dict | None = None, parts: int = 2, physics: str = "mujoco_warp",
) -> dict:
    """World-steps/s of ``parts`` processes, each stepping its own share of the ``worlds`` (the shares
    differ by at most one world) from a common start (a barrier after every process has built,
    compiled and warmed up its batch). Combined rate: all world-steps over the span from the first
    start to the last end; ``overlap`` is the fraction of that span in which all ran at once (1.0:
    truly in parallel). A crashed or failing process gives {"crashed": ...} instead of hanging."""
    ctx = mp.get_context("spawn")
    barrier, queue = ctx.Barrier(parts), ctx.Queue()
    shares = [worlds // parts + (1 if i < worlds % parts else 0) for i in range(parts)]
    procs = [
        ctx.Process(target=_process_worker, args=(i, agents, n, steps, dict(options or {}), barrier, queue, physics))
        for i, n in enumerate(shares)
    ]
    for p in procs:
        p.start()
    results, failures = [], []
    deadline = time.monotonic() + _PROCESS_TIMEOUT_S
    while len(results) + len(failures) < parts and time.monotonic() < deadline:
        try:
            item = queue.get(timeout=1.0)
        except queue_module.Empty:  # has a process died without reporting (a segfault)?
            dead = [i for i, p in enumerate(procs) if p.exitcode not in (None, 0)]
            if dead:
                failures.append(f"process {dead[0]} exited with code {procs[dead[0]].exitcode}")
                break
            continue
        (failures if item[1] == "error" else results).append(item)
    for p in procs:
        p.join(timeout=5.0)
        if p.is_alive():
            p.terminate()
            p.join()
    if failures or len(results) < parts:
        return {"crashed": "; ".join(str(f) for f in failures) or "timed out", "parts": parts}
    first, last = min(r[2] for r in results), max(r[3] for r in results)
    overlap = max(0.0, min(r[3] for r in results) - max(r[2] for r in results)) / (last - first)
    return {
        "world_steps_per_s": sum(r[1] for r in results) * steps / (last - first),
        "parts": parts,
        "worlds_per_process": shares,
        "per_process_world_steps_per_s": [r[1] * steps / (r[3] - r[2]) for r in sorted(results)],
        "overlap": overlap,
    }


# ----------------------------------------------------------------------------- C MuJoCo


def mujoco_pair_model(embodiments: tuple[Embodiment, Embodiment]):
    """The pair as one C MuJoCo model: both MJCFs attached to a world with a floor, dt = SIM_DT.

    Returns (model, initial qpos [nq], ctrl [nu]): the neutral poses (agent 1 two metres ahead,
    as in the Newton template) and the neutral PD targets.
    """
    import mujoco

    spec = mujoco.MjSpec()
    spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0.0, 0.0, 1.0])
    children = [mujoco.MjSpec.from_string(e.mjcf_text()) for e in embodiments]
    spec.option.timestep = children[0].option.timestep  # no attach conflict; SIM_DT is set on the model
    spec.option.integrator = children[0].option.integrator
    for i, child in enumerate(children):
        frame = spec.worldbody.add_frame(pos=[2.0 * i, 0.0, 0.0])
        spec.attach(child, frame=frame, prefix=f"agent{i}_")
    model = spec.compile()
    model.opt.timestep = SIM_DT
    qpos = []
    for i, emb in enumerate(embodiments):
        q = np.asarray(emb.neutral_joint_q, dtype=np.float64).copy()
        q[0] += 2.0 * i
        qpos.append(np.concatenate([q[:3], q[6:7], q[3:6], q[7:]]))  # xyzw -> MuJoCo's wxyz
    ctrl = np.concatenate([np.asarray(e.action_offset, dtype=np.float64) for e in embodiments])
    return model, np.concatenate(qpos), ctrl


def apply_solver_options(model, options: dict) -> None:
    """Set the ``options`` that C MuJoCo has (``_MJ_OPTIONS``) on ``model.opt``, as Newton sets them."""
    for key in _MJ_OPTIONS:
        if key in options:
            value = options[key]
            if isinstance(value, str):
                value = _MJ_ENUMS[key][value.lower()]
            setattr(model.opt, key, value)


def mujoco_c_rate(agents: tuple[str, str], worlds: int, steps: int, threads: int, options: dict | None = None) -> dict:
    """World-steps/s of ``mujoco.rollout`` of ``worlds`` copies for ``steps`` steps on ``threads`` threads."""
    import mujoco
    from mujoco import rollout

    model, qpos, ctrl = mujoco_pair_model((get_embodiment(agents[0]), get_embodiment(agents[1])))
    apply_solver_options(model, options or {})
    data = mujoco.MjData(model)
    data.qpos[:] = qpos
    data.ctrl[:] = ctrl
    mujoco.mj_forward(model, data)
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    state = np.empty(mujoco.mj_stateSize(model, spec))
    mujoco.mj_getState(model, data, state, spec)
    initial = np.tile(state, (worlds, 1))
    control = np.tile(ctrl, (worlds, steps, 1))
    datas = [mujoco.MjData(model) for _ in range(threads)]
    rollout.rollout(model, datas, initial[:1], control[:1, :2], nstep=2)  # warm-up
    start = time.perf_counter()
    out_state, _ = rollout.rollout(model, datas, initial, control, nstep=steps)
    elapsed = time.perf_counter() - start
    final = out_state[0, -1, 1 : 1 + model.nq]  # FULLPHYSICS: time, then qpos
    return {"world_steps_per_s": worlds * steps / elapsed, "threads": threads, "final_qpos": final}


def _newton_coords_from_qpos(qpos: np.ndarray, embodiments: tuple[Embodiment, Embodiment]) -> np.ndarray:
    """C MuJoCo qpos of the pair -> Newton joint coordinates (quaternions wxyz -> xyzw)."""
    out, start = [], 0
    for emb in embodiments:
        q = qpos[start : start + emb.coord_count]
        out.append(np.concatenate([q[:3], q[4:7], q[3:4], q[7:]]))
        start += emb.coord_count
    return np.concatenate(out)


# ----------------------------------------------------------------------------- profile


def kernel_profile(
    agents: tuple[str, str], worlds: int, steps: int = 10, top: int = 12, options: dict | None = None, physics: str = "mujoco_warp",
) -> dict:
    """Where one Newton step's time goes: wall time and launches per step of each kernel (Warp CPU
    launches run synchronously, so timing the launch call times the kernel plus its launch cost);
    with mujoco_c, the Warp launches are SolverMuJoCo's conversions and the rest is C MuJoCo."""
    import warp as wp

    batch = world_batch(agents, worlds, "cpu", options, physics)
    solver, s0, s1, control = batch.solver, batch.state_0, batch.state_1, batch.control
    for _ in range(3):
        solver.step(s0, s1, control, None, SIM_DT)
        s0, s1 = s1, s0
    stats: dict[str, list] = collections.defaultdict(lambda: [0, 0.0])
    originals = {name: getattr(wp, name) for name in ("launch", "launch_tiled") if hasattr(wp, name)}

    def timed(fn):
        def launch(kernel, *args, **kwargs):
            t = time.perf_counter()
            result = fn(kernel, *args, **kwargs)
            entry = stats[getattr(kernel, "key", str(kernel))]
            entry[0] += 1
            entry[1] += time.perf_counter() - t
            return result

        return launch

    try:
        for name, fn in originals.items():
            setattr(wp, name, timed(fn))
        start = time.perf_counter()
        for _ in range(steps):
            solver.step(s0, s1, control, None, SIM_DT)
            s0, s1 = s1, s0
        elapsed = time.perf_counter() - start
    finally:
        for name, fn in originals.items():
            setattr(wp, name, fn)
    launched = sum(v[1] for v in stats.values())
    ranked = sorted(stats.items(), key=lambda kv: -kv[1][1])[:top]
    return {
        "ms_per_step": 1e3 * elapsed / steps,
        "launches_per_step": sum(v[0] for v in stats.values()) / steps,
        "ms_in_launches_per_step": 1e3 * launched / steps,
        "top_kernels": [
            {"kernel": k.split("__locals__")[0], "ms_per_step": 1e3 * t / steps, "launches_per_step": n / steps}
            for k, (n, t) in ranked
        ],
    }


# ----------------------------------------------------------------------------- the run


def measure(
    agents: tuple[str, str],
    worlds: int,
    seconds: float,
    full: bool,
    device: str = "cpu",
    options: dict | None = None,
    processes: int = 2,
    physics: str = "auto",
) -> dict:
    """One row: Newton (on ``device``, with ``physics``) and C MuJoCo (CPU) on ``worlds`` worlds for
    ``seconds`` of simulated time, both with the solver ``options`` (on top of
    ``pair_solver_options``)."""
    options = dict(options or {})
    physics = resolve_physics(physics, device)
    steps = 2 * max(1, int(round(seconds / SIM_DT / 2)))  # whole pairs of steps (PairStepper)
    embodiments = (get_embodiment(agents[0]), get_embodiment(agents[1]))
    newton_result = newton_rate(agents, worlds, steps, device, options, physics)
    c1 = mujoco_c_rate(agents, worlds, steps, threads=1, options=options)
    cores = os.cpu_count() or 1
    cn = mujoco_c_rate(agents, worlds, steps, threads=cores, options=options) if cores > 1 else c1
    best_c = max(c1["world_steps_per_s"], cn["world_steps_per_s"])
    on_cpu = device == "cpu"
    solver_options = pair_solver_options(embodiments, options)
    row = {
        "agents": list(agents),
        "worlds": worlds,
        "sim_steps": steps,
        "device": device,
        "cuda_graph": newton_result["cuda_graph"],
        "cuda_graph_error": newton_result["cuda_graph_error"],
        "physics": physics,
        "physics_threads": default_threads() if physics == "mujoco_c" else None,
        "solver_options": solver_options,
        "options_newton_only": sorted(k for k in solver_options if k not in _MJ_OPTIONS),
        "load_average_1min": os.getloadavg()[0],
        "world_steps_per_s": newton_result["world_steps_per_s"],
        "tracking_error_max_rad": newton_result["tracking_error_max_rad"],
        "tracking_error_mean_rad": newton_result["tracking_error_mean_rad"],
        "baseline": {
            "mujoco_c_world_steps_per_s": best_c,
            "mujoco_c_1_thread_world_steps_per_s": c1["world_steps_per_s"],
            f"mujoco_c_{cores}_threads_world_steps_per_s": cn["world_steps_per_s"],
        },
        "ratio_newton_to_mujoco_c": newton_result["world_steps_per_s"] / best_c,
    }
    if full:
        # Same start, same targets, same dt: how far Newton's joint angles end from C MuJoCo's.
        c_coords = _newton_coords_from_qpos(c1["final_qpos"], embodiments)
        n_coords = newton_result["final_joint_q"]
        hinge = np.concatenate(
            [
                (np.arange(e.action_dim) + s + 7)[~e.velocity_controlled]  # position-driven joints only
                for s, e in zip((0, embodiments[0].coord_count), embodiments)
            ]
        )
        row["hinge_difference_to_mujoco_c_max_rad"] = float(np.abs(c_coords[hinge] - n_coords[hinge]).max())
        row["env_step"] = env_rate(agents, worlds, steps, device, options, physics)
        if physics == "mujoco_c":  # the same batch on one thread, and the other physics for comparison
            row["one_thread"] = newton_rate(agents, worlds, steps, device, options, physics, threads=1)
            row["mujoco_warp"] = newton_rate(agents, worlds, steps, device, options, "mujoco_warp")
            for key in ("one_thread", "mujoco_warp"):
                row[key].pop("final_joint_q")
            row["ratio_mujoco_warp_to_mujoco_c"] = row["mujoco_warp"]["world_steps_per_s"] / best_c
        if on_cpu and processes > 1 and worlds >= processes:
            row["processes"] = processes_rate(agents, worlds, steps, options, processes, physics)
            row["ratio_processes_to_mujoco_c"] = row["processes"].get("world_steps_per_s", 0.0) / best_c
        if on_cpu:
            row["profile"] = kernel_profile(agents, worlds, options=options, physics=physics)
    return row


def print_table(rows: list[dict]) -> None:
    print(f"{'agents':<20} {'N':>5} {'physics':<12} {'Newton ws/s':>12} {'MuJoCo C ws/s':>14} {'ratio':>6} {'track err':>10}")
    for r in rows:
        print(
            f"{','.join(r['agents']):<20} {r['worlds']:>5} {r['physics']:<12} {r['world_steps_per_s']:>12.0f} "
            f"{r['baseline']['mujoco_c_world_steps_per_s']:>14.0f} {r['ratio_newton_to_mujoco_c']:>6.2f} "
            f"{r['tracking_error_max_rad']:>10.4f}"
        )
        for key in ("env_step", "one_thread", "mujoco_warp", "processes"):
            if key in r and "crashed" in r[key]:
                print(f"    {key:<14} crashed ({r[key]['crashed']})")
            elif key in r:
                extra = ""
                if key == "processes":
                    p = r[key]
                    extra = f" ({p['parts']} processes, overlap {p['overlap']:.2f}, ratio {r['ratio_processes_to_mujoco_c']:.2f})"
                elif key == "mujoco_warp":
                    extra = f" (ratio {r['ratio_mujoco_warp_to_mujoco_c']:.2f})"
                print(f"    {key:<14} {r[key]['world_steps_per_s']:>10.0f} world-steps/s{extra}")
        if "hinge_difference_to_mujoco_c_max_rad" in r:
            print(f"    hinge difference to C MuJoCo after {r['sim_steps']} steps: {r['hinge_difference_to_mujoco_c_max_rad']:.4f} rad")
        if "profile" in r:
            p = r["profile"]
            print(f"    profile: {p['ms_per_step']:.1f} ms/step, {p['launches_per_step']:.0f} launches/step, {p['ms_in_launches_per_step']:.1f} ms in launches")
            for k in p["top_kernels"]:
                print(f"      {k['ms_per_step']:7.2f} ms  {k['launches_per_step']:5.1f}x  {k['kernel']}")


def parse_solver_options(text: str) -> dict:
    """``--solver-options`` JSON -> dict of SolverMuJoCo keyword arguments (BuddyError if not)."""
    try:
        options = json.loads(text)
    except json.JSONDecodeError as e:
        raise BuddyError(f"--solver-options is not JSON ({e}): {text!r}") from None
    check_solver_options(options, "--solver-options")
    for key, value in options.items():
        if key in _MJ_ENUMS and isinstance(value, str) and value.lower() not in _MJ_ENUMS[key]:
            raise BuddyError(f"--solver-options: {key}={value!r}, expected one of {sorted(_MJ_ENUMS[key])}")
    return options


@report_errors
def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument(
        "--agents", default=None, help="two embodiments, e.g. humanoid,stretch (default humanoid,humanoid; with --sweep: that pair only)"
    )
    parser.add_argument("--worlds", type=int, default=64, help="number of worlds")
    parser.add_argument("--seconds", type=float, default=1.0, help="simulated seconds per measurement")
    parser.add_argument("--sweep", action="store_true", help=f"every pairing and N in {SWEEP_WORLDS} (no extras)")
    parser.add_argument("--max-worlds", type=int, default=1024, help=f"largest N of the sweep (of {SWEEP_WORLDS})")
    parser.add_argument("--device", default="cpu", choices=("cpu", "cuda"), help="where Newton runs (C MuJoCo: CPU)")
    parser.add_argument("--solver-options", default="{}", help="JSON of SolverMuJoCo options, applied to C MuJoCo too")
    parser.add_argument("--processes", type=int, default=2, help="Newton processes of the split-batch measurement (CPU; 0: skip)")
    parser.add_argument(
        "--physics", default="auto", choices=PHYSICS,
        help="Newton's physics: mujoco_c (C MuJoCo's step inside SolverMuJoCo, every core) or mujoco_warp "
        "(its kernels); auto: mujoco_c on the CPU, mujoco_warp on cuda",
    )
    parser.add_argument("--json", default=None, help="write the results here (atomically)")
    args = parser.parse_args(argv)
    if args.worlds < 1 or args.seconds <= 0:
        raise BuddyError(f"--worlds must be >= 1 and --seconds > 0, got {args.worlds} and {args.seconds}")
    torch.set_num_threads(1)
    import warp as wp

    wp.config.quiet = True
    if args.device == "cuda" and not wp.is_cuda_available():
        raise BuddyError("--device cuda: Warp finds no CUDA device on this machine")
    options = parse_solver_options(args.solver_options)
    resolve_physics(args.physics, args.device)
    from tqdm import tqdm

    if args.sweep:
        if args.agents is None:
            pairs = list(itertools.combinations_with_replacement(EMBODIMENT_NAMES, 2))
        else:
            pairs = [parse_agents(args.agents, DEFAULT_PAIR)]
        jobs = [(p, n, False) for p in pairs for n in SWEEP_WORLDS if n <= args.max_worlds]
    else:
        jobs = [(parse_agents(args.agents, DEFAULT_PAIR), args.worlds, True)]
    rows = [
        measure(agents, n, args.seconds, full, args.device, options, args.processes, args.physics)
        for agents, n, full in tqdm(jobs, desc="bench.sim", file=sys.stderr)
    ]
    print_table(rows)
    if args.json:
        report = {"sim_dt": SIM_DT, "device": args.device, "cpu_count": os.cpu_count(), "rows": rows}
        write_text_atomic(args.json, json.dumps(report, indent=2, default=float))
    return 0


if __name__ == "__main__":
    sys.exit(main())
