"""Does the pretrained low level pay? Transfer from it against transfer from scratch, at an equal
budget, over seeds (``buddy_warp.comparison``).

    python -m bench.low_level --agents go2ar,go2ar --scenes circling sparring --seeds 3 --iterations 80

Each (scene, variant, seed) is one ``train.transfer`` run under ``--out`` (resumable: run the same
command again to go on), evaluated like any run. After each run the table of mean ± spread (per
seed) is printed and written with the per-run figures as JSON. Success looks like: the pretrained
variant above scratch on r_ic and on the semantic figures in every scene, by more than the spread.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from buddy_warp import comparison, pipeline
from buddy_warp.atomic import write_text_atomic
from buddy_warp.errors import BuddyError, report_errors
from buddy_warp.pipeline import check_budget
from scenes import SCENE_NAMES


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m bench.low_level", description=__doc__.split("\n\n")[0])
    p.add_argument("--agents", default="go2ar,go2ar", help="the pair (both low levels pretrained or neither)")
    p.add_argument("--scenes", nargs="+", default=["circling", "sparring"])
    p.add_argument("--seeds", type=int, default=3, help="training seeds per variant: --first-seed .. --first-seed + N - 1")
    p.add_argument("--first-seed", type=int, default=0,
                   help="the first of the seeds (to add seeds beside runs made elsewhere, or split them across machines)")
    budget = p.add_mutually_exclusive_group()
    budget.add_argument("--iterations", type=int, default=None, help="PPO iterations per run (equal experience)")
    budget.add_argument("--minutes", type=float, default=None, help="training minutes per run (default 20)")
    p.add_argument("--worlds", type=int, default=None, help="parallel worlds per run (default: train.transfer's)")
    p.add_argument("--eval-episodes", type=int, default=None, help="evaluation episodes per controller")
    p.add_argument("--pretrained", default=None,
                   help="the pretrained low level(s), as train.transfer takes them (default: its cached ones)")
    p.add_argument("--variants", nargs="+", choices=("pretrained", "scratch"), default=["pretrained", "scratch"],
                   help="which variants to run (default both; one alone to add runs beside another low level's)")
    p.add_argument("--out", default="runs/low-level", help="folder of the runs")
    p.add_argument("--json", default="bench/results/low_level.json", help="where the summary goes")
    return p


@report_errors
def main(argv: list[str] | None = None) -> None:
    args = build_parser().parse_args(argv)
    agents = pipeline.parse_agents(args.agents, ("go2ar", "go2ar"))
    unknown = [s for s in args.scenes if s not in SCENE_NAMES]
    if unknown:
        raise BuddyError(f"unknown scene {unknown[0]!r} (known: {', '.join(SCENE_NAMES)})")
    if args.seeds < 1:
        raise BuddyError(f"--seeds {args.seeds}: need at least one seed")
    if args.first_seed < 0:
        raise BuddyError(f"--first-seed {args.first_seed}: seeds are not negative")
    minutes = 20.0 if args.minutes is None and args.iterations is None else args.minutes
    check_budget(1 if args.worlds is None else args.worlds, minutes, args.iterations)
    pretrained = args.pretrained or ",".join(str(pipeline.default_pretrained_path(a)) for a in agents)
    for path in pretrained.split(","):
        if not Path(path).is_file():
            raise BuddyError(f"{path}: no pretrained low level (make it with python -m train.pretrain --agent ...)")
    both = (comparison.Variant("pretrained", ("--pretrained", pretrained)), comparison.Variant("scratch", ("--pretrained", "none")))
    variants = [v for v in both if v.name in args.variants]
    seeds, out = list(range(args.first_seed, args.first_seed + args.seeds)), Path(args.out)

    def report() -> None:
        rows = comparison.summarise(args.scenes, variants, seeds, out)
        print(comparison.summary_markdown(rows), flush=True)
        payload = {"agents": list(agents), "minutes": minutes, "iterations": args.iterations, "worlds": args.worlds,
                   "eval_episodes": args.eval_episodes, "rows": rows}  # fmt: skip
        write_text_atomic(Path(args.json), json.dumps(payload, indent=2) + "\n")

    results = comparison.run_comparison(args.scenes, agents, variants, seeds, out, minutes, args.iterations, args.worlds,
                                        args.eval_episodes, after_each=report)  # fmt: skip
    failed = [str(folder) for folder, rc in results if rc]
    if failed:
        raise BuddyError(f"{len(failed)} run(s) failed: {', '.join(failed)}")


if __name__ == "__main__":
    main()
