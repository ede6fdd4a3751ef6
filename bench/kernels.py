"""Benchmark of the interaction kernels: Warp against torch eager and NumPy, on one machine, in one run.

Two workloads at each world count B:
- full graph: `full_graph_features` of two 22-vertex characters (484 edges x 6) against the same
  broadcasting expression in torch and NumPy;
- fused reward: the interaction reward of k = 4 edges between 2 x 22 vertices gathered from body_q
  (20 bodies a world, per-world reference frame of a 300-frame EIG), Warp's one prepared launch
  against the same computation composed from torch ops (gather from body_q [n, 7], quaternion-rotate
  the offsets, features, reward) and from NumPy ops.

Each timing: warm-up calls, then the median (and the minimum, in the JSON) of repeated calls, each
synchronised; the full graph is timed in each thread layout, and on a GPU also as the kernel alone
(ten calls captured as one CUDA graph and replayed, so no Python around the launch). Run
`python -m bench.kernels --help`. Success looks like: Warp's full-graph kernel at least as fast as
torch at B = 4096 and, on a GPU, within 2x of its memory-bandwidth floor (the bytes it must move at
the bandwidth of a device-to-device copy measured in the same run), and the fused reward at least 3x
faster than the composed torch ops.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import time
from collections.abc import Callable

import numpy as np
import torch
import warp as wp
from tqdm import tqdm

from buddy_warp.atomic import write_text_atomic
from buddy_warp.errors import BuddyError, report_errors
from buddy_warp.quat import quat_rotate
from kernels.interaction_graph import LAYOUTS, full_graph_features
from kernels.rewards import ROOT_EDGE_XY_EPS, FusedInteractionReward, RewardWeights, fused_interaction_reward

VERTICES = 22
EDGES = 4
BODIES_PER_WORLD = 20
FRAMES = 300
WEIGHTS = RewardWeights()
EPS = float(ROOT_EDGE_XY_EPS)


def time_call(call: Callable[[], object], sync: Callable[[], None], budget_s: float = 0.5) -> dict[str, float]:
    """Median and minimum wall time of `call` after warm-up, over 5 to 200 repeats (~budget_s).

    The median is the reported number; the minimum is kept too, since on a machine shared with other
    jobs long calls are preempted more often than short ones.
    """
    for _ in range(3):
        call()
    sync()
    times: list[float] = []
    while len(times) < 5 or (sum(times) < budget_s and len(times) < 200):
        t0 = time.perf_counter()
        call()
        sync()
        times.append(time.perf_counter() - t0)
    return {"median": statistics.median(times), "min": min(times), "repeats": len(times)}


def torch_full_graph(pos_a: torch.Tensor, pos_b: torch.Tensor) -> torch.Tensor:
    a, b = pos_a[:, :, None, :], pos_b[:, None, :, :]
    return torch.cat([b - a, 0.5 * (a + b)], dim=-1).reshape(pos_a.shape[0], -1, 6)


def numpy_full_graph(pos_a: np.ndarray, pos_b: np.ndarray) -> np.ndarray:
    a, b = pos_a[:, :, None, :], pos_b[:, None, :, :]
    return np.concatenate([b - a, 0.5 * (a + b)], axis=-1).reshape(pos_a.shape[0], -1, 6)


def torch_fused_reward(body_q, vertex_body, vertex_offset, ref_edge_index, ref_features, frame, L_sim, L_ref):
    """The fused reward composed from torch ops; body_q [n, 7], vertex_body int64."""
    t = frame.long().clamp(0, ref_features.shape[0] - 1)
    edges = ref_edge_index[t]
    world = torch.arange(frame.shape[0], device=frame.device)[:, None]
    ia, ib = edges[..., 0], edges[..., 1]
    qa, qb = body_q[vertex_body[world, 0, ia]], body_q[vertex_body[world, 1, ib]]
    pa = qa[..., :3] + quat_rotate(qa[..., 3:], vertex_offset[world, 0, ia])
    pb = qb[..., :3] + quat_rotate(qb[..., 3:], vertex_offset[world, 1, ib])
    s, ref = pb - pa, ref_features[t]
    ls, lr = L_sim[:, None], L_ref[:, None]
    ref_length = torch.linalg.vector_norm(ref[..., :3], dim=-1) / lr
    emphasis = 1.0 + WEIGHTS.w_contact * torch.exp(-ref_length / WEIGHTS.contact_scale)
    d_l = (emphasis * (torch.linalg.vector_norm(s, dim=-1) / ls - ref_length).abs()).sum(1)
    d_cp = (0.5 * (pa[..., 2] + pb[..., 2]) / ls - ref[..., 5] / lr).abs().sum(1)
    sxy, rxy = s[:, 0, :2], ref[:, 0, :2]
    ns, nr = torch.linalg.vector_norm(sxy, dim=-1), torch.linalg.vector_norm(rxy, dim=-1)
    defined = (ns >= EPS) & (nr >= EPS)
    d_ed = torch.where(defined, 1.0 - (sxy * rxy).sum(-1) / (ns * nr).clamp_min(EPS * EPS), 1.0)
    reward = 0.9 * torch.exp(-(WEIGHTS.w_l * d_l + WEIGHTS.w_ed * d_ed + WEIGHTS.w_cp * d_cp)) + 0.1 * torch.exp(
        -WEIGHTS.w_far * d_l
    )
    return reward, torch.stack([d_l, d_ed, d_cp, d_l], dim=1)


def numpy_fused_reward(body_q, vertex_body, vertex_offset, ref_edge_index, ref_features, frame, L_sim, L_ref):
    t = np.clip(frame, 0, ref_features.shape[0] - 1)
    edges = ref_edge_index[t]
    world = np.arange(frame.shape[0])[:, None]
    ia, ib = edges[..., 0], edges[..., 1]
    qa, qb = body_q[vertex_body[world, 0, ia]], body_q[vertex_body[world, 1, ib]]
    pa = qa[..., :3] + quat_rotate(qa[..., 3:], vertex_offset[world, 0, ia])
    pb = qb[..., :3] + quat_rotate(qb[..., 3:], vertex_offset[world, 1, ib])
    s, ref = pb - pa, ref_features[t]
    ls, lr = L_sim[:, None], L_ref[:, None]
    ref_length = np.linalg.norm(ref[..., :3], axis=-1) / lr
    emphasis = 1.0 + WEIGHTS.w_contact * np.exp(-ref_length / WEIGHTS.contact_scale)
    d_l = (emphasis * np.abs(np.linalg.norm(s, axis=-1) / ls - ref_length)).sum(1)
    d_cp = np.abs(0.5 * (pa[..., 2] + pb[..., 2]) / ls - ref[..., 5] / lr).sum(1)
    sxy, rxy = s[:, 0, :2], ref[:, 0, :2]
    ns, nr = np.linalg.norm(sxy, axis=-1), np.linalg.norm(rxy, axis=-1)
    defined = (ns >= EPS) & (nr >= EPS)
    d_ed = np.where(defined, 1.0 - (sxy * rxy).sum(-1) / np.maximum(ns * nr, EPS * EPS), 1.0)
    reward = 0.9 * np.exp(-(WEIGHTS.w_l * d_l + WEIGHTS.w_ed * d_ed + WEIGHTS.w_cp * d_cp)) + 0.1 * np.exp(
        -WEIGHTS.w_far * d_l
    )
    return reward, np.stack([d_l, d_ed, d_cp, d_l], axis=1)


def fused_inputs(worlds: int, rng: np.random.Generator) -> dict[str, np.ndarray]:
    """A scene of `worlds` worlds: random body poses, vertex tables, a random reference EIG."""
    bodies = worlds * BODIES_PER_WORLD
    quat = rng.normal(size=(bodies, 4))
    quat /= np.linalg.norm(quat, axis=1, keepdims=True)
    local = rng.integers(0, BODIES_PER_WORLD, (worlds, 2, VERTICES))
    return {
        "body_q": np.concatenate([rng.uniform(-2, 2, (bodies, 3)), quat], 1).astype(np.float32),
        "vertex_body": (local + BODIES_PER_WORLD * np.arange(worlds)[:, None, None]).astype(np.int32),
        "vertex_offset": rng.uniform(-0.2, 0.2, (worlds, 2, VERTICES, 3)).astype(np.float32),
        "ref_edge_index": rng.integers(0, VERTICES, (FRAMES, EDGES, 2)).astype(np.int32),
        "ref_features": rng.normal(size=(FRAMES, EDGES, 6)).astype(np.float32),
        "frame": rng.integers(0, FRAMES, worlds).astype(np.int32),
        "L_sim": rng.uniform(0.5, 1.5, worlds).astype(np.float32),
        "L_ref": np.full(worlds, 1.7, np.float32),
    }


def bench_full_graph(worlds: int, device: str, sync, rng) -> dict[str, dict[str, float]]:
    pos = rng.normal(size=(2, worlds, VERTICES, 3)).astype(np.float32)
    pa, pb = (torch.from_numpy(p).to(device) for p in pos)
    out = torch.empty(worlds, VERTICES * VERTICES, 6, device=device)
    wa, wb = wp.from_torch(pa), wp.from_torch(pb)
    wout = wp.from_torch(out)
    times = {"warp": time_call(lambda: full_graph_features(wa, wb, out=wout), sync)}
    for layout in LAYOUTS:
        times[f"warp_{layout}"] = time_call(lambda layout=layout: full_graph_features(wa, wb, out=wout, layout=layout), sync)
    times["warp_torch_io"] = time_call(lambda: full_graph_features(pa, pb, out=out), sync)
    times["torch"] = time_call(lambda: torch_full_graph(pa, pb), sync)
    if device != "cpu":
        # the kernel alone, without the Python call around its launch: ten calls captured as one
        # CUDA graph and replayed
        for layout in (None, *LAYOUTS):
            with wp.ScopedCapture(device=device) as capture:
                for _ in range(10):
                    full_graph_features(wa, wb, out=wout, layout=layout)
            replay = time_call(lambda: wp.capture_launch(capture.graph), sync)
            key = "warp_kernel" if layout is None else f"warp_kernel_{layout}"
            times[key] = {k: value / 10 if k != "repeats" else value for k, value in replay.items()}
        # the floor: the bytes the kernel must move (read both characters, write every feature) at
        # the bandwidth of a device-to-device copy measured here
        moved = pa.numel() * 4 * 2 + out.numel() * 4
        block = torch.empty(256 * 2**20 // 4, device=device)
        target = torch.empty_like(block)
        copy = time_call(lambda: target.copy_(block), sync)
        bandwidth = 2 * block.numel() * 4 / copy["median"]
        times["bandwidth_floor"] = {"median": moved / bandwidth, "min": moved / bandwidth, "repeats": 1, "bytes_per_s": bandwidth}
    if device == "cpu":
        times["numpy"] = time_call(lambda: numpy_full_graph(pos[0], pos[1]), sync)
    return times


def bench_fused_reward(worlds: int, device: str, sync, rng) -> dict[str, dict[str, float]]:
    arrays = fused_inputs(worlds, rng)
    t = {name: torch.from_numpy(a).to(device) for name, a in arrays.items()}
    fused = FusedInteractionReward(
        t["vertex_body"], t["vertex_offset"], t["ref_edge_index"], t["ref_features"], t["L_sim"], t["L_ref"], WEIGHTS
    )
    body_q = wp.from_torch(t["body_q"], dtype=wp.transform)
    order = ("body_q", "vertex_body", "vertex_offset", "ref_edge_index", "ref_features", "frame", "L_sim", "L_ref")
    torch_args = [t[n] for n in order]
    torch_args[1] = torch_args[1].long()
    torch_args[3] = torch_args[3].long()
    times = {
        "warp": time_call(lambda: fused(body_q, t["frame"]), sync),
        "warp_one_shot": time_call(lambda: fused_interaction_reward(*(t[n] for n in order), WEIGHTS), sync),
        "torch": time_call(lambda: torch_fused_reward(*torch_args), sync),
    }
    if device == "cpu":
        times["numpy"] = time_call(lambda: numpy_fused_reward(*(arrays[n] for n in order)), sync)
    reward_w, _ = fused(body_q, t["frame"])
    reward_t, _ = torch_fused_reward(*torch_args)
    if not torch.allclose(reward_w, reward_t, rtol=1e-4, atol=1e-5):
        raise RuntimeError("the torch composition and the Warp kernel disagree: the benchmark compares unlike things")
    return times


def parse_worlds(text: str) -> list[int]:
    try:
        worlds = [int(w) for w in text.split(",") if w.strip()]
    except ValueError:
        raise BuddyError(f"--worlds must be comma-separated integers, got {text!r}") from None
    if not worlds or min(worlds) < 1:
        raise BuddyError(f"--worlds needs positive world counts, got {text!r}")
    return worlds


def parse_threads(text: str) -> list[int]:
    """Torch thread counts; 0 means torch's default for this machine."""
    try:
        threads = [int(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise BuddyError(f"--torch-threads must be comma-separated integers, got {text!r}") from None
    if not threads or min(threads) < 0:
        raise BuddyError(f"--torch-threads needs counts >= 0 (0 = default), got {text!r}")
    return threads


def print_table(rows: list[dict]) -> None:
    header = (
        f"{'workload':<13}{'B':>7}{'thr':>5}{'warp ms':>10}{'warp+io ms':>12}"
        f"{'torch ms':>10}{'numpy ms':>10}{'torch/warp':>12}{'warp/floor':>12}{'kernel/floor':>14}"
    )
    print(header)
    print("-" * len(header))
    for r in rows:
        t = {name: timing["median"] for name, timing in r["timings"].items()}
        via = t.get("warp_torch_io", t.get("warp_one_shot"))
        numpy_ms = f"{t['numpy'] * 1e3:10.3f}" if "numpy" in t else f"{'-':>10}"
        print(
            f"{r['workload']:<13}{r['worlds']:>7}{r['torch_threads']:>5}{t['warp'] * 1e3:10.3f}{via * 1e3:12.3f}"
            f"{t['torch'] * 1e3:10.3f}{numpy_ms}{t['torch'] / t['warp']:12.2f}"
            + (f"{t['warp'] / t['bandwidth_floor']:12.2f}" if "bandwidth_floor" in t else f"{'-':>12}")
            + (f"{t['warp_kernel'] / t['bandwidth_floor']:14.2f}" if "warp_kernel" in t else f"{'-':>14}")
        )
    for r in rows:
        t = {name: timing["median"] for name, timing in r["timings"].items()}
        if "bandwidth_floor" in t:
            alone = ", ".join(f"{layout} {t[f'warp_kernel_{layout}'] / t['bandwidth_floor']:.2f}x" for layout in LAYOUTS)
            print(f"full graph, B = {r['worlds']}: each layout's kernel alone over the floor: {alone}")


@report_errors
def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="python -m bench.kernels", description=__doc__.split("\n\n")[0])
    parser.add_argument("--device", default="cpu", choices=("cpu", "cuda"))
    parser.add_argument("--worlds", default="64,256,1024,4096,16384", help="comma-separated world counts B")
    parser.add_argument(
        "--torch-threads", default="1", help="comma-separated torch thread counts to run, 0 = torch's default"
    )
    parser.add_argument("--json", default="runs/bench/kernels.json", help="where to write the results (atomically)")
    args = parser.parse_args(argv)
    worlds = parse_worlds(args.worlds)
    threads = parse_threads(args.torch_threads)
    wp.init()  # the benchmark hands Warp torch tensors itself, before any kernel of the project starts it
    if args.device == "cuda" and not (torch.cuda.is_available() and wp.is_cuda_available()):
        raise BuddyError("--device cuda: no CUDA device is available to torch and Warp here")
    default_threads = torch.get_num_threads()
    device = "cuda:0" if args.device == "cuda" else "cpu"

    def sync() -> None:
        wp.synchronize_device(device)
        if args.device == "cuda":
            torch.cuda.synchronize()

    rows = []
    cases = [(n, w, th) for th in threads for w in worlds for n in ("full_graph", "fused_reward")]
    for name, w, th in tqdm(cases, desc="bench.kernels", unit="case"):
        torch.set_num_threads(th or default_threads)
        rng = np.random.default_rng(w)
        run = bench_full_graph if name == "full_graph" else bench_fused_reward
        timings = run(w, device, sync, rng)
        rows.append({"workload": name, "worlds": w, "torch_threads": torch.get_num_threads(), "timings": timings})
    torch.set_num_threads(default_threads)
    print_table(rows)
    report = {
        "device": args.device,
        "machine": platform.processor() or platform.machine(),
        "cpu_count": os.cpu_count(),
        "torch_default_threads": default_threads,
        "warp_cpu_threads": 1,
        "versions": {"warp": wp.__version__, "torch": torch.__version__, "numpy": np.__version__},
        "shapes": {"vertices": VERTICES, "edges": EDGES, "bodies_per_world": BODIES_PER_WORLD, "frames": FRAMES},
        "timing": "seconds per call: median (reported) and min of repeated synchronised calls after 3 warm-ups",
        "load_average_at_end": list(os.getloadavg()),
        "rows": rows,
    }
    write_text_atomic(args.json, json.dumps(report, indent=2) + "\n")
    print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
