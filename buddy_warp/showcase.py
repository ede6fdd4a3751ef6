"""The paper's showcase, reproduced and measured: every scene with the pairs of bodies it is shown
on, one ``train.transfer`` run an entry, and the report that judges them.

``MATRIX`` (scene -> pairs) is the paper's showcase: its scenes with the bodies it shows them on.
``run_showcase`` trains and evaluates its entries one after another, each as its own
``python -m train.transfer`` process (so Warp's state and memory start fresh for every pair) in
``<out>/<scene>-<A>-<B>/``, entry by entry resumable:

- done (an ``evaluation.json`` of the checkpoint's iteration, the run's budget reached): skipped;
- partial (a checkpoint short of its budget): continued with ``--resume``, which finishes the budget
  the run was started with; the runner keeps the training time in the checkpoint, so the clock
  goes on from where the run stopped (only an iteration cut short is lost);
- trained but not evaluated (killed during the evaluation): ``python -m train.evaluate``;
- not started: a new run with the showcase's budget.

After each entry ``write_report`` rewrites ``docs/showcase.md`` and ``docs/showcase.json`` from the
runs' own ``evaluation.json`` files: r_ic of the policy and of the two baselines, the semantic
figures of the whole-clip playback beside the demonstration's, falls, training time, a link to the
video or export, and the showcase's targets checked from those numbers. Then the embodiment
adaptation: the handshake's meeting height per robot pair (``semantics.contact_height``) and, for
sparring, which demonstrator arm the go2ar gripper's graph edges refer to over time
(``gripper_arm_labels``, plotted to ``docs/showcase_sparring_arm.png``).
"""

from __future__ import annotations

import json
import math
import os
import re
import signal
import subprocess
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from buddy_warp.atomic import atomic_path, write_text_atomic
from buddy_warp.eig import load_eig
from buddy_warp.embodiments.correspondence import correspond
from buddy_warp.errors import BuddyError
from buddy_warp.pipeline import EVALUATION_NAME, RunFolder
from buddy_warp.semantics import SemanticConfig
from buddy_warp.skeleton import JOINT_NAMES

#: scene -> the pairs it is shown on (the paper's showcase), in the order they are run
MATRIX: dict[str, tuple[tuple[str, str], ...]] = {
    "circling": (("stretch", "stretch"), ("go2ar", "go2ar"), ("go2ar", "stretch")),
    "handshake": (("stretch", "stretch"), ("go2ar", "go2ar"), ("go2ar", "stretch"), ("humanoid", "child")),
    "sparring": (("go2ar", "go2ar"),),
    "dancing": (("go2ar", "go2ar"),),
    "rock_paper_scissors": (("go2ar", "stretch"),),
}
DEFAULT_MINUTES = 20.0
DEFAULT_OUT = Path("runs/showcase")
DEFAULT_DOCS = Path("docs")
REPORT_MD = "showcase.md"
REPORT_JSON = "showcase.json"
SPARRING_PNG = "showcase_sparring_arm.png"
#: the entries' filmstrips (five frames of each video), under ``docs``
STILLS = "showcase"
#: under the showcase's folder: entries trained on a GPU (``train.transfer --device cuda --out
#: <out>/gpu/<scene>-<A>-<B>``), reported as extra rows beside the CPU's, with the card named
GPU_DIR = "gpu"
ROBOTS = frozenset({"go2ar", "stretch"})
#: the handshake pairs whose meeting heights the paper orders, lowest first
HANDSHAKE_ORDER: tuple[tuple[str, str], ...] = (("go2ar", "go2ar"), ("go2ar", "stretch"), ("stretch", "stretch"))
#: what ``gripper_arm_labels`` returns per frame, by index
ARM_LABELS: tuple[str, ...] = ("neither", "left wrist", "right wrist", "both wrists")
#: at most this fraction of the evaluation episodes may end in a fall (1 in 16)
MAX_FALL_FRACTION = 1.0 / 16.0

NOT_STARTED, PARTIAL, TRAINED, DONE = "not started", "partial", "trained, not evaluated", "done"


@dataclass(frozen=True)
class Entry:
    """One cell of the matrix: a scene and the pair (member 0, member 1) that performs it."""

    scene: str
    agents: tuple[str, str]

    @property
    def name(self) -> str:
        """The run folder's name: ``<scene>-<A>-<B>``."""
        return f"{self.scene}-{self.agents[0]}-{self.agents[1]}"

    @property
    def label(self) -> str:
        """How ``--only`` names it: ``SCENE:A,B``."""
        return f"{self.scene}:{self.agents[0]},{self.agents[1]}"


ENTRIES: tuple[Entry, ...] = tuple(Entry(scene, pair) for scene, pairs in MATRIX.items() for pair in pairs)


def parse_only(values: Sequence[str] | None) -> tuple[Entry, ...]:
    """The entries ``--only SCENE:A,B`` (repeatable) asks for, in the matrix's order; all of them
    for none. A value that is not an entry of the matrix is a BuddyError naming it."""
    if not values:
        return ENTRIES
    by_label = {e.label: e for e in ENTRIES}
    chosen = set()
    for value in values:
        label = re.sub(r"\s+", "", value)
        if label not in by_label:
            form = "" if re.fullmatch(r"[^:,]+:[^:,]+,[^:,]+", label) else " (expected SCENE:A,B)"
            swapped = re.sub(r"^([^:]*):([^,]*),(.*)$", r"\1:\3,\2", label)
            if swapped in by_label:
                form = f" (the matrix has {swapped})"
            raise BuddyError(f"--only {value!r}: not an entry of the showcase{form}; entries: {', '.join(by_label)}")
        chosen.add(by_label[label])
    return tuple(e for e in ENTRIES if e in chosen)


# ---- the state of an entry's run folder ------------------------------------------------------
@dataclass(frozen=True)
class EntryStatus:
    """What an entry's run folder holds. ``state``: NOT_STARTED, PARTIAL, TRAINED or DONE;
    ``iteration``/``training_s``: the checkpoint's (None without one); ``budget``: run.json's
    ``{"iterations", "minutes"}``; ``worlds``: the worlds per process it was trained with;
    ``card``: what trained it, the GPU's name run.json records, ``cuda`` for a GPU run that predates
    the record, else ``cpu``."""

    state: str
    iteration: int | None = None
    training_s: float | None = None
    budget: dict[str, Any] | None = None
    worlds: int | None = None
    card: str = "cpu"

    def describe(self) -> str:
        if self.iteration is None:
            return self.state
        budget = self.budget or {}
        goal = (f" of {budget['iterations']}" if budget.get("iterations") is not None else "") + (
            f", {self.training_s / 60:.1f} of {budget['minutes']:g} min" if budget.get("minutes") is not None
            else f", {self.training_s / 60:.1f} min"
        )  # fmt: skip
        return f"{self.state} (iteration {self.iteration}{goal})"


def budget_reached(budget: dict[str, Any], iteration: int, training_s: float) -> bool:
    """Whether a run with ``budget`` (``{"iterations", "minutes"}``, either None) has finished
    training: the runner's own stopping rule (``OnPolicyRunner.finished``)."""
    iterations, minutes = budget.get("iterations"), budget.get("minutes")
    return (iterations is not None and iteration >= iterations) or (minutes is not None and training_s >= 60.0 * minutes)


def read_evaluation(folder: Path) -> dict[str, Any] | None:
    """The run's ``evaluation.json``, or None where there is none; a broken one is a BuddyError."""
    path = folder / EVALUATION_NAME
    if not path.is_file():
        return None
    try:
        report = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise BuddyError(f"{path}: not readable JSON ({exc})") from None
    if not isinstance(report, dict) or "interaction_reward" not in report:
        raise BuddyError(f"{path}: not an evaluation (no 'interaction_reward')")
    return report


def entry_status(folder: Path) -> EntryStatus:
    """The state of the run in ``folder`` (``EntryStatus``): a checkpoint short of the budget
    recorded in run.json is partial; one that reached it is done when ``evaluation.json`` is of
    the checkpoint's iteration, else trained but not evaluated."""
    run = RunFolder(folder)
    if not run.checkpoint_path.is_file() or not run.info_path.is_file():
        return EntryStatus(NOT_STARTED)
    info = run.info()
    state = run.load_checkpoint()
    iteration, training_s = int(state["iteration"]), float(state["elapsed_s"])
    budget = dict(info.get("budget") or {})
    worlds = info.get("worlds_per_process")
    card = str(info.get("card") or info.get("device") or "cpu")
    if not budget_reached(budget, iteration, training_s):
        return EntryStatus(PARTIAL, iteration, training_s, budget, worlds, card)
    report = read_evaluation(folder)
    done = report is not None and report.get("iteration") == iteration
    return EntryStatus(DONE if done else TRAINED, iteration, training_s, budget, worlds, card)


# ---- running the entries ---------------------------------------------------------------------
def transfer_command(
    entry: Entry,
    folder: Path,
    status: EntryStatus,
    minutes: float,
    iterations: int | None = None,
    worlds: int | None = None,
    eval_episodes: int | None = None,
) -> list[str]:
    """The ``train.transfer`` command of an entry that is not started (a new run of ``iterations``,
    else ``minutes``) or partial (``--resume`` with the worlds it was trained with and no new
    budget, so it finishes its own)."""
    cmd = [sys.executable, "-m", "train.transfer", "--scene", entry.scene, "--agents", ",".join(entry.agents),
           "--out", str(folder)]  # fmt: skip
    resume = status.state == PARTIAL
    return cmd + budget_arguments(resume, minutes, iterations, status.worlds or worlds if resume else worlds, eval_episodes)


def budget_arguments(
    resume: bool, minutes: float | None, iterations: int | None, worlds: int | None, eval_episodes: int | None
) -> list[str]:
    """The ``train.transfer`` arguments of a run's budget: ``--resume`` (the run finishes its own),
    else ``--iterations`` or ``--minutes``; then the worlds and evaluation episodes where given."""
    args = ["--resume"] if resume else ["--iterations", str(iterations)] if iterations is not None else ["--minutes", f"{minutes:g}"]
    if worlds is not None:
        args += ["--worlds", str(worlds)]
    if eval_episodes is not None:
        args += ["--eval-episodes", str(eval_episodes)]
    return args


def evaluate_command(folder: Path, eval_episodes: int | None = None) -> list[str]:
    """The ``train.evaluate`` command of a run that finished training but holds no evaluation."""
    cmd = [sys.executable, "-m", "train.evaluate", "--run", str(folder)]
    return cmd + (["--episodes", str(eval_episodes)] if eval_episodes is not None else [])


def stream_command(cmd: Sequence[str], prefix: str, out: TextIO) -> int:
    """Run ``cmd`` with its stdout and stderr merged and copied to ``out``, each line (and each
    carriage-return redraw of a progress bar) led by ``prefix``; returns its exit status."""
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    process = subprocess.Popen(list(cmd), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, env=env)
    at_line_start = True
    assert process.stdout is not None
    try:
        for chunk in iter(lambda: process.stdout.read1(4096), b""):
            for piece in re.split(r"([\r\n])", chunk.decode(errors="replace")):
                if piece in ("\r", "\n"):
                    at_line_start = True
                elif piece:
                    if at_line_start:
                        out.write(prefix)
                    at_line_start = False
                out.write(piece)
            out.flush()
    finally:
        rc = process.wait()
        if not at_line_start:  # a progress bar left mid-line: what is written next starts a line
            out.write("\n")
    return rc


@dataclass(frozen=True)
class EntryOutcome:
    """What ``run_showcase`` did with one entry: ``action`` (skipped, trained, resumed, evaluated)
    and the exit status of the last command (0 where nothing ran)."""

    entry: Entry
    action: str
    returncode: int = 0


def run_showcase(
    entries: Sequence[Entry] = ENTRIES,
    out: Path = DEFAULT_OUT,
    docs: Path = DEFAULT_DOCS,
    minutes: float = DEFAULT_MINUTES,
    iterations: int | None = None,
    worlds: int | None = None,
    eval_episodes: int | None = None,
    log: TextIO | None = None,
    run: Callable[[Sequence[str], str, TextIO], int] = stream_command,
) -> list[EntryOutcome]:
    """Train and evaluate ``entries`` in ``out`` (module docstring), rewriting the report in
    ``docs`` after each; ``run(cmd, prefix, log)`` runs one command. A failed entry is reported
    and the next one goes on; an interrupted command (Ctrl-C) stops the matrix."""
    log = sys.stderr if log is None else log
    outcomes = []
    for n, entry in enumerate(entries, 1):
        folder = out / entry.name
        status = entry_status(folder)
        head = f"[{n}/{len(entries)} {entry.label}]"
        print(f"{head} {status.describe()} in {folder}", file=log, flush=True)
        action, rc = "skipped", 0
        try:
            if status.state in (NOT_STARTED, PARTIAL):
                action = "resumed" if status.state == PARTIAL else "trained"
                cmd = transfer_command(entry, folder, status, minutes, iterations, worlds, eval_episodes)
                rc = run(cmd, f"{head} ", log)
                status = entry_status(folder) if rc == 0 else status
            if rc == 0 and status.state == TRAINED:
                action = "evaluated"
                rc = run(evaluate_command(folder, eval_episodes), f"{head} ", log)
        finally:
            # even an interrupted entry leaves the report of what exists
            written = write_report(ENTRIES, out, docs)
        outcomes.append(EntryOutcome(entry, action, rc))
        if rc in (130, -signal.SIGINT):
            raise KeyboardInterrupt
        verdict = f"failed (exit status {rc})" if rc else action
        print(f"{head} {verdict}; report: {written}", file=log, flush=True)
    return outcomes


# ---- embodiment adaptation -------------------------------------------------------------------
def gripper_arm_labels(edge_index: np.ndarray, member: int, embodiment: str = "go2ar") -> np.ndarray:
    """Which demonstrator arm the graph's edges at ``embodiment``'s gripper refer to, per frame.

    edge_index: [T, k, 2] (joint of member 0, joint of member 1); member: 0 or 1, the member that
    is ``embodiment``. The gripper stands for every SMPL joint its correspondence maps to the
    gripper vertex (for the go2ar both wrists); a frame's label is which of them, left or right,
    appear at ``member``'s end of that frame's edges. Returns [T] int indices into ``ARM_LABELS``
    (0 neither, 1 left, 2 right, 3 both)."""
    if member not in (0, 1):
        raise BuddyError(f"gripper_arm_labels: member must be 0 or 1, got {member}")
    c = correspond(embodiment)
    gripper = c.end_effectors["l_wrist"]
    joints = [j for j, v in enumerate(c.vertex) if v == gripper]
    left = np.array([j for j in joints if JOINT_NAMES[j].startswith("l_")])
    right = np.array([j for j in joints if JOINT_NAMES[j].startswith("r_")])
    ends = np.asarray(edge_index)[..., member]  # [T, k]
    has_left = np.isin(ends, left).any(axis=1)
    has_right = np.isin(ends, right).any(axis=1)
    return has_left.astype(np.int64) + 2 * has_right.astype(np.int64)


def plot_gripper_arms(labels: Sequence[np.ndarray], names: Sequence[str], fps: float, png: Path) -> Path:
    """One panel per member: ``labels`` [T] (``gripper_arm_labels``) over time (s) at ``fps``;
    written atomically to ``png``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(labels), 1, figsize=(10, 1.2 + 1.4 * len(labels)), sharex=True, squeeze=False)
    for ax, label, name in zip(axes[:, 0], labels, names):
        t = np.arange(len(label)) / fps
        ax.step(t, label, where="post", lw=1.5)
        ax.set_yticks(range(len(ARM_LABELS)), ARM_LABELS)
        ax.set_ylim(-0.5, len(ARM_LABELS) - 0.5)
        ax.set_title(f"{name}: the demonstrator arm its gripper's edges refer to", fontsize=10)
        ax.grid(alpha=0.3)
    axes[-1, 0].set_xlabel("time (s)")
    fig.tight_layout()
    with atomic_path(png) as tmp:
        fig.savefig(tmp, dpi=100)
    plt.close(fig)
    return png


def sparring_arms(folder: Path, png: Path) -> dict[str, Any] | None:
    """The sparring entry's gripper-arm labels from its ``eig.npz``, plotted to ``png``: per go2ar
    member, the fraction of frames of each label; None where the run has no graph yet."""
    run = RunFolder(folder)
    if not run.eig_path.is_file() or not run.info_path.is_file():
        return None
    agents = run.agents()
    eig = load_eig(run.eig_path)
    members = [m for m in (0, 1) if agents[m] == "go2ar"]
    labels = [gripper_arm_labels(eig.edge_index, m, agents[m]) for m in members]
    names = [f"member {m} ({agents[m]})" for m in members]
    plot_gripper_arms(labels, names, eig.fps, png)
    return {
        name: {arm: float(np.mean(label == i)) for i, arm in enumerate(ARM_LABELS)} for name, label in zip(names, labels)
    }


def handshake_order(heights: dict[tuple[str, str], float | None]) -> bool | None:
    """Whether the meeting heights of ``HANDSHAKE_ORDER``'s pairs rise in that order; None where
    one is unmeasured."""
    values = [heights.get(pair) for pair in HANDSHAKE_ORDER]
    if any(v is None for v in values):
        return None
    return all(a < b for a, b in zip(values, values[1:]))


# ---- targets ---------------------------------------------------------------------------------
def _ratio(a: float, b: float) -> float:
    return a / b if b > 0 else math.inf


def entry_targets(entry: Entry, report: dict[str, Any]) -> dict[str, bool]:
    """The showcase's targets that apply to ``entry``, each checked from its ``evaluation.json``
    figures: target -> met. Robot pairs: r_ic >= 2x the zero action's and >= 1.3x IK's, at most 1
    fall in 16 episodes, and where the demonstration has contact a whole-clip contact recall above
    IK's and above the zero action's (a pair whose idle bodies already press together has not
    learned to touch); the default Stretch circling also: contact recall >= 0.5 and the swept angle within 30%
    of the demonstration's; humanoid+child: no fall, r_ic >= 1.5x the zero action's, contact > 0."""
    r_ic = report["interaction_reward"]
    falls = report["fall_fraction"]["policy"]
    clip = report.get("semantic", {}).get("whole_clip", {})
    policy, ik, demo = clip.get("policy", {}), clip.get("ik_retarget", {}), clip.get("demonstration", {})
    zero = clip.get("zero_action", {})
    recall = policy.get("contact_recall") or 0.0
    over_zero, over_ik = _ratio(r_ic["policy"], r_ic["zero_action"]), _ratio(r_ic["policy"], r_ic["ik_retarget"])
    targets: dict[str, bool] = {}
    if set(entry.agents) <= ROBOTS:
        targets["r_ic >= 2x zero"] = over_zero >= 2.0
        targets["r_ic >= 1.3x IK"] = over_ik >= 1.3
        targets["<= 1 fall in 16"] = falls <= MAX_FALL_FRACTION + 1e-9
        if demo.get("contact_recall") is not None:
            targets["contact > IK"] = recall > (ik.get("contact_recall") or 0.0)
            targets["contact > zero"] = recall > (zero.get("contact_recall") or 0.0)
        if entry == Entry("circling", ("stretch", "stretch")):
            targets["contact >= 0.5"] = recall >= 0.5
            swept, swept_demo = policy.get("swept_angle"), policy.get("swept_angle_demo")
            targets["swept within 30%"] = (
                swept is not None and swept_demo is not None and abs(swept - swept_demo) <= 0.3 * abs(swept_demo)
            )
    else:
        targets["no falls"] = falls == 0.0
        targets["r_ic >= 1.5x zero"] = over_zero >= 1.5
        targets["contact > 0"] = recall > 0.0
    return targets


# ---- the report ------------------------------------------------------------------------------
def _link(folder: Path, docs: Path) -> str | None:
    """The entry's video, else its rerun recording, else its USD export, relative to ``docs``."""
    for name in ("video.mp4", "export.rrd", "export.usda"):
        if (folder / name).is_file():
            return os.path.relpath(folder / name, docs)
    return None


def _still(entry: Entry, folder: Path, docs: Path, suffix: str = "") -> tuple[str | None, str | None]:
    """The entry's filmstrip under ``docs/showcase/`` (made from its video when missing or older
    than it), relative to ``docs``, or None and why not. The video itself stays in the run folder,
    too large for the repository; the still is what the report shows."""
    from buddy_warp.export.video import filmstrip

    video = folder / "video.mp4"
    if not video.is_file():
        return None, "no video"
    still = docs / STILLS / f"{entry.name}{suffix}.png"
    if not still.is_file() or still.stat().st_mtime < video.stat().st_mtime:
        try:
            filmstrip(video, still)
        except BuddyError as exc:
            return None, str(exc)
    return os.path.relpath(still, docs), None


def _figures(measures: dict[str, Any]) -> dict[str, Any]:
    keys = ("contact_recall", "contact_fraction", "contact_height", "contact_gap", "contact_distance", "distance_error_mean",
            "swept_angle", "lag_s", "fell")
    return {k: measures.get(k) for k in keys}


def entry_summary(entry: Entry, folder: Path, docs: Path, still_suffix: str = "") -> dict[str, Any]:
    """The showcase's record of one entry (``showcase.json``): its state and, once evaluated at its
    checkpoint (done, or partial with an evaluation of that iteration, e.g. a GPU run stopped short of
    its budget by the device's time), its figures from ``evaluation.json`` and the targets checked
    from them."""
    status = entry_status(folder)
    row: dict[str, Any] = {"entry": entry.label, "scene": entry.scene, "agents": list(entry.agents),
                           "run": str(folder), "state": status.state, "progress": status.describe()}  # fmt: skip
    report = read_evaluation(folder) if status.state in (DONE, PARTIAL) else None
    if report is None or report.get("iteration") != status.iteration:
        return row
    row["card"] = status.card
    r_ic = report["interaction_reward"]
    clip = report.get("semantic", {}).get("whole_clip", {})
    episodes = int(report.get("episodes", 16))
    fall_fraction = float(report["fall_fraction"]["policy"])
    targets = entry_targets(entry, report)
    still, still_missing = _still(entry, folder, docs, still_suffix)
    row.update(
        still=still,
        still_missing=still_missing,
        training_minutes=float(report["training_s"]) / 60.0,
        iteration=int(report["iteration"]),
        r_ic={k: r_ic[k] for k in ("policy", "ik_retarget", "zero_action")},
        policy_over_zero=_ratio(r_ic["policy"], r_ic["zero_action"]),
        policy_over_ik=_ratio(r_ic["policy"], r_ic["ik_retarget"]),
        whole_clip={name: _figures(m) for name, m in clip.items()},
        swept_angle_demo=clip.get("policy", {}).get("swept_angle_demo"),
        falls={"fraction": fall_fraction, "episodes": episodes, "count": int(round(fall_fraction * episodes))},
        link=_link(folder, docs),
        targets=targets,
        targets_met=[k for k, v in targets.items() if v],
        targets_missed=[k for k, v in targets.items() if not v],
    )
    return row


def _num(value: Any, fmt: str = ".3f") -> str:
    return "-" if value is None else "inf" if value == math.inf else format(value, fmt)


def _deg(value: float | None) -> str:
    return "-" if value is None else f"{math.degrees(value):.0f}"


TABLE_HEAD = ("entry", "state", "trained on", "train min", "r_ic policy", "r_ic IK", "r_ic zero", "x zero", "x IK",
              "contact policy", "contact IK", "contact zero", "gap m policy / IK (touch <)", "demo contact frames", "dist. err",
              "swept deg (demo)", "lag s", "falls", "hand height m (demo)", "video", "targets met", "targets missed")  # fmt: skip


def _contact(measures: dict[str, Any]) -> str:
    """A controller's contact recall, marked ``(j)`` where its evaluation touched by the joints'
    distance (before the end effectors' surfaces decided)."""
    recall = measures.get("contact_recall")
    by_surfaces = measures.get("contact_distance") == SemanticConfig().touch_gap
    return _num(recall, ".2f") + ("" if recall is None or by_surfaces else " (j)")


def _gap(policy: dict[str, Any], ik: dict[str, Any]) -> str:
    if policy.get("contact_gap") is None and ik.get("contact_gap") is None:
        return "-"
    gaps = f"{_num(policy.get('contact_gap'), '.2f')} / {_num(ik.get('contact_gap'), '.2f')}"
    return f"{gaps} (< {_num(policy.get('contact_distance'), '.2f')})"


def _table_row(row: dict[str, Any]) -> str:
    if "r_ic" not in row:
        state = "not run" if row["state"] == NOT_STARTED else row["progress"]
        return f"| {row['entry']} | {state} |" + " |" * (len(TABLE_HEAD) - 2)
    clip = row["whole_clip"]
    policy, ik, demo = clip.get("policy", {}), clip.get("ik_retarget", {}), clip.get("demonstration", {})
    r = row["r_ic"]
    zero = clip.get("zero_action", {})
    falls = row["falls"]
    link = f"[video]({row['link']})" if row["link"] else "-"
    cells = [
        row["entry"], ("done" if row["state"] == DONE else row["progress"]) + (" (kept)" if row.get("kept") else ""),
        row["card"], f"{row['training_minutes']:.1f}",
        _num(r["policy"]), _num(r["ik_retarget"]), _num(r["zero_action"]),
        _num(row["policy_over_zero"], ".2f"), _num(row["policy_over_ik"], ".2f"),
        _contact(policy), _contact(ik), _contact(zero),
        _gap(policy, ik),
        _num(demo.get("contact_fraction"), ".2f"),
        _num(policy.get("distance_error_mean")),
        f"{_deg(policy.get('swept_angle'))} ({_deg(row['swept_angle_demo'])})",
        _num(policy.get("lag_s"), ".2f"),
        f"{falls['count']}/{falls['episodes']}",
        f"{_num(policy.get('contact_height'), '.2f')} ({_num(demo.get('contact_height'), '.2f')})",
        link,
        ", ".join(row["targets_met"]) or "-",
        ", ".join(row["targets_missed"]) or "-",
    ]  # fmt: skip
    return "| " + " | ".join(cells) + " |"


def report_markdown(summary: dict[str, Any]) -> str:
    """``docs/showcase.md`` from ``showcase_summary``'s record."""
    head = TABLE_HEAD
    lines = [
        "# Showcase: every scene on the bodies the paper shows it on",
        "",
        "Generated by `python -m train.showcase` from the runs' own `evaluation.json` (do not edit by hand;",
        "`python -m train.showcase --report-only` rewrites it). One `train.transfer` run per entry in",
        f"`{summary['out']}/`. r_ic: mean per step over the evaluation episodes; x zero, x IK: the policy's r_ic over",
        "the zero action's and the IK baseline's. The semantic figures are those of the whole clip played",
        "from frame 0: contact recall (of the demonstration's frames with hands or other end effectors",
        "touching, the fraction where the pair touches) of the policy, the IK baseline and the zero action,",
        "beside the fraction of the demonstration's frames with contact. The agents touch where the",
        "surfaces of their end effectors (the collision shape nearest each end-effector point: a gripper,",
        "a hand, a foot) meet, within the distance in brackets (`buddy_warp.touch`); (j): an evaluation",
        "from before that rule, where end-effector points within 10 cm at a person's size, scaled by the",
        "bodies' L, touched. How near they come (m): over those frames, the median distance between the",
        "end effectors that touch there. The root distance error is in body lengths;",
        "the angle swept around each other beside the demonstration's; the timing lag (s, positive: late);",
        "the height where the hands meet (m), beside the demonstrators'. Falls: evaluation episodes that",
        "ended in a fall. The targets are the showcase's (`buddy_warp.showcase.entry_targets`), checked from these numbers. A `-` is a",
        "figure without a value (no contact to measure) or one the run's evaluation predates. (kept): the",
        "row of the last report, its run folder not on the machine that wrote this one.",
        "",
        "| " + " | ".join(head) + " |",
        "|" + " --- |" * len(head),
    ]
    lines += [_table_row(row) for row in summary["entries"]]
    if summary["gpu"]:
        lines += ["", "## Trained on a GPU", "",
                  f"Entries trained on a GPU (`{summary['out']}/{GPU_DIR}/`; evaluated like the others, on the CPU's",
                  "physics). The targets checked are the showcase's, set for 20 minutes on a 2-core CPU.", "",
                  "| " + " | ".join(head) + " |", "|" + " --- |" * len(head)]  # fmt: skip
        lines += [_table_row(row) for row in summary["gpu"]]
    done = [row for row in summary["entries"] + summary["gpu"] if "r_ic" in row]
    if done:
        lines += ["", "## What the pairs do", "",
                  "Five frames of each entry's video, evenly spaced over the whole clip (first and last",
                  "included): the agents solid, the demonstrators ghosted, the graph's edges drawn.", ""]  # fmt: skip
        for row in done:
            still = f"![{row['entry']}]({row['still']})" if row["still"] else f"no still: {row['still_missing']}"
            where = "" if row["card"] == "cpu" else f" (trained on {row['card']})"
            lines += [f"**{row['entry']}**{where}", "", still, ""]
        lines.pop()
    hs = summary["handshake"]
    lines += ["", "## Handshake height: does the pair adapt it to its bodies?", "",
              "Mean height (m) of the midpoint of the two hands where they meet, over the whole clip; the",
              "zero action's where the idle pair's hands already touch.", "",
              "| pair | policy | IK baseline | zero action | demonstration |", "| --- | --- | --- | --- | --- |"]  # fmt: skip
    for pair in hs["pairs"]:
        lines.append(f"| {pair['agents']} | {_num(pair['policy'], '.2f')} | {_num(pair['ik_retarget'], '.2f')} | "
                     f"{_num(pair.get('zero_action'), '.2f')} | {_num(pair['demonstration'], '.2f')} |")  # fmt: skip
    order = {True: "met", False: "missed", None: "not measured (a pair has not run, or its hands never meet)"}
    lines += ["", f"Ordering go2ar+go2ar < go2ar+stretch < stretch+stretch: **{order[hs['ordered']]}**."]
    sp = summary["sparring"]
    lines += ["", "## Sparring: which demonstrator arm the go2ar's single gripper stands for", ""]
    if sp is None:
        lines.append("not run")
    else:
        lines += [f"![the demonstrator arm of the gripper's edges over time]({SPARRING_PNG})", "",
                  "Fraction of the clip's frames whose graph edges at the gripper refer to each demonstrator arm:", "",
                  "| member | " + " | ".join(ARM_LABELS) + " |", "|" + " --- |" * (len(ARM_LABELS) + 1)]  # fmt: skip
        for name, fractions in sp.items():
            lines.append(f"| {name} | " + " | ".join(f"{fractions[a]:.2f}" for a in ARM_LABELS) + " |")
    return "\n".join(lines) + "\n"


def _json_safe(value: Any) -> Any:
    """``value`` with infinities as None (strict JSON)."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_json_safe(v) for v in value]
    return value


def previous_summary(docs: Path) -> dict[str, Any]:
    """The last report's record (``docs/showcase.json``), ``{}`` where there is none; an unreadable
    one is a BuddyError naming it (it holds the rows of runs that may no longer exist)."""
    path = docs / REPORT_JSON
    if not path.is_file():
        return {}
    try:
        summary = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise BuddyError(f"{path}: not readable JSON ({exc}); remove it to rebuild the report from the runs alone") from None
    if not isinstance(summary, dict) or not isinstance(summary.get("entries", []), list):
        raise BuddyError(f"{path}: not a showcase report; remove it to rebuild the report from the runs alone")
    return summary


def _rows(entries: Sequence[Entry], root: Path, docs: Path, previous: list, suffix: str = "", every: bool = True) -> list[dict]:
    """Each entry's row from its run folder under ``root``; where that folder does not exist (runs
    stay on the machine that trained them), the last report's evaluated row, marked ``kept``. With
    ``every`` False, an entry with neither has no row."""
    kept = {row.get("entry"): row for row in previous if isinstance(row, dict) and "r_ic" in row}
    rows = []
    for e in entries:
        folder = root / e.name
        if not folder.is_dir() and e.label in kept:
            rows.append({**kept[e.label], "kept": True})
        elif every or folder.is_dir():
            rows.append(entry_summary(e, folder, docs, suffix))
    return rows


def showcase_summary(entries: Sequence[Entry], out: Path, docs: Path) -> dict[str, Any]:
    """The whole showcase as read from the run folders under ``out`` (``showcase.json``), with the
    last report's rows of entries whose run folder is not on this machine; writes the sparring plot
    into ``docs`` where the sparring run has a graph."""
    previous = previous_summary(docs)
    rows = _rows(entries, out, docs, previous.get("entries", []))
    gpu = _rows(entries, out / GPU_DIR, docs, previous.get("gpu", []), "-gpu", every=False)
    by_entry = {row["entry"]: row for row in rows}
    pairs, heights = [], {}
    for pair in HANDSHAKE_ORDER:
        row = by_entry.get(Entry("handshake", pair).label, {})
        clip = row.get("whole_clip", {})
        figures = {k: clip.get(k, {}).get("contact_height") for k in ("policy", "ik_retarget", "zero_action", "demonstration")}
        heights[pair] = figures["policy"]
        pairs.append({"agents": "+".join(pair), **figures})
    sparring = Entry("sparring", ("go2ar", "go2ar"))
    arms = None
    if sparring in entries:
        folder = out / sparring.name
        arms = sparring_arms(folder, docs / SPARRING_PNG) if folder.is_dir() else previous.get("sparring")
    return {
        "out": str(out),
        "entries": rows,
        "gpu": gpu,
        "handshake": {"pairs": pairs, "ordered": handshake_order(heights)},
        "sparring": arms,
    }


def write_report(entries: Sequence[Entry] = ENTRIES, out: Path = DEFAULT_OUT, docs: Path = DEFAULT_DOCS) -> Path:
    """Write ``docs/showcase.md`` and ``docs/showcase.json`` (atomically) from the runs under
    ``out``; returns the markdown's path."""
    summary = showcase_summary(entries, out, docs)
    write_text_atomic(docs / REPORT_JSON, json.dumps(_json_safe(summary), indent=2) + "\n")
    md = docs / REPORT_MD
    write_text_atomic(md, report_markdown(summary))
    return md


def list_entries(entries: Sequence[Entry], out: Path) -> str:
    """The matrix as text: one line per entry, its state and its run folder."""
    width = max(len(e.label) for e in entries)
    return "\n".join(f"{e.label:<{width}}  {entry_status(out / e.name).describe():<40}  {out / e.name}" for e in entries)
