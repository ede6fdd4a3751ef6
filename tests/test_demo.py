"""``--demo``: one's own demonstration named by one spec, loaded, cropped, in the canonical frame,
and trained on by ``train.transfer`` with where it came from recorded in the run folder."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
import torch

import scenes
from buddy_warp.clip import InteractionClip, load_clip
from buddy_warp.errors import BuddyError
from buddy_warp.skeleton import JOINT_INDEX
from scenes.demo import load_demo
from test_bvh import handshake_pair

J = JOINT_INDEX


def _distances(p: np.ndarray) -> np.ndarray:
    flat = p.reshape(p.shape[0], -1, 3).astype(np.float64)
    return np.linalg.norm(flat[:, :, None] - flat[:, None], axis=-1)


def test_npz_demo_is_cropped_in_seconds_and_moved_rigidly_into_the_canonical_frame(tmp_path):
    clip = scenes.generate("handshake", 0)
    clip.save(tmp_path / "hs.npz")
    demo = load_demo(str(tmp_path / "hs.npz"), start=1.0, end=2.0)
    assert demo.num_frames == 31 and demo.fps == 30.0 and demo.scene == "handshake"
    np.testing.assert_allclose(_distances(demo.positions), _distances(clip.positions[30:61]), atol=1e-4)
    np.testing.assert_allclose(demo.positions[0, 0, J["pelvis"], :2], 0.0, atol=1e-5)
    assert demo.meta["demo"]["kind"] == "npz" and demo.meta["demo"]["start_s"] == 1.0 and len(demo.meta["demo"]["sha1"]) == 16


def test_a_60_fps_npz_demo_is_resampled_to_30_fps(tmp_path):
    clip = scenes.generate("circling", 0)
    fine = np.repeat(clip.positions[:20], 2, axis=0)[:-1].copy()
    fine[1::2] = 0.5 * (clip.positions[:19] + clip.positions[1:20])  # exact midpoints: 60 fps
    InteractionClip(fine, 60.0, "circling60").save(tmp_path / "c.npz")
    demo = load_demo(str(tmp_path / "c.npz"))
    assert demo.num_frames == 20 and "resampled from 60 to 30" in " ".join(demo.meta["notes"])
    np.testing.assert_allclose(_distances(demo.positions), _distances(clip.positions[:20]), atol=1e-4)


def test_interhuman_and_bvh_specs_load_and_say_where_they_came_from(tmp_path):
    pos = scenes.generate("handshake", 0).positions[:40]
    for k in (1, 2):
        (tmp_path / f"person{k}").mkdir()
        rows = np.zeros((40, 492), np.float32)
        rows[:, :66] = pos[:, k - 1].reshape(40, 66)
        np.save(tmp_path / f"person{k}" / "77.npy", rows)
    ih = load_demo(f"interhuman:{tmp_path}:77")
    assert ih.scene == "interhuman_77" and ih.meta["demo"]["files"][1].endswith("person2/77.npy")
    np.testing.assert_allclose(_distances(ih.positions), _distances(pos), atol=1e-4)
    a, b, _ = handshake_pair(tmp_path)
    bvh = load_demo(f"{a},{b}", end=1.0)
    assert bvh.scene == "person1+person2" and bvh.num_frames == 31 and bvh.meta["demo"]["kind"] == "bvh"


@pytest.mark.parametrize("spec", ["a.bvh", "x.txt", "interhuman:only", "a.bvh,b.bvh,c.bvh"])
def test_unreadable_specs_are_one_line_naming_the_forms(spec):
    with pytest.raises(BuddyError) as info:
        load_demo(spec)
    assert "\n" not in str(info.value) and spec in str(info.value)


def test_crop_outside_the_demonstration_is_refused(tmp_path):
    scenes.generate("handshake", 0).save(tmp_path / "hs.npz")
    with pytest.raises(BuddyError, match="cannot crop"):
        load_demo(str(tmp_path / "hs.npz"), start=50.0)


def test_scenes_export_demo_writes_the_clip_and_reports_its_plausibility(tmp_path):
    a, b, _ = handshake_pair(tmp_path)
    out = tmp_path / "demo.npz"
    result = subprocess.run([sys.executable, "-m", "scenes", "export", "--demo", f"{a},{b}", "--demo-start", "0.5",
                             "--out", str(out)], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    assert "bones rigid within" in result.stderr and "T-pose" in result.stderr and "warning" not in result.stderr
    assert load_clip(out).num_frames == 45


def _with_impossible_frames(clip: InteractionClip) -> InteractionClip:
    """A foot 15 cm through the floor and an arm inside the partner's chest, a few frames each."""
    p = clip.positions.copy()
    p[10:14, 0, [J["l_ankle"], J["l_foot"]], 2] -= 0.15
    p[25:29, 0, J["r_wrist"]] = p[25:29, 1, J["spine3"]]
    return InteractionClip(p, clip.fps, "dirty")


@pytest.mark.parametrize("kind", ["bvh", "npz with impossible frames"])
def test_transfer_trains_on_a_demo_and_records_where_it_came_from(tmp_path, monkeypatch, kind):
    """The real CLI and env, tiny: 2 worlds, 1 iteration; the graph is the placeholder graph of the
    demonstration (its features carry the impossible frames) so the test does not train the embedding."""
    import train.transfer as transfer
    from buddy_warp.pipeline import placeholder_graph

    if kind == "bvh":
        a, b, _ = handshake_pair(tmp_path)
        spec = f"{a},{b}"
    else:
        _with_impossible_frames(scenes.generate("handshake", 0)).save(tmp_path / "dirty.npz")
        spec = str(tmp_path / "dirty.npz")
    monkeypatch.setattr(transfer, "graph_for_clip", lambda clip, **kwargs: (placeholder_graph(clip), "placeholder"))
    out = tmp_path / "run"
    transfer.main(["--demo", spec, "--demo-end", "1.5", "--worlds", "2", "--iterations", "1", "--out", str(out),
                   "--no-eval", "--no-progress"])
    info = json.loads((out / "run.json").read_text())
    assert info["agents"] == ["stretch", "stretch"] and info["demo"]["spec"] == spec and info["demo"]["end_s"] == 1.5
    state = torch.load(out / "checkpoint.pt", weights_only=False)
    assert state["iteration"] == 1
    assert all(torch.isfinite(v).all() for v in state["policy"].values())
    for key in ("mean_reward", "r_ic", "policy_loss", "value_loss"):
        assert np.isfinite(state["history"][0][key]), key


def test_embed_takes_the_same_demo_spec(tmp_path, monkeypatch):
    import buddy_warp.embedding as embedding
    import train.embed as embed
    from buddy_warp.eig import load_eig
    from buddy_warp.pipeline import placeholder_graph

    seen = []
    monkeypatch.setattr(embed, "_mvae", lambda args: None)
    monkeypatch.setattr(embedding, "graph_for_clip", lambda clip, **kwargs: (seen.append(clip) or placeholder_graph(clip), "placeholder"))
    a, b, _ = handshake_pair(tmp_path)
    embed.main(["--demo", f"{a},{b}", "--demo-end", "1", "--out", str(tmp_path / "embed")])
    assert seen[0].scene == "person1+person2" and seen[0].num_frames == 31
    assert load_eig(tmp_path / "embed" / "eig.npz").clip.scene == "person1+person2"
