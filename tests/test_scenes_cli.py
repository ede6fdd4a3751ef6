"""``python -m scenes``: list, export of built-in, InterHuman and BVH clips, refusal of bad input."""

from __future__ import annotations

import subprocess
import sys

import numpy as np

import scenes
from buddy_warp.clip import load_clip
from test_scene_loaders import CMU_JOINTS, random_motion, write_bvh


def _run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "scenes", *args], capture_output=True, text=True, timeout=120)


def test_list_prints_one_scene_name_a_line():
    result = _run("list")
    assert result.returncode == 0
    assert result.stdout.split("\n")[:-1] == list(scenes.SCENE_NAMES)


def test_export_scene_writes_the_generated_clip(tmp_path):
    out = tmp_path / "deep" / "handshake.npz"
    result = _run("export", "--scene", "handshake", "--seed", "3", "--out", str(out))
    assert result.returncode == 0, result.stderr
    clip = load_clip(out)
    assert clip.scene == "handshake" and clip.fps == 30.0 and clip.meta["seed"] == 3
    np.testing.assert_array_equal(clip.positions, scenes.generate("handshake", 3).positions)
    assert [p.name for p in out.parent.iterdir()] == ["handshake.npz"]  # no temporary left behind


def test_unknown_scene_exits_2_with_one_line_listing_the_known_scenes(tmp_path):
    out = tmp_path / "x.npz"
    result = _run("export", "--scene", "tango", "--out", str(out))
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error:") and "tango" in lines[0]
    assert all(name in lines[0] for name in scenes.SCENE_NAMES)
    assert "Traceback" not in result.stderr and not out.exists()


def test_export_interhuman_canonical(tmp_path):
    rng = np.random.default_rng(0)
    for k in (1, 2):
        (tmp_path / f"person{k}").mkdir()
        np.save(tmp_path / f"person{k}" / "9.npy", rng.normal(size=(10, 492)).astype(np.float32))
    out = tmp_path / "ih.npz"
    result = _run("export", "--interhuman", str(tmp_path), "--clip", "9", "--canonical", "--out", str(out))
    assert result.returncode == 0, result.stderr
    clip = load_clip(out)
    assert clip.positions.shape == (10, 2, 22, 3) and clip.meta["canonical"] is True
    np.testing.assert_allclose(clip.positions[0, 0, 0, :2], 0.0, atol=1e-5)


def test_export_interhuman_missing_file_is_one_line_naming_it(tmp_path):
    (tmp_path / "person1").mkdir()
    np.save(tmp_path / "person1" / "9.npy", np.zeros((10, 492), np.float32))
    result = _run("export", "--interhuman", str(tmp_path), "--clip", "9", "--out", str(tmp_path / "o.npz"))
    assert result.returncode == 2 and "Traceback" not in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1 and str(tmp_path / "person2" / "9.npy") in result.stderr


def test_export_bvh_pair(tmp_path):
    for name, seed in (("a", 0), ("b", 1)):
        write_bvh(tmp_path / f"{name}.bvh", CMU_JOINTS, random_motion(CMU_JOINTS, 6, seed))
    out = tmp_path / "bvh.npz"
    result = _run("export", "--bvh", str(tmp_path / "a.bvh"), str(tmp_path / "b.bvh"), "--units", "cm", "--out", str(out))
    assert result.returncode == 0, result.stderr
    assert load_clip(out).positions.shape == (6, 2, 22, 3)
