"""Accuracy and speed of the IK retargeting (``buddy_warp.retarget.ik_retarget``) per body and scene.

    python -m bench.retarget --bodies humanoid child stretch go2ar --scenes circling handshake --json FILE

For each body, scene (seed 0) and demonstrator, the retargeted coordinates are posed by
``newton.eval_fk`` on a model of their own and compared with the scaled targets the retargeting
aims at (``retarget_targets``): end-effector placement error (mean and p95 over frames, m, per end
effector and all together), root position error, root orientation error (deg), joint coordinates
outside their limits, the largest per-frame hinge step (p95, rad: jitter), and seconds per clip
(the first call, which builds the models, and a second, timed call).
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from buddy_warp.atomic import write_text_atomic
from buddy_warp.embodiments import EMBODIMENT_NAMES, ROOT_COORDS, get_embodiment
from buddy_warp.errors import BuddyError, report_errors
from buddy_warp.quat import quat_conjugate, quat_mul, quat_rotate, rotation_vector
from buddy_warp.retarget import ik_retarget, retarget_targets

DEFAULT_JSON = "bench/results/retarget_cpu_2core.json"


def posed_points(body: str, joint_q: np.ndarray, bodies: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """World points [T, P, 3] of the body points (``bodies`` [P], ``offsets`` [P, 3]) posed at joint_q [T, coords]."""
    import newton
    import warp as wp

    builder = newton.ModelBuilder()
    get_embodiment(body).add_to_builder(builder)
    model = builder.finalize(device="cpu")
    state = model.state()
    points = np.empty((len(joint_q), len(bodies), 3))
    for t, q in enumerate(joint_q):
        newton.eval_fk(model, wp.array(q.astype(np.float32), dtype=float, device="cpu"), model.joint_qd, state)
        b = state.body_q.numpy().astype(np.float64)[bodies]
        points[t] = b[:, :3] + quat_rotate(b[:, 3:], offsets)
    return points


def _mean_p95(x: np.ndarray) -> dict:
    return {"mean": float(np.mean(x)), "p95": float(np.percentile(x, 95))}


def measure(clip, person: int, body: str) -> dict:
    """The figures of one demonstrator retargeted to ``body`` (see the module docstring)."""
    start = time.perf_counter()
    ik_retarget(clip, person, body)
    first_s = time.perf_counter() - start
    start = time.perf_counter()
    joint_q = ik_retarget(clip, person, body).astype(np.float64)
    seconds = time.perf_counter() - start

    e = get_embodiment(body)
    targets = retarget_targets(clip, person, body)
    error = np.linalg.norm(posed_points(body, joint_q, targets.bodies, targets.offsets) - targets.points, axis=-1)
    turn = np.linalg.norm(rotation_vector(quat_mul(targets.root_rotation, quat_conjugate(joint_q[:, 3:7]))), axis=-1)
    hinges = joint_q[:, ROOT_COORDS:]
    lower = np.array([j.lower for j in e.actuated_joints])
    upper = np.array([j.upper for j in e.actuated_joints])
    outside = np.maximum(hinges - upper, 0.0) + np.maximum(lower - hinges, 0.0)
    position = np.array([j.mode == "position" for j in e.actuated_joints])
    step = np.abs(np.diff(hinges[:, position], axis=0)).max(axis=1)
    return {
        "body": body,
        "scene": clip.scene,
        "person": person,
        "frames": int(clip.num_frames),
        "end_effector_m": _mean_p95(error[:, 1:]),
        "per_end_effector_m": {n: _mean_p95(error[:, k]) for k, n in enumerate(targets.names) if k > 0},
        "root_m": _mean_p95(error[:, 0]),
        "root_orientation_deg": _mean_p95(np.degrees(turn)),
        "limit_violations": int(np.sum(outside > 1e-5)),
        "limit_violation_max": float(outside.max()),
        "hinge_step_p95_rad": float(np.percentile(step, 95)),
        "seconds_per_clip": seconds,
        "first_call_s": first_s,
    }


def table(rows: list[dict]) -> str:
    head = f"{'body':<9}{'scene':<11}{'p':>2}  {'EE mean':>8}{'EE p95':>8}{'root':>7}{'rot deg':>8}{'lim':>5}{'step':>6}{'s/clip':>8}"
    lines = [head, "-" * len(head)]
    for r in rows:
        lines.append(
            f"{r['body']:<9}{r['scene']:<11}{r['person']:>2}  {r['end_effector_m']['mean']:>8.4f}"
            f"{r['end_effector_m']['p95']:>8.4f}{r['root_m']['mean']:>7.4f}{r['root_orientation_deg']['mean']:>8.2f}"
            f"{r['limit_violations']:>5}{r['hinge_step_p95_rad']:>6.3f}{r['seconds_per_clip']:>8.2f}"
        )
    return "\n".join(lines)


@report_errors
def main(argv: list[str] | None = None) -> int:
    import scenes

    parser = argparse.ArgumentParser(prog="python -m bench.retarget", description=__doc__.split("\n\n")[0])
    parser.add_argument("--bodies", nargs="+", default=list(EMBODIMENT_NAMES), help="embodiment names")
    parser.add_argument("--scenes", nargs="+", default=["circling", "handshake"], help="scene names (seed 0)")
    parser.add_argument("--persons", nargs="+", type=int, default=[0], help="demonstrators: 0, 1 or both")
    parser.add_argument("--frames", type=int, default=0, help="use only the first N frames of each clip (0: all)")
    parser.add_argument("--json", default=DEFAULT_JSON, help="where to write the rows (atomically)")
    args = parser.parse_args(argv)
    for body in args.bodies:
        get_embodiment(body)
    if args.frames < 0 or any(p not in (0, 1) for p in args.persons):
        raise BuddyError("--frames must be >= 0 and --persons 0 or 1")
    rows = []
    for scene in args.scenes:
        clip = scenes.generate(scene, 0)
        if args.frames:
            clip = type(clip)(clip.positions[: args.frames], clip.fps, clip.scene)
        for body in args.bodies:
            for person in args.persons:
                rows.append(measure(clip, person, body))
                print(table(rows[-1:]).splitlines()[-1], flush=True)
    print(table(rows))
    write_text_atomic(args.json, json.dumps({"rows": rows}, indent=2) + "\n")
    print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
