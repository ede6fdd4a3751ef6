"""Tests of the interaction embedding: pose representation, MVAE, hard-attention selection, EIG output, CLIs.

Clips are synthesised here from the skeleton's forward kinematics with smooth random rotations,
so the tests need no scene library; models are tiny and trained for a few steps.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from buddy_warp.clip import InteractionClip
from buddy_warp.eig import load_eig
from buddy_warp.embedding.mvae import MVAEConfig, load_mvae, sequences_from_clips, train_mvae
from buddy_warp.embedding.pose import encode_sequence, integrate
from buddy_warp.embedding.selector import (
    NUM_EDGES,
    EdgeSelector,
    GraphVariant,
    InteractionPredictor,
    character_frame_graph,
)
from buddy_warp.skeleton import axis_angle_to_matrix, forward_kinematics

REPO = Path(__file__).resolve().parents[1]


def smooth_noise(rng: np.random.Generator, frames: int, shape: tuple, scale: float) -> np.ndarray:
    """Gaussian-filtered white noise [frames, *shape] with standard deviation ``scale``."""
    width = 10
    kernel = np.exp(-0.5 * (np.arange(-3 * width, 3 * width + 1) / width) ** 2)
    raw = rng.normal(size=(frames + 6 * width,) + shape)
    out = np.apply_along_axis(lambda v: np.convolve(v, kernel / kernel.sum(), mode="valid"), 0, raw)[:frames]
    return out * scale / out.std()


def synthetic_clip(seed: int, frames: int = 90) -> InteractionClip:
    """Two people facing each other about a metre apart, moving every joint smoothly."""
    rng = np.random.default_rng(seed)
    people = []
    for person in range(2):
        rotvec = smooth_noise(rng, frames, (22, 3), 0.25)
        rotvec[:, 0, :2] = 0.0
        rotvec[:, 0, 2] = np.pi * person + smooth_noise(rng, frames, (), 0.3)
        root = np.array([0.5 - person, 0.0, 0.95]) + smooth_noise(rng, frames, (3,), 0.05)
        people.append(forward_kinematics(axis_angle_to_matrix(rotvec), root))
    return InteractionClip(np.stack(people, 1).astype(np.float32), 30.0, "synthetic")


TINY_MVAE = dict(hidden=32, experts=2, gate_hidden=16, batch=16, rollout=2, checkpoint_every=2)


@pytest.fixture(scope="session")
def clips() -> list[InteractionClip]:
    return [synthetic_clip(0), synthetic_clip(1)]


@pytest.fixture(scope="session")
def tiny_mvae_path(tmp_path_factory, clips) -> Path:
    path = tmp_path_factory.mktemp("mvae") / "mvae.pt"
    torch.manual_seed(0)
    train_mvae(sequences_from_clips(clips), MVAEConfig(steps=4, **TINY_MVAE), path, progress=False)
    return path


def test_pose_integration_reproduces_world_joint_positions(clips):
    positions = clips[0].positions[:, 1].astype(np.float64)
    poses, root_xy, yaw = encode_sequence(positions)
    assert poses.shape == (positions.shape[0], 69)
    world, r, y = torch.as_tensor(positions[0]), root_xy[0], yaw[0]
    for t in range(1, positions.shape[0]):
        world, r, y = integrate(poses[t], r, y)
    np.testing.assert_allclose(world.numpy(), positions[-1], atol=1e-4)


def test_pose_is_invariant_to_where_the_person_stands_and_faces(clips):
    positions = clips[0].positions[:, 0].astype(np.float64)
    angle = 1.1
    rot = np.array([[np.cos(angle), -np.sin(angle), 0], [np.sin(angle), np.cos(angle), 0], [0, 0, 1]])
    moved = positions @ rot.T + np.array([3.0, -2.0, 0.0])
    np.testing.assert_allclose(encode_sequence(moved)[0].numpy(), encode_sequence(positions)[0].numpy(), atol=1e-4)


def test_character_graph_swaps_roles_for_character_two_in_its_heading_frame(clips):
    pos = clips[0].positions[:3].astype(np.float64)  # [3, 2, 22, 3]
    encoded = [encode_sequence(pos[:, p]) for p in (0, 1)]
    root_xy = torch.stack([e[1] for e in encoded], 1)
    yaw = torch.stack([e[2] for e in encoded], 1)
    graph = character_frame_graph(torch.as_tensor(pos, dtype=torch.float32), root_xy, yaw).numpy()
    assert graph.shape == (3, 2, NUM_EDGES, 6)
    for k in (0, 1):
        for t in range(3):
            c, s = np.cos(-float(yaw[t, k])), np.sin(-float(yaw[t, k]))
            rot = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
            origin = np.array([*root_xy[t, k].numpy(), 0.0])
            own, partner = (pos[t, k] - origin) @ rot.T, (pos[t, 1 - k] - origin) @ rot.T
            for i, j in [(0, 0), (20, 21), (15, 7)]:
                want = np.concatenate([partner[j] - own[i], 0.5 * (own[i] + partner[j])])
                np.testing.assert_allclose(graph[t, k, i * 22 + j], want, atol=1e-5)


@pytest.mark.parametrize("training", [True, False])
def test_hard_attention_selects_exactly_one_distinct_edge_per_head_and_head_zero_is_root(training):
    torch.manual_seed(0)
    selector = EdgeSelector(heads=4, hidden=16, key_dim=8).train(training)
    with torch.no_grad():
        selector.prior[:] = 0.0
        selector.prior[:, 5] = 50.0  # every head prefers edge 5: the heads after the first must pick others
    pose, graph = torch.randn(5, 69), torch.randn(5, NUM_EDGES, 7)
    attention, selection = selector(pose, graph)
    assert attention.shape == (5, 4, NUM_EDGES) and selection.index.shape == (5, 4)
    one_hot = torch.nn.functional.one_hot(selection.index, NUM_EDGES).float()
    assert torch.equal(attention, one_hot)
    assert torch.all(selection.index[:, 0] == 0) and torch.all(selection.index[:, 1] == 5)
    assert all(len(set(row)) == 4 for row in selection.index.tolist())
    picked = torch.einsum("nhe,nef->nhf", attention, graph)
    assert torch.equal(picked, graph[torch.arange(5)[:, None], selection.index])


def test_relaxed_phase_feeds_the_soft_sample_and_keeps_one_hot_picks():
    torch.manual_seed(0)
    selector = EdgeSelector(heads=3, hidden=16, key_dim=8).train()
    selector.hard = False
    attention, selection = selector(torch.randn(4, 69), torch.randn(4, NUM_EDGES, 7))
    torch.testing.assert_close(attention[:, 1:], selection.soft[:, 1:])
    assert torch.all(attention[:, 1:].max(-1).values < 1.0)
    torch.testing.assert_close(selection.hard, torch.nn.functional.one_hot(selection.index, NUM_EDGES).float())


def test_graph_consistency_is_zero_for_a_constant_pick_and_largest_for_a_flat_attention():
    from buddy_warp.embedding.embed import graph_consistency
    from buddy_warp.embedding.selector import Selection

    batch, heads = 6, 3
    constant = torch.zeros(batch * 2, heads, NUM_EDGES)
    constant[:, :, 7] = 1.0
    flat = torch.full((batch * 2, heads, NUM_EDGES), 1.0 / NUM_EDGES)
    changing = torch.nn.functional.one_hot(torch.arange(batch * 2 * heads).reshape(batch * 2, heads), NUM_EDGES).float()
    value = {name: float(graph_consistency(Selection(None, soft, soft), batch))
             for name, soft in (("constant", constant), ("flat", flat), ("changing", changing))}
    assert value["constant"] == pytest.approx(0.0, abs=1e-6)
    assert value["flat"] == pytest.approx(1.0 - 1.0 / NUM_EDGES, abs=1e-5)
    assert value["changing"] == pytest.approx(1.0 - 1.0 / batch, abs=1e-5)


def test_gradients_flow_through_the_hard_selection_to_the_query_and_keys():
    torch.manual_seed(0)
    selector = EdgeSelector(heads=3, hidden=16, key_dim=8).train()
    pose, graph = torch.randn(6, 69), torch.randn(6, NUM_EDGES, 7)
    attention, _ = selector(pose, graph)
    (torch.einsum("nhe,nef->nhf", attention, graph) ** 2).sum().backward()
    for module in (selector.query, selector.key):
        grads = [p.grad for p in module.parameters()]
        assert all(g is not None for g in grads) and sum(float(g.abs().sum()) for g in grads) > 0
    assert selector.log_scale.grad is not None and selector.prior.grad.abs().sum() > 0


def test_trained_selection_leaves_the_uniform_attention_and_picks_consistent_edges(clips, tiny_mvae_path):
    """Guards against an attention that stays near flat over the 484 edges (top probability near
    1/484), whose picks are noise: a short training must make it decisive."""
    from buddy_warp.embedding.embed import EmbedConfig, clip_tensors, demonstration_selection, train_embedding

    mvae = load_mvae(tiny_mvae_path)
    config = EmbedConfig(iterations=80, batch=16, horizon=2, hidden=16, key_dim=8, world_weight=0.0)
    predictor, history = train_embedding(clips[0], GraphVariant("E3", "learned", 3), mvae, config, progress=False)
    data = clip_tensors(clips[0], mvae)
    graph = character_frame_graph(data.positions, data.root_xy, data.yaw).reshape(-1, NUM_EDGES, 6)
    with torch.no_grad():
        unit = (graph - predictor.graph_mean) / predictor.graph_std
        length = (graph[..., :3].norm(dim=-1, keepdim=True) - predictor.length_mean) / predictor.length_std
        logits = predictor.selector.logits(data.poses.reshape(-1, 69), torch.cat([unit, length], -1))
    top = torch.softmax(logits, -1).max(-1).values.mean()
    assert top > 0.5  # uniform: 1/484 = 0.002
    selection = demonstration_selection(predictor, data)  # [T, 2, 3]
    assert np.all(selection[..., 0] == 0) and np.all(selection[..., 1] != selection[..., 2])
    # consistent over time: the most frequent partner vertex of each learned head covers a good share
    # of the frames (the own end is the vertex nearest to it, which moves with the poses)
    for head in (1, 2):
        assert np.bincount(selection[:, 0, head] % 22).max() > 0.2 * len(selection)
    assert history[-1]["variance"] < history[0]["variance"]


def test_predictor_shapes_for_every_ablation_variant(tiny_mvae_path):
    mvae = load_mvae(tiny_mvae_path)
    for variant in (GraphVariant("E0", "none", 0), GraphVariant("E4", "learned", 4),
                    GraphVariant("EF", "full", NUM_EDGES), GraphVariant("ER", "random", 4)):
        predictor = InteractionPredictor(variant, mvae.decoder, mvae.config.latent, hidden=16, key_dim=8)
        pred, _ = predictor(torch.randn(7, 69), torch.randn(7, NUM_EDGES, 6))
        assert pred.shape == (7, 69)


def test_mvae_loss_decreases_over_a_few_steps(clips):
    torch.manual_seed(0)
    config = MVAEConfig(steps=40, lr=3e-3, teacher_fraction=1.0, **{**TINY_MVAE, "checkpoint_every": 100})
    _, history = train_mvae(sequences_from_clips(clips), config, progress=False)
    losses = [h["loss"] for h in history]
    assert np.mean(losses[-5:]) < 0.7 * np.mean(losses[:5])


def test_resumed_mvae_training_restores_step_optimiser_and_continues_identically(tmp_path, clips):
    seqs = sequences_from_clips(clips)
    # autoregressive from the start, so the sampling schedule does not depend on the total steps
    tiny = dict(TINY_MVAE, teacher_fraction=0.0, ramp_fraction=0.0)
    full, _ = train_mvae(seqs, MVAEConfig(steps=6, **tiny), tmp_path / "a.pt", progress=False)
    train_mvae(seqs, MVAEConfig(steps=4, **tiny), tmp_path / "b.pt", progress=False)
    resumed, history = train_mvae(seqs, MVAEConfig(steps=6, **tiny), tmp_path / "b.pt", resume=True, progress=False)
    assert [h["step"] for h in history] == [1, 2, 3, 4, 5, 6]
    state = torch.load(tmp_path / "b.pt", weights_only=True)
    assert state["step"] == 6
    assert all(int(s["step"]) == 6 for s in state["optimiser"]["state"].values())
    for a, b in zip(full.state_dict().values(), resumed.state_dict().values()):
        torch.testing.assert_close(a, b)


def test_embed_cli_writes_eig_with_the_full_graph_features_at_the_selected_edges(
    tmp_path, monkeypatch, clips, tiny_mvae_path
):
    from train.embed import main

    monkeypatch.setenv("BUDDY_WARP_CACHE", str(tmp_path / "cache"))
    clip_path = clips[0].save(tmp_path / "clip.npz")
    main(["--clip", str(clip_path), "--mvae", str(tiny_mvae_path), "--edges", "3", "--quick",
          "--iterations", "3", "--out", str(tmp_path / "run")])
    eig = load_eig(tmp_path / "run" / "eig.npz")
    assert eig.edge_index.shape == (clips[0].num_frames, 3, 2)
    assert np.all(eig.edge_index[:, 0] == 0)
    pos = clips[0].positions.astype(np.float64)
    want = np.empty(eig.features.shape)
    for t in range(eig.num_frames):
        for m, (i, j) in enumerate(eig.edge_index[t]):
            a, b = pos[t, 0, i], pos[t, 1, j]
            want[t, m] = np.concatenate([b - a, (a + b) / 2])
    np.testing.assert_allclose(eig.features, want, atol=1e-5)
    assert (tmp_path / "run" / "selected_edges.png").stat().st_size > 1000


def test_evaluate_cli_scores_every_variant_and_writes_plots(tmp_path, clips, tiny_mvae_path):
    import json

    from train.embed import main

    clip_path = clips[1].save(tmp_path / "clip.npz")
    main(["evaluate", "--clip", str(clip_path), "--mvae", str(tiny_mvae_path), "--quick", "--iterations", "2",
          "--starts", "4", "--frames", "3", "--seeds", "2", "--out", str(tmp_path / "eval")])
    result = json.loads((tmp_path / "eval" / "ablation.json").read_text())
    assert result["seeds"] == [0, 1]
    for name in ("E0", "E1", "E4", "E8", "EF", "ER"):
        assert np.isfinite(result[name]) and result[name] > 0
        assert len(result["curves"][name]) == 3
        assert len(result["per_seed"][name]) == 2 and np.isclose(np.mean(result["per_seed"][name]), result[name])
        assert result["local"][name] > 0 and result["root"][name] >= 0
    assert np.isclose(sum(map(sum, result["regions"]["E4"])), 1.0)
    for png in ("ablation.png", "region_heatmap.png"):
        assert (tmp_path / "eval" / png).stat().st_size > 1000


class _Replay(torch.nn.Module):
    """A stand-in predictor that returns the demonstration's next poses (optionally with the root
    step pushed sideways), to check what the rollout metric measures."""

    def __init__(self, poses: torch.Tensor, starts: np.ndarray, push: float = 0.0):
        super().__init__()
        self.poses, self.starts, self.push, self.frame = poses, torch.as_tensor(starts), push, 0

    def forward(self, pose, graph, generator=None):
        self.frame += 1
        nxt = self.poses[self.starts + self.frame].clone()  # [S, 2, 69] normalised
        nxt[..., 1] += self.push
        return nxt.reshape(pose.shape), None


def test_rollout_metric_is_zero_for_the_demonstration_and_separates_root_drift_from_pose(clips, tiny_mvae_path):
    from buddy_warp.embedding.ablation import rollout_errors
    from buddy_warp.embedding.embed import clip_tensors

    mvae = load_mvae(tiny_mvae_path)
    data = clip_tensors(clips[0], mvae)
    starts = np.array([0, 5, 17, 40])
    exact = rollout_errors(_Replay(data.poses, starts), mvae, data, starts, frames=12)
    for key in ("world", "local", "root"):
        assert exact[key].shape == (4, 12) and np.abs(exact[key]).max() < 1e-8
    # a constant sideways root step: the root error grows with the frame, the body pose is unchanged
    drift = rollout_errors(_Replay(data.poses, starts, push=0.5), mvae, data, starts, frames=12)
    assert np.abs(drift["local"]).max() < 1e-8
    assert np.all(np.diff(drift["root"].mean(0)) > 0) and drift["world"].mean() > 0


def test_graph_normaliser_gives_unit_scale_features_and_same_affine_map_for_every_edge(clips, tiny_mvae_path):
    from buddy_warp.embedding.embed import clip_tensors

    mvae = load_mvae(tiny_mvae_path)
    data = clip_tensors(clips[0], mvae)
    graph = character_frame_graph(data.positions, data.root_xy, data.yaw)
    predictor = InteractionPredictor(GraphVariant("EF", "full", NUM_EDGES), mvae.decoder, mvae.config.latent, 16, 8)
    predictor.fit_graph_normaliser(graph)
    unit = ((graph - predictor.graph_mean) / predictor.graph_std).reshape(-1, 6)
    np.testing.assert_allclose(unit.mean(0).numpy(), 0.0, atol=1e-4)
    np.testing.assert_allclose(unit.std(0).numpy(), 1.0, atol=1e-4)
    assert predictor.graph_mean.shape == (6,) and torch.all(predictor.graph_std > 0)


@pytest.mark.parametrize(
    "args, message",
    [
        (["train.embed", "--scene", "no_such_scene", "--out", "unused"], "no_such_scene"),
        (["train.embed", "--edges", "0", "--out", "unused"], "--edges"),
        (["train.mvae", "--steps", "0", "--out", "unused"], "--steps"),
        (["train.mvae", "--ship", "--quick"], "--ship"),
        (["train.embed", "evaluate", "--fixed-edges", "r_wrist-r_hand", "--out", "unused"], "'r_hand' is not a joint"),
        (["train.embed", "evaluate", "--fixed-edges", "pelvis-pelvis", "--out", "unused"], "given twice"),
    ],
)
def test_bad_input_gives_one_line_and_exit_2(tmp_path, args, message):
    run = subprocess.run([sys.executable, "-m", *args], cwd=REPO, capture_output=True, text=True, timeout=120)
    assert run.returncode == 2
    lines = run.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error:") and message in lines[0]
    assert not (REPO / "unused").exists()


def _two_people_far_apart(frames: int) -> np.ndarray:
    """Character 1's joints at x = -5, character 2's at x = +5 (no joint near the partner): [T, 2, 22, 3]."""
    pos = np.zeros((frames, 2, 22, 3))
    pos[:, 0, :, 0], pos[:, 1, :, 0] = -5.0, 5.0
    return pos


def test_contact_coverage_counts_frames_with_an_edge_at_the_touching_joints_or_their_neighbours():
    from buddy_warp.embedding.contact import contact_coverage, reach_coverage
    from buddy_warp.skeleton import JOINT_INDEX as J

    pos = _two_people_far_apart(4)
    pos[:3, 0, J["r_wrist"]] = [0.0, 0.0, 1.0]
    pos[:3, 1, J["r_wrist"]] = [0.05, 0.0, 1.0]  # the right hands touch in frames 0-2
    edges = np.zeros((4, 2, 2), dtype=np.int32)  # edge 0 the root edge
    edges[0, 1] = J["r_wrist"], J["r_wrist"]  # the touching pair
    edges[1, 1] = J["r_elbow"], J["r_wrist"]  # the parent of a touching joint
    edges[2, 1] = J["l_foot"], J["r_wrist"]  # far from the contact on character 1's side
    edges[3, 1] = J["r_wrist"], J["r_wrist"]  # no contact in frame 3
    with_neighbours = contact_coverage(pos, edges)
    assert (with_neighbours.asked, with_neighbours.covered) == (3, 2)
    exact = contact_coverage(pos, edges, joints=("l_wrist", "r_wrist"), neighbours=False)
    assert (exact.asked, exact.covered) == (3, 1) and exact.fraction == pytest.approx(1 / 3)
    # both right wrists are near the partner in frames 0-2 (6 cases); an edge ends on character 1's
    # in frame 0 only, on character 2's in frames 0, 1 and 2
    reach = reach_coverage(pos, edges, radius=0.25)
    assert (reach.asked, reach.covered) == (6, 4)
    assert np.isnan(contact_coverage(_two_people_far_apart(2), edges[:2]).fraction)


def test_learned_heads_pick_only_the_edge_from_the_nearest_own_vertex_to_each_partner_vertex():
    from buddy_warp.embedding.selector import nearest_edges

    rng = np.random.default_rng(0)
    own, partner = rng.normal(size=(5, 22, 3)), rng.normal(size=(5, 22, 3))
    rel = partner[:, None] - own[:, :, None]  # [5, own i, partner j, 3]
    graph = torch.as_tensor(np.concatenate([rel, rel], -1).reshape(5, NUM_EDGES, 6), dtype=torch.float32)
    allowed = nearest_edges(graph).numpy()
    want = np.zeros((5, NUM_EDGES), dtype=bool)
    nearest = np.linalg.norm(rel, axis=-1).argmin(1)  # [5, partner j]
    for n in range(5):
        want[n, nearest[n] * 22 + np.arange(22)] = True
    np.testing.assert_array_equal(allowed, want)
    selector = EdgeSelector(heads=4, hidden=16, key_dim=8).eval()
    _, selection = selector(torch.randn(5, 69), torch.randn(5, NUM_EDGES, 7), candidates=torch.as_tensor(allowed))
    picked = selection.index[:, 1:].numpy()
    assert np.all(allowed[np.arange(5)[:, None], picked])


def test_fixed_variant_feeds_the_graph_encoder_the_given_edges(tiny_mvae_path):
    mvae = load_mvae(tiny_mvae_path)
    predictor = InteractionPredictor(GraphVariant("wrists", "fixed", 2, (0, 21 * 22 + 21)), mvae.decoder,
                                     mvae.config.latent, hidden=16, key_dim=8)
    graph = torch.randn(3, NUM_EDGES, 6)
    seen = []
    predictor.graph_encoder.register_forward_hook(lambda module, inputs, output: seen.append(inputs[0]))
    predictor(torch.randn(3, 69), graph)
    np.testing.assert_array_equal(seen[0][:, -12:].numpy(), graph[:, [0, 21 * 22 + 21]].reshape(3, 12).numpy())


def test_forced_edge_probe_scores_the_root_edge_alone_and_with_each_named_edge(tmp_path, clips, tiny_mvae_path):
    import json

    from buddy_warp.embedding.selector import forced_edge_variants
    from buddy_warp.skeleton import JOINT_INDEX
    from train.embed import main

    clip_path = clips[1].save(tmp_path / "clip.npz")
    main(["evaluate", "--clip", str(clip_path), "--mvae", str(tiny_mvae_path), "--quick", "--iterations", "2",
          "--starts", "4", "--frames", "3", "--seeds", "1", "--fixed-edges", "pelvis-r_wrist,l_elbow-r_wrist",
          "--out", str(tmp_path / "probe")])
    result = json.loads((tmp_path / "probe" / "ablation.json").read_text())
    names = ["pelvis-pelvis", "pelvis-pelvis+pelvis-r_wrist", "pelvis-pelvis+l_elbow-r_wrist"]
    assert all(np.isfinite(result[n]) and result[n] > 0 for n in names)
    assert "E4" not in result
    variants = forced_edge_variants(["pelvis-r_wrist", "l_elbow-r_wrist"])
    assert [v.name for v in variants] == names
    assert [v.fixed for v in variants] == [(0,), (0, JOINT_INDEX["r_wrist"]),
                                           (0, JOINT_INDEX["l_elbow"] * 22 + JOINT_INDEX["r_wrist"])]


def test_ablation_gives_the_same_numbers_in_worker_processes(clips, tiny_mvae_path):
    from buddy_warp.embedding.ablation import AblationConfig, run_ablation
    from buddy_warp.embedding.embed import EmbedConfig

    mvae = load_mvae(tiny_mvae_path)
    config = EmbedConfig(iterations=3, batch=8, horizon=2, hidden=16, key_dim=8, world_weight=0.0)
    variants = (GraphVariant("E1", "learned", 1), GraphVariant("E3", "learned", 3))
    runs = [run_ablation(clips[0], mvae, config, AblationConfig(starts=4, frames=3, seeds=2), variants,
                         progress=False, workers=w) for w in (1, 2)]
    assert runs[0]["per_seed"] == runs[1]["per_seed"] and runs[0]["regions"] == runs[1]["regions"]


def test_region_heat_map_counts_every_edge_by_the_two_characters_regions_and_pools_both_orders():
    from buddy_warp.embedding.ablation import edge_region_counts
    from buddy_warp.embedding.report import region_pairs
    from buddy_warp.skeleton import JOINT_INDEX as J

    edges = np.array([[[J["pelvis"], J["pelvis"]], [J["spine1"], J["r_wrist"]]],
                      [[J["r_wrist"], J["spine2"]], [J["l_foot"], J["l_wrist"]]]])
    counts = edge_region_counts(edges)  # rows and columns: root, upper, lower, arms
    want = np.zeros((4, 4))
    want[0, 0] = want[0, 3] = want[3, 0] = want[2, 3] = 1.0
    np.testing.assert_array_equal(counts, want)
    pairs = dict(region_pairs(counts))
    assert pairs["root-arms"] == 0.5 and pairs["root-root"] == 0.25 and pairs["lower-arms"] == 0.25
    assert region_pairs(counts)[0][0] == "root-arms"
