"""The seeded comparison of transfer variants (buddy_warp.comparison, bench.low_level): which runs it
starts, resumes and skips, and the mean and spread it reports from the runs' evaluations."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
from test_showcase import evaluation, fake_run

from bench import low_level
from buddy_warp import comparison
from buddy_warp.comparison import Variant, run_folder
from buddy_warp.showcase import Entry

VARIANTS = (Variant("pretrained", ("--pretrained", "low.pt")), Variant("scratch", ("--pretrained", "none")))
ENTRY = Entry("circling", ("go2ar", "go2ar"))


def test_the_comparison_starts_resumes_skips_and_evaluates_each_seeded_run_with_its_variants_arguments(tmp_path):
    out = tmp_path / "runs"
    fake_run(run_folder(out, "circling", VARIANTS[0], 0), ENTRY, 50, 100.0, minutes=None, iterations=50,
             evaluation=evaluation(50))  # fmt: skip
    fake_run(run_folder(out, "circling", VARIANTS[1], 0), ENTRY, 20, 40.0, minutes=None, iterations=50)
    fake_run(run_folder(out, "circling", VARIANTS[0], 1), ENTRY, 50, 100.0, minutes=None, iterations=50)
    calls, reports = [], []

    def run(cmd, prefix, log):
        calls.append(cmd)
        folder = Path(cmd[cmd.index("--out" if "--out" in cmd else "--run") + 1])
        fake_run(folder, ENTRY, 50, 100.0, minutes=None, iterations=50, evaluation=evaluation(50))
        return 0

    results = comparison.run_comparison(["circling"], ("go2ar", "go2ar"), VARIANTS, [0, 1], out, None, 50,
                                        log=open(tmp_path / "log", "w"), run=run, after_each=lambda: reports.append(1))  # fmt: skip
    assert [folder.name for folder, _ in results] == [
        "circling-pretrained-seed0", "circling-scratch-seed0", "circling-pretrained-seed1", "circling-scratch-seed1"]  # fmt: skip
    assert all(rc == 0 for _, rc in results) and len(reports) == 4
    resumed, evaluated, started = calls
    assert resumed[2] == "train.transfer" and "--resume" in resumed and resumed[resumed.index("--pretrained") + 1] == "none"
    assert evaluated[2] == "train.evaluate"
    assert "--resume" not in started and started[started.index("--iterations") + 1] == "50"
    assert started[started.index("--seed") + 1] == "1" and started[started.index("--pretrained") + 1] == "none"


def test_the_summary_is_the_mean_and_spread_over_the_seeds_of_each_variant(tmp_path):
    out = tmp_path / "runs"
    for seed, (policy, contact) in enumerate([(0.2, 0.5), (0.4, 0.7), (0.3, 0.6)]):
        fake_run(run_folder(out, "circling", VARIANTS[0], seed), ENTRY, 50, 100.0, minutes=None, iterations=50,
                 evaluation=evaluation(50, r_ic=(policy, 0.1, 0.05), contact=(contact, 0.1)))  # fmt: skip
    fake_run(run_folder(out, "circling", VARIANTS[1], 0), ENTRY, 50, 100.0, minutes=None, iterations=50,
             evaluation=evaluation(50, r_ic=(0.1, 0.1, 0.05), fall_fraction=0.25))  # fmt: skip
    rows = comparison.summarise(["circling"], VARIANTS, [0, 1, 2], out)
    pretrained, scratch = rows
    r_ic = pretrained["figures"]["r_ic"]
    assert pretrained["seeds"] == [0, 1, 2]
    assert r_ic["values"] == [0.2, 0.4, 0.3]
    assert r_ic["mean"] == pytest.approx(0.3) and r_ic["std"] == pytest.approx(math.sqrt(2 / 300))
    assert pretrained["figures"]["over_zero"]["mean"] == pytest.approx(6.0)
    assert pretrained["figures"]["contact_recall"]["mean"] == pytest.approx(0.6)
    assert pretrained["figures"]["swept_deg"]["values"][0] == pytest.approx(math.degrees(-7.0))
    assert scratch["seeds"] == [0] and scratch["figures"]["falls"]["mean"] == 0.25 and scratch["figures"]["r_ic"]["std"] == 0.0
    table = comparison.summary_markdown(rows)
    assert "| circling | pretrained | 3 | 0.300 ± 0.082 (0.200, 0.400, 0.300) |" in table


def test_the_bench_refuses_a_missing_pretrained_file_and_an_unknown_body_in_one_line(tmp_path, capsys):
    for argv, needle in ((["--pretrained", str(tmp_path / "no.pt")], "no.pt"), (["--agents", "go2ar,dog"], "'dog'"),
                         (["--scenes", "tango"], "'tango'")):  # fmt: skip
        with pytest.raises(SystemExit) as exc:
            low_level.main([*argv, "--out", str(tmp_path / "runs"), "--json", str(tmp_path / "s.json")])
        assert exc.value.code == 2
        err = capsys.readouterr().err.strip()
        assert needle in err and len(err.splitlines()) == 1
    assert not (tmp_path / "s.json").exists()


def test_the_bench_writes_its_summary_json_after_each_run(tmp_path, monkeypatch, capsys):
    low = tmp_path / "low.pt"
    low.write_bytes(b"")

    def run_comparison(scenes, agents, variants, seeds, out, minutes, iterations, worlds, eval_episodes, after_each):
        fake_run(run_folder(out, "circling", variants[1], 0), ENTRY, 5, 10.0, minutes=None, iterations=5, evaluation=evaluation(5))
        after_each()
        return [(run_folder(out, "circling", variants[1], 0), 0)]

    monkeypatch.setattr(comparison, "run_comparison", run_comparison)
    summary = tmp_path / "s.json"
    low_level.main(["--pretrained", f"{low},{low}", "--scenes", "circling", "--seeds", "1", "--iterations", "5",
                    "--out", str(tmp_path / "runs"), "--json", str(summary)])  # fmt: skip
    payload = json.loads(summary.read_text())
    assert payload["iterations"] == 5 and [r["variant"] for r in payload["rows"]] == ["pretrained", "scratch"]
    assert payload["rows"][1]["seeds"] == [0] and payload["rows"][0]["seeds"] == []
    assert "| circling | scratch | 1 |" in capsys.readouterr().out


def test_the_bench_runs_one_variant_alone_where_asked(tmp_path, monkeypatch):
    low = tmp_path / "low.pt"
    low.write_bytes(b"")
    asked = []

    def run_comparison(scenes, agents, variants, seeds, out, minutes, iterations, worlds, eval_episodes, after_each):
        asked.append([(v.name, v.args) for v in variants])
        return []

    monkeypatch.setattr(comparison, "run_comparison", run_comparison)
    low_level.main(["--pretrained", f"{low},{low}", "--variants", "pretrained", "--iterations", "5",
                    "--out", str(tmp_path / "runs"), "--json", str(tmp_path / "s.json")])  # fmt: skip
    assert asked == [[("pretrained", ("--pretrained", f"{low},{low}"))]]


def test_the_bench_starts_its_seeds_where_asked_and_refuses_a_negative_one(tmp_path, monkeypatch, capsys):
    low = tmp_path / "low.pt"
    low.write_bytes(b"")
    asked = []

    def run_comparison(scenes, agents, variants, seeds, out, minutes, iterations, worlds, eval_episodes, after_each):
        asked.append(list(seeds))
        return []

    monkeypatch.setattr(comparison, "run_comparison", run_comparison)
    common = ["--pretrained", f"{low},{low}", "--iterations", "5", "--out", str(tmp_path / "runs"), "--json", str(tmp_path / "s.json")]
    low_level.main([*common, "--seeds", "2", "--first-seed", "2"])
    assert asked == [[2, 3]]
    with pytest.raises(SystemExit) as exc:
        low_level.main([*common, "--first-seed", "-1"])
    assert exc.value.code == 2 and "--first-seed -1" in capsys.readouterr().err
