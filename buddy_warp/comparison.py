"""Seeded comparisons of transfer variants at an equal budget: does a pretrained low level pay?

A comparison is a set of ``train.transfer`` runs, one per (scene, variant, seed), each its own
process in ``<out>/<scene>-<variant>-seed<seed>/`` and resumable like a showcase entry (a done run
is skipped, a partial one finishes its budget, a trained one is evaluated). A variant is a name and
the extra ``train.transfer`` arguments that make it (``--pretrained none``, say). Every run gets the
same budget (PPO iterations, so that runs sharing the cores with other work still get equal
experience; or minutes), worlds and evaluation episodes, so the variants differ only in those
arguments.

``summarise`` reads the runs' ``evaluation.json`` files and gives, per scene and variant, the mean
and the spread (population standard deviation, and the per-seed values) over the seeds of: r_ic of
the policy, its ratio to the zero action and to the IK baseline, the fall fraction, and the
whole-clip semantic figures (contact recall where the demonstration has contact, the distance
error of the roots, the angle swept around each other in degrees).
"""

from __future__ import annotations

import math
import statistics
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TextIO

from buddy_warp.showcase import (
    DONE,
    NOT_STARTED,
    PARTIAL,
    TRAINED,
    budget_arguments,
    entry_status,
    evaluate_command,
    read_evaluation,
    stream_command,
)  # fmt: skip

#: the figures a comparison reports, each read from a run's evaluation.json
FIGURES: tuple[str, ...] = (
    "r_ic", "over_zero", "over_ik", "falls", "contact_recall", "distance_error", "swept_deg",
)  # fmt: skip


@dataclass(frozen=True)
class Variant:
    """One arm of a comparison: its ``name`` (a folder-name part) and the extra ``train.transfer``
    arguments that make it."""

    name: str
    args: tuple[str, ...]


def run_folder(out: Path, scene: str, variant: Variant, seed: int) -> Path:
    return out / f"{scene}-{variant.name}-seed{seed}"


def transfer_command(
    scene: str, agents: tuple[str, str], variant: Variant, seed: int, folder: Path, minutes: float | None,
    iterations: int | None, worlds: int | None, eval_episodes: int | None, resume: bool,
) -> list[str]:  # fmt: skip
    """The ``train.transfer`` command of one run: a new one with the comparison's budget
    (``iterations``, else ``minutes``), or ``--resume`` (which finishes the budget the run was
    started with)."""
    cmd = [sys.executable, "-m", "train.transfer", "--scene", scene, "--agents", ",".join(agents), "--out", str(folder),
           "--seed", str(seed), *variant.args]  # fmt: skip
    return cmd + budget_arguments(resume, minutes, iterations, worlds, eval_episodes)


def run_comparison(
    scenes: Sequence[str],
    agents: tuple[str, str],
    variants: Sequence[Variant],
    seeds: Sequence[int],
    out: Path,
    minutes: float | None,
    iterations: int | None = None,
    worlds: int | None = None,
    eval_episodes: int | None = None,
    log: TextIO | None = None,
    run: Callable[[Sequence[str], str, TextIO], int] = stream_command,
    after_each: Callable[[], None] | None = None,
) -> list[tuple[Path, int]]:
    """Train and evaluate every (scene, variant, seed) run that is not done, seeds innermost so
    that a cut-short comparison has every variant at its first seeds; ``after_each()`` runs after
    each run (to rewrite a report). Returns (folder, exit status) per run; a failed run is reported
    and the next one goes on."""
    log = sys.stderr if log is None else log
    jobs = [(s, v, seed) for s in scenes for seed in seeds for v in variants]
    results = []
    for n, (scene, variant, seed) in enumerate(jobs, 1):
        folder = run_folder(out, scene, variant, seed)
        status = entry_status(folder)
        head = f"[{n}/{len(jobs)} {scene} {variant.name} seed {seed}] "
        rc = 0
        if status.state in (NOT_STARTED, PARTIAL):
            cmd = transfer_command(
                scene, agents, variant, seed, folder, minutes, iterations, worlds, eval_episodes, status.state == PARTIAL
            )
            rc = run(cmd, head, log)
            status = entry_status(folder) if rc == 0 else status
        if rc == 0 and status.state == TRAINED:
            rc = run(evaluate_command(folder, eval_episodes), head, log)
        print(f"{head}{'failed (exit status %d)' % rc if rc else 'done'}", file=log, flush=True)
        results.append((folder, rc))
        if after_each is not None:
            after_each()
    return results


def _ratio(a: float, b: float) -> float | None:
    return a / b if b > 0 else None


def run_figures(report: dict[str, Any]) -> dict[str, float | None]:
    """The comparison's figures of one run's evaluation report."""
    r_ic = report["interaction_reward"]
    clip = report.get("semantic", {}).get("whole_clip", {}).get("policy", {})
    return {
        "r_ic": r_ic["policy"],
        "over_zero": _ratio(r_ic["policy"], r_ic["zero_action"]),
        "over_ik": _ratio(r_ic["policy"], r_ic["ik_retarget"]),
        "falls": report["fall_fraction"]["policy"],
        "contact_recall": clip.get("contact_recall"),
        "distance_error": clip.get("distance_error_mean"),
        "swept_deg": None if clip.get("swept_angle") is None else math.degrees(clip["swept_angle"]),
    }


def summarise(scenes: Sequence[str], variants: Sequence[Variant], seeds: Sequence[int], out: Path) -> list[dict[str, Any]]:
    """Per (scene, variant): the seeds done and, per figure, its mean, spread and per-seed values
    (None where no done run has it)."""
    rows = []
    for scene in scenes:
        for variant in variants:
            per_seed: dict[int, dict[str, float | None]] = {}
            for seed in seeds:
                folder = run_folder(out, scene, variant, seed)
                if entry_status(folder).state == DONE:
                    report = read_evaluation(folder)
                    assert report is not None
                    per_seed[seed] = run_figures(report)
            figures = {}
            for name in FIGURES:
                values = [f[name] for f in per_seed.values() if f[name] is not None]
                figures[name] = {
                    "mean": statistics.fmean(values) if values else None,
                    "std": statistics.pstdev(values) if values else None,
                    "values": [f[name] for f in per_seed.values()],
                }
            rows.append({"scene": scene, "variant": variant.name, "args": list(variant.args), "seeds": sorted(per_seed),
                         "figures": figures})  # fmt: skip
    return rows


def _cell(figure: dict[str, Any], fmt: str) -> str:
    if figure["mean"] is None:
        return "-"
    values = ", ".join("-" if v is None else format(v, fmt) for v in figure["values"])
    return f"{format(figure['mean'], fmt)} ± {format(figure['std'], fmt)} ({values})"


def summary_markdown(rows: Sequence[dict[str, Any]]) -> str:
    """The summary as a markdown table: mean ± spread (per seed) of each figure."""
    formats = {"r_ic": ".3f", "over_zero": ".2f", "over_ik": ".2f", "falls": ".2f", "contact_recall": ".2f",
               "distance_error": ".3f", "swept_deg": ".0f"}  # fmt: skip
    lines = [
        "| scene | variant | seeds | " + " | ".join(FIGURES) + " |",
        "| --- | --- | --- | " + " | ".join("---" for _ in FIGURES) + " |",
    ]
    for row in rows:
        cells = [_cell(row["figures"][name], formats[name]) for name in FIGURES]
        lines.append(f"| {row['scene']} | {row['variant']} | {len(row['seeds'])} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"
