"""The showcase: every scene trained and evaluated on the pairs of bodies the paper shows it on.

``python -m train.showcase`` runs the matrix of ``buddy_warp.showcase`` (circling, handshake,
sparring, dancing, rock-paper-scissors on Stretch, go2ar, mixed and human pairs), one
``train.transfer`` process per entry into ``runs/showcase/<scene>-<A>-<B>/`` with ``--minutes`` of
training each. Run it again to go on: a finished entry is skipped, an interrupted one resumes
(its training clock goes on), one killed during its evaluation is evaluated. After each entry it
rewrites ``docs/showcase.md`` and ``docs/showcase.json`` from the runs' evaluations, with the
showcase's targets checked. ``--only handshake:go2ar,stretch`` (repeatable) runs a part, ``--list``
shows each entry's state, ``--report-only`` rewrites the report from the runs already there.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from buddy_warp import showcase
from buddy_warp.console import configure_output
from buddy_warp.errors import BuddyError, report_errors
from buddy_warp.pipeline import check_budget


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m train.showcase", description=__doc__.splitlines()[0])
    p.add_argument("--minutes", type=float, default=showcase.DEFAULT_MINUTES,
                   help="training minutes per entry (a resumed entry finishes the budget it was started with)")
    p.add_argument("--only", action="append", default=None, metavar="SCENE:A,B",
                   help="run only this entry (repeatable); --list shows them")
    p.add_argument("--worlds", type=int, default=None, help="parallel worlds per run (default: train.transfer's)")
    p.add_argument("--out", default=str(showcase.DEFAULT_OUT), help="folder of the entries' run folders")
    p.add_argument("--docs", default=str(showcase.DEFAULT_DOCS), help="where showcase.md and showcase.json go")
    mode = p.add_mutually_exclusive_group()
    mode.add_argument("--list", action="store_true", help="print the matrix and each entry's state, run nothing")
    mode.add_argument("--report-only", action="store_true", help="rewrite the report from the runs there, run nothing")
    p.add_argument("--iterations", type=int, default=None,
                   help="PPO iterations per new entry instead of --minutes (for quick checks)")
    p.add_argument("--eval-episodes", type=int, default=None, help=argparse.SUPPRESS)
    p.add_argument("--verbose", action="store_true", help="show Warp's start-up and module-load messages")
    return p


@report_errors
def main(argv: list[str] | None = None) -> None:
    args = build_parser().parse_args(argv)
    configure_output(args.verbose)
    entries = showcase.parse_only(args.only)
    check_budget(1 if args.worlds is None else args.worlds, args.minutes, args.iterations)
    if args.eval_episodes is not None and args.eval_episodes < 1:
        raise BuddyError(f"--eval-episodes {args.eval_episodes}: need at least one episode")
    out, docs = Path(args.out), Path(args.docs)
    if args.list:
        print(showcase.list_entries(entries, out))
        return
    if args.report_only:
        print(showcase.write_report(showcase.ENTRIES, out, docs))
        return
    outcomes = showcase.run_showcase(
        entries, out, docs, args.minutes, args.iterations, args.worlds, args.eval_episodes
    )
    failed = [o for o in outcomes if o.returncode]
    for o in outcomes:
        print(f"{o.entry.label}: {'failed' if o.returncode else o.action}")
    print(f"report: {docs / showcase.REPORT_MD}")
    if failed:
        print(f"{len(failed)} entr{'y' if len(failed) == 1 else 'ies'} failed: "
              f"{', '.join(o.entry.label for o in failed)}", file=sys.stderr)  # fmt: skip
        raise SystemExit(1)


if __name__ == "__main__":
    main()
