"""Interaction transfer: PPO training of a pair of embodiments on a scene's embedded graph.

Placeholder until the transfer issue lands: it parses its options and says training is not built.
"""

from __future__ import annotations

import argparse

from buddy_warp.errors import BuddyError, report_errors


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m train.transfer", description=__doc__.splitlines()[0])
    p.add_argument("--scene", default="circling", help="scene name (python -m scenes list)")
    return p


@report_errors
def main(argv: list[str] | None = None) -> None:
    build_parser().parse_args(argv)
    raise BuddyError("training is not built yet")


if __name__ == "__main__":
    main()
