"""The showcase: its matrix and ``--only``, the skip/resume/evaluate decision read from run folders,
the report and its targets built from evaluation files whose numbers are known, and the two
embodiment-adaptation measures against references written out by hand. Run folders here are
fakes (a run.json, a checkpoint holding only the counters, an evaluation.json): nothing trains."""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from PIL import Image

from buddy_warp import showcase
from buddy_warp.errors import BuddyError
from buddy_warp.export.video import write_mp4
from buddy_warp.showcase import (
    DONE,
    ENTRIES,
    NOT_STARTED,
    PARTIAL,
    TRAINED,
    Entry,
    entry_status,
    gripper_arm_labels,
    handshake_order,
    parse_only,
    run_showcase,
    transfer_command,
    write_report,
)

L_WRIST, R_WRIST = 20, 21  # the SMPL joint order of DESIGN.md


# ---- the matrix and --only -------------------------------------------------------------------
def test_the_matrix_is_the_paper_showcase_in_order():
    assert [e.label for e in ENTRIES] == [
        "circling:stretch,stretch", "circling:go2ar,go2ar", "circling:go2ar,stretch",
        "handshake:stretch,stretch", "handshake:go2ar,go2ar", "handshake:go2ar,stretch", "handshake:humanoid,child",
        "sparring:go2ar,go2ar", "dancing:go2ar,go2ar", "rock_paper_scissors:go2ar,stretch",
    ]  # fmt: skip
    assert ENTRIES[6].name == "handshake-humanoid-child"


def test_only_picks_the_named_entries_once_in_the_matrix_order():
    assert parse_only(None) == ENTRIES
    picked = parse_only(["sparring:go2ar,go2ar", "circling:go2ar, stretch", "sparring:go2ar,go2ar"])
    assert picked == (Entry("circling", ("go2ar", "stretch")), Entry("sparring", ("go2ar", "go2ar")))


@pytest.mark.parametrize(
    ("value", "hint"),
    [("handshake", "expected SCENE:A,B"), ("handshake:stretch,go2ar", "the matrix has handshake:go2ar,stretch"),
     ("walking:go2ar,go2ar", "not an entry")],
)  # fmt: skip
def test_a_bad_only_value_is_one_clear_error_naming_it(value, hint):
    with pytest.raises(BuddyError, match=f"--only '{value}'.*{hint}"):
        parse_only(["circling:stretch,stretch", value])


def test_the_cli_turns_a_bad_only_into_one_line_and_exit_2(capsys, tmp_path):
    from train.showcase import main

    with pytest.raises(SystemExit) as exc:
        main(["--only", "dancing:stretch,stretch", "--out", str(tmp_path / "out"), "--docs", str(tmp_path / "docs")])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: --only 'dancing:stretch,stretch'")
    assert not (tmp_path / "out").exists() and not (tmp_path / "docs").exists()


# ---- fake run folders ------------------------------------------------------------------------
def fake_run(
    folder: Path, entry: Entry, iteration: int, elapsed_s: float, minutes: float | None = 20.0,
    iterations: int | None = None, evaluation: dict | None = None, worlds: int = 512,
) -> Path:  # fmt: skip
    """A run folder as train.transfer leaves it, with only what the showcase reads."""
    folder.mkdir(parents=True, exist_ok=True)
    info = {"scene": entry.scene, "agents": list(entry.agents), "worlds_per_process": worlds,
            "budget": {"iterations": iterations, "minutes": minutes}}  # fmt: skip
    (folder / "run.json").write_text(json.dumps(info))
    torch.save({"policy": {}, "iteration": iteration, "elapsed_s": elapsed_s, "total_steps": 0}, folder / "checkpoint.pt")
    if evaluation is not None:
        (folder / "evaluation.json").write_text(json.dumps(evaluation))
    return folder


def evaluation(
    iteration: int, r_ic=(0.3, 0.1, 0.1), fall_fraction=0.0, contact=(0.6, 0.2), demo_contact=(1.0, 0.7),
    swept=(-7.0, -6.0), height=(None, None, None), training_s=1200.0, episodes=16, gap=(None, None), touch=0.1,
    zero_contact=0.0,
) -> dict:  # fmt: skip
    """An evaluation.json with the given figures: r_ic (policy, IK, zero), the policy's fall
    fraction, whole-clip contact recall (policy, IK), the demonstration's (recall, contact
    fraction), swept angle (policy, demonstration), meeting height (policy, IK, demonstration), how near
    the end effectors come where the demonstration touches (policy, IK; m), touching below ``touch``
    (m: 0.01, the surfaces' rule; else an evaluation from before it), the zero action's contact recall."""
    policy, ik, zero = r_ic
    common = {"distance_error_mean": 0.1, "lag_s": 0.2, "fell": False, "contact_fraction": 0.3, "swept_angle_demo": swept[1]}
    return {
        "iteration": iteration,
        "training_s": training_s,
        "episodes": episodes,
        "interaction_reward": {"policy": policy, "ik_retarget": ik, "zero_action": zero},
        "fall_fraction": {"policy": fall_fraction, "ik_retarget": 0.0, "zero_action": 0.0},
        "semantic": {"whole_clip": {
            "policy": {**common, "contact_recall": contact[0], "swept_angle": swept[0], "contact_height": height[0],
                       "contact_gap": gap[0], "contact_distance": touch},
            "ik_retarget": {**common, "contact_recall": contact[1], "swept_angle": 0.0, "contact_height": height[1],
                            "contact_gap": gap[1], "contact_distance": touch},
            "zero_action": {**common, "contact_recall": zero_contact, "swept_angle": 0.0, "contact_height": None,
                            "contact_distance": touch},
            "demonstration": {**common, "contact_recall": demo_contact[0], "contact_fraction": demo_contact[1],
                              "swept_angle": swept[1], "distance_error_mean": 0.0, "contact_height": height[2]},
        }},
    }  # fmt: skip


CIRCLING = Entry("circling", ("stretch", "stretch"))


def test_a_run_folder_is_not_started_partial_trained_or_done(tmp_path):
    assert entry_status(tmp_path / "nothing").state == NOT_STARTED
    (tmp_path / "built").mkdir()
    (tmp_path / "built" / "run.json").write_text(json.dumps({"scene": "circling", "agents": ["stretch", "stretch"]}))
    assert entry_status(tmp_path / "built").state == NOT_STARTED  # killed before its first iteration
    partial = entry_status(fake_run(tmp_path / "partial", CIRCLING, 40, 600.0))
    assert partial.state == PARTIAL and partial.iteration == 40 and partial.training_s == 600.0
    assert entry_status(fake_run(tmp_path / "trained", CIRCLING, 80, 1200.0)).state == TRAINED
    assert entry_status(fake_run(tmp_path / "done", CIRCLING, 80, 1200.0, evaluation=evaluation(80))).state == DONE
    # an evaluation of an earlier checkpoint is not the finished run's
    assert entry_status(fake_run(tmp_path / "stale", CIRCLING, 80, 1200.0, evaluation=evaluation(40))).state == TRAINED
    by_iterations = fake_run(tmp_path / "iterations", CIRCLING, 3, 5.0, minutes=None, iterations=3)
    assert entry_status(by_iterations).state == TRAINED


def test_a_partial_entry_resumes_its_own_budget_with_its_own_worlds(tmp_path):
    folder = fake_run(tmp_path / "run", CIRCLING, 40, 600.0, worlds=64)
    cmd = transfer_command(CIRCLING, folder, entry_status(folder), minutes=30.0, worlds=512)
    assert cmd[:3] == [sys.executable, "-m", "train.transfer"]
    assert "--resume" in cmd and "--minutes" not in cmd and "--iterations" not in cmd
    assert cmd[cmd.index("--worlds") + 1] == "64" and cmd[cmd.index("--out") + 1] == str(folder)
    fresh = transfer_command(CIRCLING, tmp_path / "new", entry_status(tmp_path / "new"), minutes=20.0)
    assert "--resume" not in fresh and fresh[fresh.index("--minutes") + 1] == "20" and "--worlds" not in fresh
    assert fresh[fresh.index("--agents") + 1] == "stretch,stretch"


def test_the_showcase_skips_done_resumes_partial_evaluates_trained_and_starts_the_rest(tmp_path):
    out, docs = tmp_path / "out", tmp_path / "docs"
    done, partial, trained, new = ENTRIES[0], ENTRIES[1], ENTRIES[2], ENTRIES[3]
    fake_run(out / done.name, done, 80, 1200.0, evaluation=evaluation(80))
    fake_run(out / partial.name, partial, 40, 600.0)
    fake_run(out / trained.name, trained, 80, 1200.0)
    calls, reports = [], []

    def run(cmd, prefix, log):
        calls.append((prefix, cmd[2], cmd))
        reports.append((docs / "showcase.md").is_file())
        folder = Path(cmd[cmd.index("--out" if "--out" in cmd else "--run") + 1])
        entry = next(e for e in ENTRIES if e.name == folder.name)
        fake_run(folder, entry, 80, 1200.0, evaluation=evaluation(80))  # the command finished the entry
        return 0

    outcomes = run_showcase([done, partial, trained, new], out, docs, minutes=20.0, log=open(tmp_path / "log", "w"), run=run)
    assert [o.action for o in outcomes] == ["skipped", "resumed", "evaluated", "trained"]
    assert [c[1] for c in calls] == ["train.transfer", "train.evaluate", "train.transfer"]
    assert "--resume" in calls[0][2] and "--resume" not in calls[2][2]
    assert calls[0][0].startswith("[2/4 circling:go2ar,go2ar]")
    assert reports == [True, True, True]  # the report was rewritten after each entry before the next ran
    summary = json.loads((docs / "showcase.json").read_text())
    assert [row["state"] for row in summary["entries"][:5]] == [DONE] * 4 + [NOT_STARTED]


def test_a_failed_entry_lets_the_next_run_and_an_interrupt_stops_with_the_report_written(tmp_path):
    out, docs = tmp_path / "out", tmp_path / "docs"
    log = open(tmp_path / "log", "w")
    outcomes = run_showcase(ENTRIES[:2], out, docs, log=log, run=lambda cmd, prefix, log: 1)
    assert [(o.action, o.returncode) for o in outcomes] == [("trained", 1), ("trained", 1)]
    (docs / "showcase.md").unlink()
    calls = []

    def interrupted(cmd, prefix, log):
        calls.append(cmd)
        return 130

    with pytest.raises(KeyboardInterrupt):
        run_showcase(ENTRIES[:2], out, docs, log=log, run=interrupted)
    assert len(calls) == 1 and (docs / "showcase.md").is_file()


def test_stream_command_prefixes_every_line_and_progress_redraw(tmp_path):
    import io

    buffer = io.StringIO()
    code = "import sys; print('one'); sys.stderr.write('10%\\r20%\\n'); print('two', end='')"
    rc = showcase.stream_command([sys.executable, "-c", code], "[x] ", buffer)
    assert rc == 0 and buffer.getvalue() == "[x] one\n[x] 10%\r[x] 20%\n[x] two\n"  # the last line closed
    assert showcase.stream_command([sys.executable, "-c", "raise SystemExit(3)"], "", io.StringIO()) == 3


# ---- the report ------------------------------------------------------------------------------
def test_the_report_holds_each_runs_numbers_and_the_targets_checked_from_them(tmp_path):
    out, docs = tmp_path / "out", tmp_path / "docs"
    go2ar = Entry("handshake", ("go2ar", "go2ar"))
    humans = Entry("handshake", ("humanoid", "child"))
    # circling, Stretch pair: 3x zero, 3x IK, 1 fall in 16, contact 0.6 > 0.2, swept -7 vs -6 (17% off)
    fake_run(out / CIRCLING.name, CIRCLING, 80, 1200.0, evaluation=evaluation(80, fall_fraction=1 / 16))
    grey = [np.full((36, 64, 3), 40 * k, dtype=np.uint8) for k in range(6)]
    write_mp4(out / CIRCLING.name / "video.mp4", iter(grey), 30.0)
    # go2ar handshake: 2.4x zero but 1.2x IK, 2 falls, contact no better than IK nor the zero action
    fake_run(out / go2ar.name, go2ar, 80, 1200.0, evaluation=evaluation(
        80, r_ic=(0.12, 0.1, 0.05), fall_fraction=2 / 16, contact=(0.2, 0.2), training_s=900.0, gap=(0.214, 0.5),
        touch=0.01, zero_contact=0.3))  # fmt: skip
    (out / go2ar.name / "video.mp4").write_bytes(b"")  # a video cut short: no still, the report still written
    # humanoid+child: no falls, 1.6x zero, the hands never meet
    fake_run(out / humans.name, humans, 80, 1200.0, evaluation=evaluation(80, r_ic=(0.16, 0.2, 0.1), contact=(0.0, 0.0)))
    write_report(ENTRIES, out, docs)

    summary = json.loads((docs / "showcase.json").read_text())
    rows = {row["entry"]: row for row in summary["entries"]}
    assert rows[CIRCLING.label]["targets"] == {
        "r_ic >= 2x zero": True, "r_ic >= 1.3x IK": True, "<= 1 fall in 16": True, "contact > IK": True,
        "contact > zero": True, "contact >= 0.5": True, "swept within 30%": True,
    }  # fmt: skip
    assert rows[go2ar.label]["targets"] == {
        "r_ic >= 2x zero": True, "r_ic >= 1.3x IK": False, "<= 1 fall in 16": False, "contact > IK": False,
        "contact > zero": False,
    }  # fmt: skip
    assert rows[humans.label]["targets"] == {"no falls": True, "r_ic >= 1.5x zero": True, "contact > 0": False}
    assert rows[go2ar.label]["policy_over_zero"] == pytest.approx(2.4)
    assert rows[go2ar.label]["falls"] == {"fraction": 0.125, "episodes": 16, "count": 2}
    assert rows["sparring:go2ar,go2ar"]["state"] == NOT_STARTED

    md = (docs / "showcase.md").read_text()
    lines = {line.split(" | ")[0][2:]: line for line in md.splitlines() if line.startswith("| ") and " | " in line}
    cells = [c.strip() for c in lines[go2ar.label].strip("|").split("|")]
    head = [c.strip() for c in lines["entry"].strip("|").split("|")]
    row = dict(zip(head, cells))
    assert row["state"] == "done" and row["train min"] == "15.0"
    assert (row["r_ic policy"], row["r_ic IK"], row["r_ic zero"]) == ("0.120", "0.100", "0.050")
    assert (row["x zero"], row["x IK"], row["falls"]) == ("2.40", "1.20", "2/16")
    assert row["targets met"] == "r_ic >= 2x zero"
    assert row["gap m policy / IK (touch <)"] == "0.21 / 0.50 (< 0.01)"
    assert (row["contact policy"], row["contact IK"], row["contact zero"]) == ("0.20", "0.20", "0.30")
    assert row["targets missed"] == "r_ic >= 1.3x IK, <= 1 fall in 16, contact > IK, contact > zero"
    circling = dict(zip(head, [c.strip() for c in lines[CIRCLING.label].strip("|").split("|")]))
    assert circling["swept deg (demo)"] == f"{math.degrees(-7.0):.0f} ({math.degrees(-6.0):.0f})"
    assert circling["video"] == "[video](../out/circling-stretch-stretch/video.mp4)"
    assert circling["targets missed"] == "-"
    assert circling["gap m policy / IK (touch <)"] == "-"  # an evaluation from before the figure
    assert circling["contact policy"].endswith(" (j)")  # and from before the surfaces decided contact
    assert lines["dancing:go2ar,go2ar"].startswith("| dancing:go2ar,go2ar | not run |")
    # the stills: the circling video's five frames, none for the broken video or the run without one
    assert f"![{CIRCLING.label}](showcase/{CIRCLING.name}.png)" in md
    with Image.open(docs / "showcase" / f"{CIRCLING.name}.png") as still:
        assert still.size == (5 * 240, 135)
    assert rows[go2ar.label]["still"] is None and "not a readable video" in rows[go2ar.label]["still_missing"]
    assert f"**{go2ar.label}**\n\nno still: " in md
    assert rows[humans.label]["still_missing"] == "no video"
    assert sorted(p.name for p in (docs / "showcase").iterdir()) == [f"{CIRCLING.name}.png"]


def test_a_gpu_run_is_an_extra_row_naming_its_card_beside_the_cpu_row(tmp_path):
    out, docs = tmp_path / "out", tmp_path / "docs"
    fake_run(out / CIRCLING.name, CIRCLING, 80, 1200.0, evaluation=evaluation(80))
    gpu = fake_run(out / "gpu" / CIRCLING.name, CIRCLING, 600, 180.0, minutes=3.0,
                   evaluation=evaluation(600, r_ic=(0.5, 0.1, 0.1), training_s=180.0))  # fmt: skip
    info = json.loads((gpu / "run.json").read_text())
    (gpu / "run.json").write_text(json.dumps({**info, "device": "cuda", "card": "NVIDIA H200"}))
    md = write_report(ENTRIES, out, docs).read_text()

    summary = json.loads((docs / "showcase.json").read_text())
    assert [row["entry"] for row in summary["gpu"]] == [CIRCLING.label]
    assert summary["gpu"][0]["card"] == "NVIDIA H200" and summary["gpu"][0]["policy_over_zero"] == pytest.approx(5.0)
    cpu_row = next(row for row in summary["entries"] if row["entry"] == CIRCLING.label)
    assert cpu_row["card"] == "cpu" and cpu_row["policy_over_zero"] == pytest.approx(3.0)
    cpu_part, gpu_part = md.split("## Trained on a GPU")
    assert f"| {CIRCLING.label} | done | cpu | 20.0 |" in cpu_part
    assert f"| {CIRCLING.label} | done | NVIDIA H200 | 3.0 |" in gpu_part.split("## What the pairs do")[0]
    assert f"**{CIRCLING.label}** (trained on NVIDIA H200)" in gpu_part
    assert [r["entry"] for r in summary["entries"]] == [e.label for e in ENTRIES]  # the CPU matrix unchanged


def test_the_rows_of_runs_not_on_this_machine_are_kept_from_the_last_report(tmp_path):
    import shutil

    out, docs = tmp_path / "out", tmp_path / "docs"
    go2ar = Entry("handshake", ("go2ar", "go2ar"))
    fake_run(out / CIRCLING.name, CIRCLING, 80, 1200.0, evaluation=evaluation(80))
    fake_run(out / go2ar.name, go2ar, 80, 1200.0, evaluation=evaluation(80, r_ic=(0.12, 0.1, 0.05)))
    fake_run(out / "gpu" / go2ar.name, go2ar, 600, 180.0, minutes=3.0, evaluation=evaluation(600, training_s=180.0))
    write_report(ENTRIES, out, docs)
    # a fresh machine: the go2ar runs are gone, the circling run is trained again
    shutil.rmtree(out / go2ar.name)
    shutil.rmtree(out / "gpu")
    fake_run(out / CIRCLING.name, CIRCLING, 90, 1200.0, evaluation=evaluation(90, r_ic=(0.4, 0.1, 0.1)))
    md = write_report(ENTRIES, out, docs).read_text()
    summary = json.loads((docs / "showcase.json").read_text())
    rows = {row["entry"]: row for row in summary["entries"]}
    assert rows[go2ar.label]["kept"] is True and rows[go2ar.label]["policy_over_zero"] == pytest.approx(2.4)
    assert "kept" not in rows[CIRCLING.label] and rows[CIRCLING.label]["policy_over_zero"] == pytest.approx(4.0)
    assert rows["sparring:go2ar,go2ar"]["state"] == NOT_STARTED  # never evaluated: nothing to keep
    assert [row["entry"] for row in summary["gpu"]] == [go2ar.label] and summary["gpu"][0]["kept"] is True
    assert f"| {go2ar.label} | done (kept) | cpu | 20.0 | 0.120 |" in md
    assert f"| {CIRCLING.label} | done | cpu | 20.0 | 0.400 |" in md
    # kept again by the next report, until the entry is run again
    write_report(ENTRIES, out, docs)
    again = {row["entry"]: row for row in json.loads((docs / "showcase.json").read_text())["entries"]}
    assert again[go2ar.label]["kept"] is True
    (docs / "showcase.json").write_text("{ not json")
    with pytest.raises(BuddyError, match="showcase.json: not readable JSON"):
        write_report(ENTRIES, out, docs)


def test_a_partial_run_shows_its_numbers_only_when_evaluated_at_its_checkpoint(tmp_path):
    out, docs = tmp_path / "out", tmp_path / "docs"
    run = fake_run(out / CIRCLING.name, CIRCLING, 40, 600.0, evaluation=evaluation(30, training_s=500.0))
    md = write_report([CIRCLING], out, docs).read_text()
    assert f"| {CIRCLING.label} | partial (iteration 40, 10.0 of 20 min) | |" in md  # an older evaluation is not shown
    (run / "evaluation.json").write_text(json.dumps(evaluation(40, training_s=600.0)))
    md = write_report([CIRCLING], out, docs).read_text()
    row = json.loads((docs / "showcase.json").read_text())["entries"][0]
    assert row["state"] == PARTIAL and row["policy_over_zero"] == pytest.approx(3.0)
    assert f"| {CIRCLING.label} | partial (iteration 40, 10.0 of 20 min) | cpu | 10.0 | 0.300 |" in md


def test_a_run_without_a_card_is_named_by_its_device(tmp_path):
    run = fake_run(tmp_path / "run", CIRCLING, 80, 1200.0, evaluation=evaluation(80))
    assert entry_status(run).card == "cpu"
    info = json.loads((run / "run.json").read_text())
    (run / "run.json").write_text(json.dumps({**info, "device": "cuda"}))
    assert entry_status(run).card == "cuda"
    (run / "run.json").write_text(json.dumps({**info, "device": "cpu", "card": "cpu"}))
    assert entry_status(run).card == "cpu"


@pytest.mark.parametrize(
    ("recall", "swept", "missed"),
    [(0.4, -7.0, ["contact >= 0.5"]), (0.6, -8.0, ["swept within 30%"]), (0.6, -4.0, ["swept within 30%"])],
)
def test_the_main_job_needs_half_the_held_hands_and_the_sweep_within_30_percent(recall, swept, missed):
    report = evaluation(1, contact=(recall, 0.2), swept=(swept, -6.0))  # 30% of -6 rad: -4.2 to -7.8
    targets = showcase.entry_targets(CIRCLING, report)
    assert [k for k, v in targets.items() if not v] == missed


def test_contact_is_a_target_only_where_the_demonstration_has_contact():
    report = evaluation(1, contact=(None, None), demo_contact=(None, 0.0))
    targets = showcase.entry_targets(Entry("sparring", ("go2ar", "go2ar")), report)
    assert "contact > IK" not in targets and "contact > zero" not in targets


def test_the_handshake_heights_are_reported_and_their_order_checked(tmp_path):
    out, docs = tmp_path / "out", tmp_path / "docs"
    heights = {("go2ar", "go2ar"): 0.45, ("go2ar", "stretch"): 0.62, ("stretch", "stretch"): 0.81}
    for pair, h in heights.items():
        entry = Entry("handshake", pair)
        fake_run(out / entry.name, entry, 80, 1200.0, evaluation=evaluation(80, height=(h, h + 0.1, 1.05)))
    write_report(ENTRIES, out, docs)
    summary = json.loads((docs / "showcase.json").read_text())
    assert [p["policy"] for p in summary["handshake"]["pairs"]] == [0.45, 0.62, 0.81]
    assert summary["handshake"]["ordered"] is True
    md = (docs / "showcase.md").read_text()
    assert "| go2ar+stretch | 0.62 | 0.72 | - | 1.05 |" in md and "stretch+stretch: **met**" in md  # the idle pair never touches
    assert handshake_order({**heights, ("go2ar", "stretch"): 0.9}) is False
    assert handshake_order({**heights, ("go2ar", "stretch"): None}) is None


# ---- the sparring arm ------------------------------------------------------------------------
def test_gripper_arm_labels_name_the_wrists_at_each_members_end_of_the_edges():
    rng = np.random.default_rng(3)
    T, k = 60, 4
    edge_index = rng.choice([0, 4, 9, 18, L_WRIST, R_WRIST], size=(T, k, 2))
    for member in (0, 1):
        expected = []
        for f in range(T):  # the reference, frame by frame: which wrist joints this member's ends hold
            ends = set(edge_index[f, :, member].tolist())
            expected.append({(False, False): 0, (True, False): 1, (False, True): 2, (True, True): 3}[
                (L_WRIST in ends, R_WRIST in ends)])  # fmt: skip
        np.testing.assert_array_equal(gripper_arm_labels(edge_index, member), expected)
    assert set(gripper_arm_labels(edge_index, 0)) == {0, 1, 2, 3}  # every label occurs in this sample
    with pytest.raises(BuddyError, match="member"):
        gripper_arm_labels(edge_index, 2)


def test_the_sparring_run_gets_its_arm_plot_and_fractions(tmp_path):
    from buddy_warp.clip import InteractionClip
    from buddy_warp.eig import EmbeddedGraph
    from buddy_warp.skeleton import rest_positions

    out, docs = tmp_path / "out", tmp_path / "docs"
    sparring = Entry("sparring", ("go2ar", "go2ar"))
    folder = out / sparring.name
    T = 10
    positions = np.broadcast_to(rest_positions(), (T, 2, 22, 3)).copy()
    positions[:, 1, :, 0] += 1.0
    edge_index = np.zeros((T, 2, 2), dtype=np.int32)  # edge 0: the root edge
    edge_index[:4, 1] = (L_WRIST, 0)  # member 0's left wrist for 4 frames, then its right for 6
    edge_index[4:, 1] = (R_WRIST, R_WRIST)
    folder.mkdir(parents=True)
    clip = InteractionClip(positions.astype(np.float32), 10.0, "sparring")
    EmbeddedGraph.from_edges(clip, edge_index).save(folder / "eig.npz")
    (folder / "run.json").write_text(json.dumps({"scene": "sparring", "agents": ["go2ar", "go2ar"]}))
    write_report(ENTRIES, out, docs)
    png = docs / "showcase_sparring_arm.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    fractions = json.loads((docs / "showcase.json").read_text())["sparring"]
    assert fractions["member 0 (go2ar)"] == {"neither": 0.0, "left wrist": 0.4, "right wrist": 0.6, "both wrists": 0.0}
    assert fractions["member 1 (go2ar)"]["neither"] == 0.4 and fractions["member 1 (go2ar)"]["right wrist"] == 0.6
    assert "showcase_sparring_arm.png" in (docs / "showcase.md").read_text()


# ---- end to end ------------------------------------------------------------------------------
def test_one_tiny_entry_end_to_end_then_skipped_when_run_again(tmp_path):
    import subprocess

    out, docs = tmp_path / "out", tmp_path / "docs"
    cmd = [sys.executable, "-m", "train.showcase", "--only", "handshake:stretch,stretch", "--iterations", "1",
           "--worlds", "2", "--eval-episodes", "2", "--out", str(out), "--docs", str(docs)]  # fmt: skip
    root = Path(__file__).resolve().parents[1]
    first = subprocess.run(cmd, cwd=root, capture_output=True, text=True)
    assert first.returncode == 0, first.stderr[-2000:]
    assert "[1/1 handshake:stretch,stretch] " in first.stderr and "handshake:stretch,stretch: trained" in first.stdout
    rows = json.loads((docs / "showcase.json").read_text())["entries"]
    row = next(r for r in rows if r["entry"] == "handshake:stretch,stretch")
    report = json.loads((out / "handshake-stretch-stretch" / "evaluation.json").read_text())
    assert row["state"] == DONE and row["iteration"] == 1
    assert row["r_ic"]["policy"] == report["interaction_reward"]["policy"]
    assert "contact_height" in report["semantic"]["whole_clip"]["demonstration"]
    again = subprocess.run(cmd, cwd=root, capture_output=True, text=True)
    assert again.returncode == 0 and "handshake:stretch,stretch: skipped" in again.stdout
