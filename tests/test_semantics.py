"""The semantic measures on synthetic pairs whose answers are known by construction: a copy of the
demonstration scores perfectly, a frozen pair never touches, a delayed copy reports its delay, a
copy at another size scores like the copy, and partial contact, distance, sweep and falls come out
as counted by hand."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from buddy_warp.errors import BuddyError
from buddy_warp.semantics import (
    PairMotion,
    agent_motion,
    aggregate,
    best_lag,
    contact_gap,
    contact_height,
    demonstration_motion,
    graph_edges,
    interaction_measures,
)
from buddy_warp.skeleton import JOINT_INDEX, rest_positions

T, FPS = 120, 30.0
HOLD = slice(40, 80)  # the demonstrators hold hands in these frames
L_WRIST, R_WRIST = JOINT_INDEX["l_wrist"], JOINT_INDEX["r_wrist"]
EDGES = np.array([(0, 0), (L_WRIST, R_WRIST), (15, 15), (20, 20)])
SWEEP = 3.0 * np.pi  # the demonstrators circle one and a half turns around each other


def bearing(t: np.ndarray) -> np.ndarray:
    """Bearing of person 1 from person 0: uneven speed, so no two moments look alike."""
    s = t / (T - 1)
    return SWEEP * (s + 0.15 * np.sin(2 * np.pi * s) / (2 * np.pi))


def separation(t: np.ndarray) -> np.ndarray:
    """Root distance (m): a chirp, so the edge lengths align at one lag only."""
    s = t / (T - 1)
    return 1.0 + 0.3 * np.sin(7.0 * s**2)


def posed(heading: float, root_xy: np.ndarray) -> np.ndarray:
    """The SMPL rest T-pose [22, 3] turned to ``heading`` and standing at ``root_xy``."""
    c, s = math.cos(heading), math.sin(heading)
    p = rest_positions()
    xy = p[:, :2] @ np.array([[c, s], [-s, c]])
    return np.concatenate([xy + root_xy, p[:, 2:]], axis=1)


def hold_hands(positions: np.ndarray, frames) -> None:
    """Person 0's left wrist and person 1's right wrist meet at the middle of their roots."""
    for t in np.arange(T)[frames]:
        middle = 0.5 * (positions[t, 0, 0] + positions[t, 1, 0])
        middle[2] = 1.1
        positions[t, 0, L_WRIST] = middle
        positions[t, 1, R_WRIST] = middle


@pytest.fixture(scope="module")
def demo_positions() -> np.ndarray:
    t = np.arange(T, dtype=np.float64)
    phi, r = bearing(t), separation(t)
    p = np.zeros((T, 2, 22, 3))
    for f in range(T):
        u = np.array([math.cos(phi[f]), math.sin(phi[f])])
        p[f, 0] = posed(phi[f], -0.5 * r[f] * u)  # facing each other
        p[f, 1] = posed(phi[f] + np.pi, 0.5 * r[f] * u)
    hold_hands(p, HOLD)
    return p


@pytest.fixture(scope="module")
def demo(demo_positions) -> PairMotion:
    return demonstration_motion(demo_positions)


def with_vertices(motion: PairMotion, vertices: np.ndarray, **changes) -> PairMotion:
    return replace(motion, vertices=vertices, **changes)


def measures(demo: PairMotion, agents: PairMotion) -> dict:
    return interaction_measures(demo, agents, EDGES, FPS)


def test_demonstration_motion_reads_size_heading_and_posture_of_the_demonstrators(demo):
    np.testing.assert_allclose(demo.lengths, [0.95, 0.95], atol=1e-9)  # rest bones, the rest pelvis height
    phi = bearing(np.arange(T, dtype=np.float64))
    wrapped = lambda a: (a + np.pi) % (2 * np.pi) - np.pi  # noqa: E731
    np.testing.assert_allclose(wrapped(demo.heading[:, 0] - phi), 0.0, atol=1e-9)
    np.testing.assert_allclose(wrapped(demo.heading[:, 1] - phi - np.pi), 0.0, atol=1e-9)
    trunk = rest_positions()[JOINT_INDEX["neck"]] - rest_positions()[0]
    np.testing.assert_allclose(demo.root_up, trunk[2] / np.linalg.norm(trunk))  # the rest trunk leans a little
    np.testing.assert_allclose(demo.fall_height, 0.55 * 0.95)


def test_a_pair_that_copies_the_demonstration_scores_perfectly(demo):
    m = measures(demo, demo)
    assert m["contact_recall"] == 1.0 and m["false_contact"] == 0.0
    assert m["contact_fraction"] == pytest.approx(40 / T) and m["contact_height"] == pytest.approx(1.1)
    for key in ("distance_error_mean", "distance_error_max", "heading_error_max", "bearing_error_mean"):
        assert m[key] == pytest.approx(0.0, abs=1e-9), key
    assert m["lag_frames"] == 0 and m["correlation"] == pytest.approx(1.0) and m["concordance"] == pytest.approx(1.0)
    assert m["swept_angle"] == pytest.approx(SWEEP) and m["swept_angle_demo"] == pytest.approx(SWEEP)
    assert m["fell"] is False and m["fall_frame"] is None and m["upright_fraction"] == 1.0


def test_a_frozen_pair_never_touches(demo):
    frozen = np.broadcast_to(demo.vertices[:1], demo.vertices.shape)
    m = measures(demo, with_vertices(demo, frozen, heading=np.broadcast_to(demo.heading[:1], (T, 2))))
    assert m["contact_recall"] == 0.0 and m["contact_fraction"] == 0.0 and m["false_contact"] is None
    assert m["contact_height"] is None
    assert m["swept_angle"] == 0.0 and m["correlation"] == 0.0 and m["concordance"] == pytest.approx(0.0, abs=1e-12)


@pytest.mark.parametrize("delay", [6, -4])
def test_a_delayed_copy_reports_its_delay(demo, delay):
    src = np.clip(np.arange(T) - delay, 0, T - 1)
    m = measures(demo, with_vertices(demo, demo.vertices[src], heading=demo.heading[src]))
    assert m["lag_frames"] == delay and m["lag_s"] == pytest.approx(delay / FPS)
    assert m["correlation"] == pytest.approx(1.0) and m["concordance"] == pytest.approx(1.0)
    assert m["correlation_at_zero"] < 0.99


def test_a_delayed_motion_at_half_the_amplitude_correlates_fully_but_concords_less():
    t = np.arange(200, dtype=np.float64)
    reference = np.stack([np.sin(0.002 * t**2), 2.0 + np.cos(0.05 * t)], axis=1)  # [T, 2 edges]
    signal = 3.0 + 0.5 * reference[np.clip(t.astype(int) - 5, 0, None)]  # late by 5 frames, half the swing
    lag, correlation, concordance = best_lag(reference, signal, np.ones(200, dtype=bool), 20, 100)
    assert lag == 5 and correlation == pytest.approx(1.0)
    assert concordance == pytest.approx(2 * 0.5 / (1 + 0.25))  # 2 cov / (var_s + var_r) with s = r / 2


def test_a_copy_at_another_size_scores_like_the_copy(demo):
    s = 0.4  # e.g. a small robot pair: every length, the fall height and L scale alike
    small = with_vertices(
        demo, demo.vertices * s, lengths=demo.lengths * s, root_height=demo.root_height * s, fall_height=demo.fall_height * s
    )
    copy, scaled = measures(demo, demo), measures(demo, small)
    assert copy.keys() == scaled.keys()
    for key, value in copy.items():
        in_metres = key in ("contact_height", "contact_gap", "contact_distance")
        value = value * s if in_metres and value is not None else value
        assert scaled[key] == (value if value is None or isinstance(value, bool) else pytest.approx(value, abs=1e-9)), key


def test_partial_contact_counts_missed_and_false_frames(demo, demo_positions):
    agents = demo_positions.copy()
    agents[60:80] = demo_positions[0]  # the agents let go after 20 of the 40 held frames...
    hold_hands(agents, slice(90, 100))  # ...and join hands for 10 frames where the demonstrators do not
    m = measures(demo, with_vertices(demo, agents))
    assert m["contact_recall"] == pytest.approx(20 / 40)
    assert m["false_contact"] == pytest.approx(10 / 30)
    assert m["contact_fraction"] == pytest.approx(30 / T)


def test_contact_height_is_the_mean_height_of_the_closest_meeting_hands(demo, demo_positions):
    agents = demo_positions.copy()
    t = np.arange(T)
    rise = 0.8 + 0.005 * (t - 40)  # the hands meet a little higher each frame
    for f in t[HOLD]:
        agents[f, 0, L_WRIST] = agents[f, 1, R_WRIST] + np.array([0.03, 0.0, 0.0])
        agents[f, 0, L_WRIST, 2] = agents[f, 1, R_WRIST, 2] = rise[f]
        if f < 50:  # the other two hands touch too, further apart and lower: the closest pair counts
            agents[f, 0, R_WRIST] = agents[f, 1, L_WRIST] + np.array([0.0, 0.08, 0.0])
            agents[f, 0, R_WRIST, 2] = agents[f, 1, L_WRIST, 2] = 0.3
    valid = t < 70
    # the reference: every pair of hands compared by hand, frame by frame
    heights = []
    for f in t[valid]:
        pairs = [(np.linalg.norm(agents[f, 0, i] - agents[f, 1, j]), 0.5 * (agents[f, 0, i, 2] + agents[f, 1, j, 2]))
                 for i in (L_WRIST, R_WRIST) for j in (L_WRIST, R_WRIST)]  # fmt: skip
        d, z = min(pairs)
        if d < 0.10 * demo.lengths.mean() / 0.95:  # the contact radius at the SMPL rest size of 0.95 m
            heights.append(z)
    assert len(heights) == 30
    motion = with_vertices(demo, agents, valid=valid)
    assert contact_height(motion) == pytest.approx(np.mean(heights))
    assert measures(demo, motion)["contact_height"] == pytest.approx(np.mean(heights))
    assert contact_height(motion, valid=t >= 90) is None  # they never meet there


def test_contact_gap_is_the_median_distance_of_the_demonstrated_touching_pair(demo, demo_positions):
    rng = np.random.default_rng(3)
    agents = demo_positions.copy()
    gaps = rng.uniform(0.0, 0.5, T)
    for f in np.arange(T)[HOLD]:  # the agents' hands apart by a random gap where the demonstrators' meet
        direction = rng.normal(size=3)
        agents[f, 0, L_WRIST] = agents[f, 1, R_WRIST] + gaps[f] * direction / np.linalg.norm(direction)
    valid = np.arange(T) < 70
    m = measures(demo, with_vertices(demo, agents, valid=valid))
    # the reference: the demonstration touches at this one pair of hands only, its other end effectors far apart
    assert m["contact_gap"] == pytest.approx(np.median(gaps[40:70]))
    assert m["contact_distance"] == pytest.approx(0.10)  # two adults at the SMPL rest size
    assert measures(demo, demo)["contact_gap"] < 0.10  # the demonstration itself touches
    frozen = np.broadcast_to(demo.vertices[:1], demo.vertices.shape)
    far = np.linalg.norm(frozen[HOLD, 0, L_WRIST] - frozen[HOLD, 1, R_WRIST], axis=-1)
    assert contact_gap(demo, with_vertices(demo, frozen)) == pytest.approx(np.median(far))
    assert contact_gap(demo, with_vertices(demo, agents, valid=np.arange(T) >= 80)) is None  # no valid contact frame


def test_root_distance_error_is_in_body_lengths(demo):
    v = demo.vertices.copy()
    d = v[:, 1, 0, :2] - v[:, 0, 0, :2]
    v[:, 1] += np.concatenate([0.095 * d / np.linalg.norm(d, axis=-1, keepdims=True), np.zeros((T, 1))], -1)[:, None]
    m = measures(demo, with_vertices(demo, v))
    assert m["distance_error_mean"] == pytest.approx(0.1) and m["distance_error_max"] == pytest.approx(0.1)
    assert m["swept_angle"] == pytest.approx(SWEEP) and m["heading_error_max"] == pytest.approx(0.0, abs=1e-9)


def test_a_pair_that_stands_still_facing_away_sweeps_nothing_and_has_half_a_turn_heading_error(demo):
    v = np.broadcast_to(demo.vertices[:1], demo.vertices.shape)
    heading = np.broadcast_to(demo.heading[:1] + np.array([0.0, np.pi]), (T, 2))
    m = measures(demo, with_vertices(demo, v, heading=heading))
    assert m["swept_angle"] == 0.0 and m["swept_angle_demo"] == pytest.approx(SWEEP)
    assert m["heading_error_mean"] == pytest.approx(np.pi)


def test_a_fall_ends_the_motion_and_counts_as_missed_contact(demo):
    valid = np.arange(T) < 70
    up = demo.root_up.copy()
    up[10:20, 1] = math.cos(math.radians(60))  # agent 1 leans far for 10 frames but does not fall
    m = measures(demo, with_vertices(demo, demo.vertices, valid=valid, root_up=up))
    assert m["fell"] is True and m["fall_frame"] == 70
    assert m["upright_fraction"] == pytest.approx((2 * 70 - 10) / (2 * T))
    assert m["contact_recall"] == pytest.approx(30 / 40) and m["valid_fraction"] == pytest.approx(70 / T)
    low = demo.root_height.copy()
    low[50:, 0] = 0.3  # agent 0's root drops below its fall height at frame 50
    assert measures(demo, with_vertices(demo, demo.vertices, root_height=low))["fall_frame"] == 50


def test_agent_motion_reads_heading_height_and_tilt_from_the_root_transform():
    yaw = np.linspace(0.0, 2.0, 5)
    tilt = 0.5  # rad about x, after the yaw
    q_yaw = np.stack([np.zeros(5), np.zeros(5), np.sin(yaw / 2), np.cos(yaw / 2)], -1)
    qx = np.array([math.sin(tilt / 2), 0.0, 0.0, math.cos(tilt / 2)])
    x1, y1, z1, w1 = q_yaw.T  # q_yaw * qx
    x2, y2, z2, w2 = qx
    q = np.stack([w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2, w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
                  w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2, w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2], -1)  # fmt: skip
    root_q = np.zeros((5, 2, 7))
    root_q[:, 0, 2], root_q[:, 1, 2] = 0.8, 0.1
    root_q[:, 0, 3:], root_q[:, 1, 3:] = q_yaw, q
    m = agent_motion(np.zeros((5, 2, 22, 3)), root_q, (0.9, 0.5), (0.4, 0.02), neutral_yaw=(0.0, 0.25))
    np.testing.assert_allclose(m.heading[:, 0], yaw, atol=1e-9)
    np.testing.assert_allclose(m.heading[:, 1], yaw - 0.25, atol=1e-9)
    np.testing.assert_allclose(m.root_up, [[1.0, math.cos(tilt)]] * 5, atol=1e-9)
    np.testing.assert_allclose(m.root_height, [[0.8, 0.1]] * 5)


def test_graph_edges_lists_each_edge_the_graph_uses_once():
    ei = np.array([[[0, 0], [20, 21]], [[0, 0], [21, 20]], [[0, 0], [20, 21]]])
    np.testing.assert_array_equal(graph_edges(ei), [[0, 0], [20, 21], [21, 20]])


def test_aggregate_averages_defined_values_and_counts_falls():
    rows = [
        {"contact_recall": 1.0, "fell": False, "fall_frame": None, "lag_s": 0.1},
        {"contact_recall": None, "fell": True, "fall_frame": 12, "lag_s": 0.3},
    ]
    out = aggregate(rows)
    assert out == {"episodes": 2, "contact_recall": 1.0, "fell": 0.5, "lag_s": pytest.approx(0.2)}


def test_mismatched_frame_counts_are_one_clear_error(demo):
    from buddy_warp.errors import BuddyError

    with pytest.raises(BuddyError, match="frames"):
        interaction_measures(demo, demo.frames(0, T - 1), EDGES, FPS)


@pytest.fixture(scope="module")
def short_run(tmp_path_factory):
    """A run folder with an untrained policy on two seconds of the circling scene (the hands join
    a third of the way in), its graph the placeholder graph."""
    import json

    import torch

    scenes = pytest.importorskip("scenes")
    from buddy_warp.clip import InteractionClip
    from buddy_warp.pipeline import make_env, make_policy, placeholder_graph

    clip = scenes.generate("circling", 0)
    short = InteractionClip(clip.positions[70:130], clip.fps, clip.scene, source="circling, frames 70-129")
    eig = placeholder_graph(short)
    run = tmp_path_factory.mktemp("run")
    eig.save(run / "eig.npz")
    agents = ("stretch", "stretch")
    torch.manual_seed(0)
    policy = make_policy(make_env(agents, eig, 1, "cpu", 0), agents)
    torch.save({"policy": policy.state_dict(), "iteration": 1, "total_steps": 0, "elapsed_s": 0.0}, run / "checkpoint.pt")
    (run / "run.json").write_text(json.dumps({"scene": "circling", "agents": list(agents), "eig": "placeholder"}))
    return run


def test_evaluate_run_measures_every_controller_and_the_demonstration_over_the_whole_clip(short_run, tmp_path):
    import json

    from buddy_warp.evaluation import CONTROLLERS, evaluate_run, summary_table

    report = evaluate_run(short_run, episodes=2, json_path=tmp_path / "eval.json")
    # strict JSON: undefined measures are null, never NaN
    written = json.loads((tmp_path / "eval.json").read_text(), parse_constant=lambda c: pytest.fail(f"{c} in JSON"))
    semantic = written["semantic"]
    assert semantic == json.loads(json.dumps(report["semantic"]))
    clip = semantic["whole_clip"]
    assert set(clip) == {*CONTROLLERS, "demonstration"}
    ref = clip["demonstration"]
    assert ref["frames"] == 60 and ref["contact_recall"] == 1.0 and ref["false_contact"] == 0.0
    assert ref["lag_frames"] == 0 and ref["correlation"] == pytest.approx(1.0) and ref["distance_error_max"] == 0.0
    for name in CONTROLLERS:
        assert clip[name]["frames"] == 60 and clip[name]["swept_angle_demo"] == pytest.approx(ref["swept_angle"])
        assert 0.0 <= clip[name]["upright_fraction"] <= 1.0 and 0.0 <= clip[name]["r_ic_mean"] <= 1.0
        assert clip[name]["contact_distance"] == pytest.approx(0.01)  # agents touch by their surfaces
        episodes = semantic["episodes"][name]
        assert episodes["mean"]["episodes"] == len(episodes["episodes"]) >= 2
        for row in episodes["episodes"]:
            assert row["frames"] == 60 - row["start_frame"] - 1 or row["fell"]
    # the zero action's pair stands where it was placed: it neither circles nor holds hands
    assert abs(clip["zero_action"]["swept_angle"]) < 0.05 < abs(ref["swept_angle"])
    assert clip["zero_action"]["contact_recall"] == 0.0
    table = summary_table(report)
    assert "demonstration" in table and "contact" in table and "swept" in table


def test_surfaces_decide_contact_where_a_motion_has_them(demo, demo_positions):
    """Agents whose joints coincide with the demonstrators' but whose end-effector surfaces stay
    apart, except where they are given touching: contact, its gap and the height where the hands
    meet follow the surfaces."""
    rng = np.random.default_rng(5)
    gap = rng.uniform(0.02, 0.4, (T, 5, 5))  # every surface apart...
    ee_l, ee_r = 1, 2  # l_wrist, r_wrist in END_EFFECTORS order
    touching = np.arange(T)[50:70]
    gap[touching, ee_l, ee_r] = rng.uniform(-0.01, 0.0099, touching.size)  # ...but these held hands
    motion = with_vertices(demo, demo_positions, end_effector_gap=gap)
    m = measures(demo, motion)
    assert m["contact_recall"] == pytest.approx(20 / 40)  # of the 40 frames the demonstrators hold hands
    assert m["false_contact"] == 0.0
    assert m["contact_distance"] == pytest.approx(0.01)  # the surfaces' rule, whatever the bodies' size
    assert m["contact_gap"] == pytest.approx(np.median(gap[HOLD, ee_l, ee_r]))
    hands = [(gap[f, i, j], 0.5 * (demo_positions[f, 0, a, 2] + demo_positions[f, 1, b, 2]))
             for f in touching for i, a in ((1, L_WRIST), (2, R_WRIST)) for j, b in ((1, L_WRIST), (2, R_WRIST))
             if gap[f, i, j] == gap[f, 1:3, 1:3].min()]  # fmt: skip
    assert m["contact_height"] == pytest.approx(np.mean([z for _, z in hands]))
    assert motion.frames(50, 60).end_effector_gap.shape == (10, 5, 5)
    with pytest.raises(BuddyError, match="end_effector_gap"):
        with_vertices(demo, demo_positions, end_effector_gap=gap[:, :4])
