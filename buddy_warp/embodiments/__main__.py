"""``python -m buddy_warp.embodiments``: one line per embodiment, ``--json`` for the full summary,
``--correspondence NAME`` for the SMPL -> NAME vertex table."""

from __future__ import annotations

import argparse
import json

import warp

from buddy_warp import embodiments
from buddy_warp.embodiments import EMBODIMENT_NAMES, correspond, describe, get_embodiment
from buddy_warp.errors import report_errors


@report_errors
def main() -> None:
    warp.config.log_level = warp.LOG_WARNING
    parser = argparse.ArgumentParser(
        prog="python -m buddy_warp.embodiments", description=embodiments.__doc__.splitlines()[0]
    )
    parser.add_argument("--json", action="store_true", help="print every embodiment as a JSON list")
    parser.add_argument("--correspondence", metavar="NAME", help="print the SMPL -> NAME vertex table")
    parser.add_argument(
        "names", nargs="*", help=f"embodiments to describe (default: all of {', '.join(EMBODIMENT_NAMES)})"
    )
    args = parser.parse_args()
    if args.correspondence:
        table = correspond(get_embodiment(args.correspondence))
        print(f"SMPL -> {table.embodiment}; end effectors: {table.end_effectors}")
        print(table.table())
        return
    names = args.names or list(EMBODIMENT_NAMES)
    found = [get_embodiment(n) for n in names]
    if args.json:
        print(json.dumps([describe(e) for e in found], indent=1))
        return
    for e in found:
        print(
            f"{e.name:<9} action_dim {e.action_dim:>3}  height {e.height:.3f} m  mass {e.mass:.2f} kg  "
            f"L {e.morphology_length:.3f} m  end effectors {', '.join(e.end_effector_names)}"
        )


if __name__ == "__main__":
    main()
