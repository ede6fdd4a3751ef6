"""How full a world batch's contact and constraint buffers are, per physics backend, and one warning
when they overflow (constraints then go missing from the simulation without an error).

mujoco_warp holds fixed buffers (contacts pooled over all worlds, constraint rows per world): it
counts past a full buffer and drops what does not fit. C MuJoCo (physics mujoco_c) sizes both per
step within its arena and reports the worlds whose step ran out of it.
"""

from __future__ import annotations

import sys

from buddy_warp.mujoco_c import MujocoCCore


def buffer_usage(solver, physics_core: MujocoCCore | None) -> dict:
    """Contacts of the last sim step (all worlds) and constraint rows (the fullest world), against
    the solver's capacities: {"contacts", "contact_capacity", "rows", "row_capacity"}; with a C
    MuJoCo core the capacities are None and "full_worlds" counts the worlds whose step ran out of
    its arena. Reads counters back to the host (a GPU synchronises)."""
    if physics_core is not None:
        counts = physics_core.counts()
        return {
            "contacts": counts["contacts"],
            "contact_capacity": None,
            "rows": counts["rows"],
            "row_capacity": None,
            "full_worlds": counts["full_worlds"],
        }
    d = solver.mjw_data
    return {
        "contacts": int(d.nacon.numpy()[0]),
        "contact_capacity": int(d.naconmax),
        "rows": int(d.nefc.numpy().max()),
        "row_capacity": int(d.njmax),
    }


class BufferMonitor:
    """The peak usage of one batch's buffers over the checks so far (``peak``: "contacts" of all
    worlds, "rows" of one world), and one warning on stderr, naming ``label``, at the first check
    that finds a buffer overflowed or an arena full."""

    def __init__(self, solver, physics_core: MujocoCCore | None, label: str) -> None:
        self.solver = solver
        self.physics_core = physics_core
        self.label = label
        self.peak = {"contacts": 0, "rows": 0}
        self.warned = False

    def usage(self) -> dict:
        """``buffer_usage`` of the batch now."""
        return buffer_usage(self.solver, self.physics_core)

    def check(self) -> None:
        """Read the usage of the last sim step into ``peak``; warn once if something was dropped."""
        usage = self.usage()
        self.peak["contacts"] = max(self.peak["contacts"], usage["contacts"])
        self.peak["rows"] = max(self.peak["rows"], usage["rows"])
        if self.warned:
            return
        if usage["contact_capacity"] is None:
            if usage["full_worlds"]:
                self.warned = True
                print(
                    f"warning: {self.label}: {usage['full_worlds']} world(s) ran out of C MuJoCo's arena for "
                    "contacts or constraint rows (MuJoCo dropped them); raise the model's memory",
                    file=sys.stderr,
                )
            return
        if usage["contacts"] > usage["contact_capacity"] or usage["rows"] > usage["row_capacity"]:
            self.warned = True
            print(
                f"warning: {self.label}: the solver's buffers overflowed, constraints were dropped "
                f"(contacts {usage['contacts']} of {usage['contact_capacity']} for all worlds, rows {usage['rows']} "
                f"of {usage['row_capacity']} in one world); raise the embodiments' contact_capacity / "
                "constraint_capacity or pass solver_options",
                file=sys.stderr,
            )
