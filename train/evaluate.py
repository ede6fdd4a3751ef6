"""Evaluation of a transfer run: interaction reward and semantic measures of the trained policy
against two baselines and the demonstration.

``python -m train.evaluate --run DIR --episodes N --json FILE`` rebuilds the run's env from
``DIR/run.json`` (its own env configuration) and ``DIR/eig.npz``, loads ``DIR/checkpoint.pt`` and
plays, each for N episodes from the same start frames and once over the whole clip from frame 0:
the policy (mean action), the zero action, and the IK-retargeting baseline
(``buddy_warp.evaluation``). It prints short tables (r_ic per step; contact, relative motion,
timing and falls of the whole clip beside the demonstration's, ``buddy_warp.semantics``) and writes
the full figures (default ``DIR/evaluation.json``, the semantic ones under ``"semantic"``) and the
learning curves (``DIR/learning_curves.png``).
"""

from __future__ import annotations

import argparse
import json
import sys

import torch

from buddy_warp.console import configure_output
from buddy_warp.errors import report_errors
from buddy_warp.evaluation import evaluate_run, summary_table
from buddy_warp.pipeline import check_device


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m train.evaluate", description=__doc__.splitlines()[0])
    p.add_argument("--run", required=True, help="run folder written by train.transfer")
    p.add_argument("--episodes", type=int, default=16, help="random-start episodes per controller")
    p.add_argument("--json", default=None, help="output JSON (default RUN/evaluation.json)")
    p.add_argument("--device", default="cpu")
    p.add_argument("--physics", default=None, choices=("mujoco_c", "mujoco_warp", "auto"),
                   help="physics to evaluate on (default: the run's own; e.g. mujoco_c for a run trained on a GPU)")
    p.add_argument("--verbose", action="store_true", help="show Warp's start-up and module-load messages")
    return p


@report_errors
def main(argv: list[str] | None = None) -> None:
    args = build_parser().parse_args(argv)
    configure_output(args.verbose)
    check_device(args.device)
    torch.set_num_threads(1)
    report = evaluate_run(args.run, args.episodes, args.json, args.device, args.physics)
    print(summary_table(report), file=sys.stderr)
    print(json.dumps(report["interaction_reward"]))


if __name__ == "__main__":
    main()
