"""Tests of how a scene's graph is made and found: reproducible on any thread count, looked up
shipped, then cached, then built, and the shipped MVAE and graphs are the ones the code makes.

Clips are the synthetic ones of ``test_embedding``; the models are tiny, except in the one test that
rebuilds a shipped graph at full size.
"""

from __future__ import annotations

import random

import numpy as np
import pytest
import torch

import scenes
from buddy_warp.eig import EmbeddedGraph, load_eig
from buddy_warp.embedding import EmbedConfig, GraphVariant, build_eig, graph_for_clip, store, train_embedding
from buddy_warp.embedding.graphs import graph_file_name, graph_key
from buddy_warp.embedding.mvae import (
    MVAE,
    MVAEConfig,
    library_mvae,
    load_mvae,
    model_digest,
    model_key,
    mvae_key,
    save_checkpoint,
    save_model,
    sequences_from_clips,
    train_mvae,
)
from buddy_warp.errors import BuddyError
from tests.test_embedding import TINY_MVAE, synthetic_clip

TINY_EMBED = dict(iterations=12, batch=8, horizon=2, hidden=16, key_dim=8, world_weight=0.0)


@pytest.fixture(scope="module")
def clips():
    return [synthetic_clip(0), synthetic_clip(1)]


@pytest.fixture(scope="module")
def tiny_mvae(clips) -> MVAE:
    model, _ = train_mvae(sequences_from_clips(clips), MVAEConfig(steps=3, **TINY_MVAE), progress=False)
    return model


@pytest.fixture
def places(tmp_path, monkeypatch):
    """An empty user cache and empty shipped folders, so a test sees only what it puts there."""
    monkeypatch.setenv("BUDDY_WARP_CACHE", str(tmp_path / "cache"))
    monkeypatch.setattr(store, "SHIPPED_MVAE", tmp_path / "assets" / "mvae.pt")
    monkeypatch.setattr(store, "SHIPPED_GRAPHS", tmp_path / "assets" / "graphs")
    return tmp_path


def _on_threads(threads: int, build):
    before = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        return build()
    finally:
        torch.set_num_threads(before)


def test_mvae_weights_come_out_identical_on_one_and_two_torch_threads(clips):
    # the default model size: smaller ones are below torch's grain for splitting work over threads
    seqs = sequences_from_clips(clips)
    config = MVAEConfig(steps=3)
    weights = [model_digest(_on_threads(n, lambda: train_mvae(seqs, config, progress=False)[0])) for n in (1, 2)]
    assert weights[0] == weights[1]


def test_embedding_and_graph_come_out_identical_on_one_and_two_torch_threads(clips, tiny_mvae):
    # big enough a batch that torch splits work over two threads (unpinned, the weights then differ)
    embed = EmbedConfig(iterations=12, batch=32, horizon=2, hidden=32, key_dim=16, world_weight=0.0)
    variant = GraphVariant("E4", "learned", 4)
    weights = [model_digest(_on_threads(n, lambda: train_embedding(clips[0], variant, tiny_mvae, embed,
                                                                  progress=False)[0])) for n in (1, 2)]
    assert weights[0] == weights[1]
    one, two = (_on_threads(n, lambda: build_eig(clips[0], 4, embed, tiny_mvae, progress=False)) for n in (1, 2))
    np.testing.assert_array_equal(one.edge_index, two.edge_index)
    np.testing.assert_array_equal(one.features, two.features)


def test_a_build_restores_the_thread_count_and_leaves_the_global_random_state_alone(clips, tiny_mvae):
    torch.manual_seed(123)
    expected = torch.rand(3)
    torch.manual_seed(123)
    _on_threads(2, lambda: (build_eig(clips[0], 3, EmbedConfig(**TINY_EMBED), tiny_mvae, progress=False),
                            torch.get_num_threads()))
    assert torch.equal(torch.rand(3), expected)
    before = torch.get_num_threads()
    build_eig(clips[0], 3, EmbedConfig(**TINY_EMBED), tiny_mvae, progress=False)
    assert torch.get_num_threads() == before


def test_graph_for_clip_looks_up_shipped_then_the_cache_then_builds(places, clips, tiny_mvae):
    config = EmbedConfig(**TINY_EMBED)
    built, source = graph_for_clip(clips[0], edges=3, mvae=tiny_mvae, config=config, progress=False)
    cached = places / "cache" / graph_file_name(clips[0], graph_key(clips[0], 3, config, tiny_mvae))
    assert source == f"built, cached in {cached}" and cached.is_file()
    again, source = graph_for_clip(clips[0], edges=3, mvae=tiny_mvae, config=config, progress=False)
    assert source == f"cache {cached}"
    np.testing.assert_array_equal(again.edge_index, built.edge_index)
    # a shipped graph wins over the cache: ship one whose edges differ, to see which is read
    shipped = EmbeddedGraph.from_edges(clips[0], np.zeros_like(built.edge_index))
    shipped.save(store.SHIPPED_GRAPHS / cached.name)
    found, source = graph_for_clip(clips[0], edges=3, mvae=tiny_mvae, config=config, progress=False)
    assert source == "shipped" and np.all(found.edge_index == 0)
    rebuilt, source = graph_for_clip(clips[0], edges=3, mvae=tiny_mvae, config=config, rebuild=True, progress=False)
    assert source.startswith("built") and np.array_equal(rebuilt.edge_index, built.edge_index)
    # another seed, edge count or clip is another graph
    other_seed = graph_for_clip(clips[0], edges=3, seed=1, mvae=tiny_mvae, config=config, progress=False)[1]
    other_clip = graph_for_clip(clips[1], edges=3, mvae=tiny_mvae, config=config, progress=False)[1]
    assert other_seed.startswith("built") and other_clip.startswith("built")


def test_library_mvae_takes_the_shipped_model_only_for_its_training_clips(places, clips):
    config = MVAEConfig()
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(1)
        shipped, cached = MVAE(config), MVAE(config)
    save_model(store.SHIPPED_MVAE, shipped, mvae_key(config, clips))
    assert model_digest(library_mvae(clips)) == model_digest(shipped)
    assert model_digest(library_mvae()) == model_digest(shipped)  # no clips: the shipped one of the config
    # other training clips: not the shipped model but the cache's (a finished training checkpoint)
    other = clips[:1]
    path = places / "cache" / f"mvae-{mvae_key(config, other)}.pt"
    save_checkpoint(path, cached, torch.optim.Adam(cached.parameters()), config.steps, [], random.Random(0),
                    torch.Generator())
    assert model_digest(library_mvae(other)) == model_digest(cached) != model_digest(shipped)
    store.SHIPPED_MVAE.unlink()
    with pytest.raises(BuddyError, match="hand in the clips"):
        library_mvae()


def test_shipped_mvae_is_the_one_trained_on_the_scene_library():
    library = [scenes.generate(scene, seed) for scene, seed in scenes.library()]
    assert model_key(store.SHIPPED_MVAE) == mvae_key(MVAEConfig(), library)
    assert store.SHIPPED_MVAE.stat().st_size < 5e6


def _shipped_path(clip) -> tuple:
    mvae = load_mvae(store.SHIPPED_MVAE)
    return mvae, store.SHIPPED_GRAPHS / graph_file_name(clip, graph_key(clip, 4, EmbedConfig(), mvae))


@pytest.mark.parametrize("scene", scenes.SCENE_NAMES)
def test_every_builtin_scene_has_its_shipped_graph_with_the_demonstration_features(scene):
    clip = scenes.generate(scene, 0)
    _, path = _shipped_path(clip)
    assert path.is_file(), f"{path.name} not shipped: python -m train.embed ship"
    graph = load_eig(path)
    np.testing.assert_array_equal(graph.clip.positions, clip.positions)
    assert graph.num_edges == 4 and np.all(graph.edge_index[:, 0] == 0)
    # features recomputed from the positions by hand: relative position, then midpoint
    pos = clip.positions.astype(np.float64)
    t = np.arange(graph.num_frames)[:, None]
    p1, p2 = pos[t, 0, graph.edge_index[..., 0]], pos[t, 1, graph.edge_index[..., 1]]
    np.testing.assert_allclose(graph.features, np.concatenate([p2 - p1, (p1 + p2) / 2], -1), atol=1e-6)


def test_rebuilding_the_cheapest_shipped_graph_gives_one_graph_on_any_thread_count(tmp_path, monkeypatch):
    """The build trains a selector, so its picks are bit-exact only on the same CPU kernels and
    library versions: on another processor (another vector width of torch's kernels) the training
    takes another path and picks other edges, so a rebuild is compared with itself on another
    thread count, and with the shipped graph only in what every build must hold."""
    monkeypatch.setenv("BUDDY_WARP_CACHE", str(tmp_path))
    clip = min((scenes.generate(scene, 0) for scene in scenes.SCENE_NAMES), key=lambda c: c.num_frames)
    _, path = _shipped_path(clip)
    shipped = load_eig(path)
    threads = torch.get_num_threads()
    builds = []
    try:
        for n in (1, 2):
            torch.set_num_threads(n)
            rebuilt, source = graph_for_clip(clip, rebuild=True, progress=False)
            assert source.startswith("built")
            builds.append(rebuilt)
    finally:
        torch.set_num_threads(threads)
    np.testing.assert_array_equal(builds[0].edge_index, builds[1].edge_index)
    np.testing.assert_array_equal(builds[0].features, builds[1].features)
    assert builds[0].edge_index.shape == shipped.edge_index.shape and np.all(builds[0].edge_index[:, 0] == 0)


def test_shipped_graphs_hold_the_demonstrations_contacts():
    from buddy_warp.embedding.contact import contact_coverage, reach_coverage

    wrists = ("l_wrist", "r_wrist")
    for scene in ("circling", "handshake"):
        clip = scenes.generate(scene, 0)
        graph = load_eig(_shipped_path(clip)[1])
        held = contact_coverage(clip.positions, graph.edge_index, joints=wrists, neighbours=False)
        assert held.asked > 50 and held.fraction >= 0.8, (scene, held)
    clip = scenes.generate("sparring", 0)
    reach = reach_coverage(clip.positions, load_eig(_shipped_path(clip)[1]).edge_index, wrists, radius=0.25)
    assert reach.asked > 100 and reach.fraction >= 0.6, reach


def test_report_cli_prints_every_scene_and_draws_the_heat_map(tmp_path, capsys):
    import json

    from train.embed import main

    main(["report", "--figure", str(tmp_path / "heat.png"), "--json", str(tmp_path / "report.json")])
    out = capsys.readouterr().out
    assert all(f"| {scene} |" in out for scene in scenes.SCENE_NAMES) and "| root-root | 0.250 |" in out
    assert (tmp_path / "heat.png").stat().st_size > 1000
    reports = json.loads((tmp_path / "report.json").read_text())
    assert [r["scene"] for r in reports] == list(scenes.SCENE_NAMES)
