"""The interaction environment: standing still, per-world resets, NaN recovery, the reward against an
independent NumPy computation of DESIGN.md's formula, observation shapes and time-outs; its config
(``EnvConfig``) and the baseline controllers (``buddy_warp.baselines``).

One humanoid-pair environment of 4 worlds is built for the whole session (model building and the
solver's kernels compile once), plus one small mixed pair (humanoid with Stretch).
"""

from __future__ import annotations

import kernel_references as ref_impl
import numpy as np
import pytest
import torch

from buddy_warp import baselines, skeleton
from buddy_warp import env as env_module
from buddy_warp.clip import InteractionClip
from buddy_warp.eig import EmbeddedGraph
from buddy_warp.embodiments import correspond
from buddy_warp.env import EnvConfig, InteractionEnv, RegulariserWeights, ResetNoise
from buddy_warp.errors import BuddyError
from buddy_warp.retarget import CLEARANCE, human_morphology_length
from kernels.rewards import RewardWeights

WORLDS = 4
FPS = 30.0
FRAMES = 90  # 3 s
EPISODE_SECONDS = 1.0  # 60 policy steps, shorter than any clip remainder a reset can draw
SHORT = EnvConfig(episode_seconds=EPISODE_SECONDS)


def facing_pair_graph(frames: int = FRAMES) -> EmbeddedGraph:
    """Two adults in the rest pose facing each other 1.2 m apart, one waving a hand; 4 edges."""
    rest = skeleton.rest_positions()
    facing = rest * np.array([-1.0, -1.0, 1.0]) + np.array([1.2, 0.0, 0.0])  # turned 180 degrees about z
    positions = np.stack([np.broadcast_to(rest, (frames, 22, 3)), np.broadcast_to(facing, (frames, 22, 3))], axis=1).copy()
    t = np.arange(frames) / FPS
    positions[:, 0, skeleton.JOINT_INDEX["r_wrist"], 0] += 0.1 * np.sin(2.0 * t)
    clip = InteractionClip(positions.astype(np.float32), FPS, "facing")
    j = skeleton.JOINT_INDEX
    edges = np.array([(0, 0), (j["r_wrist"], j["r_wrist"]), (j["l_wrist"], j["l_wrist"]), (j["head"], j["head"])], np.int32)
    return EmbeddedGraph.from_edges(clip, np.broadcast_to(edges, (frames, 4, 2)).copy())


@pytest.fixture(scope="session")
def env() -> InteractionEnv:
    torch.set_num_threads(1)
    return InteractionEnv(("humanoid", "humanoid"), facing_pair_graph(), WORLDS, "cpu", seed=0, config=SHORT)


@pytest.fixture(scope="session")
def mixed_env() -> InteractionEnv:
    return InteractionEnv(("humanoid", "stretch"), facing_pair_graph(), 2, "cpu", seed=1, config=SHORT)


def zero_actions(env: InteractionEnv) -> list[torch.Tensor]:
    return [torch.zeros(env.num_worlds, n) for n in env.action_dims]


def root_heights(env: InteractionEnv) -> np.ndarray:
    """[W, 2] root body height of each agent."""
    return np.stack([env.body_q[:, s.root_body, 2].numpy() for s in env.slots], axis=1)


def test_zero_actions_keep_both_humanoids_standing_for_one_and_a_half_seconds(env):
    env.reset()
    neutral = np.array([s.embodiment.neutral_root_height for s in env.slots])
    for _ in range(90):
        _, reward, _, info = env.step(zero_actions(env))
        assert not info["terminated"].any()
        assert torch.isfinite(reward).all()
    heights = root_heights(env)
    assert np.all(np.abs(heights - neutral) < 0.1 * neutral), heights
    assert (info["tilt"] < 0.05).all(), info["tilt"]


def test_zero_actions_keep_a_humanoid_and_a_stretch_upright(mixed_env):
    mixed_env.reset()
    neutral = np.array([s.embodiment.neutral_root_height for s in mixed_env.slots])
    for _ in range(60):
        obs, _, _, info = mixed_env.step(zero_actions(mixed_env))
        assert not info["terminated"].any()
    assert np.all(np.abs(root_heights(mixed_env) - neutral) < 0.1 * neutral)
    assert [o.shape[1] for o in obs["agent"]] == list(mixed_env.obs_dims)
    assert all(torch.isfinite(o).all() for o in obs["agent"])


def test_reset_places_agents_at_the_demonstrators_pelvis_facing_their_heading(env):
    env.reset()
    positions = env.eig.clip.positions
    start = env.start_frame.numpy()
    for a, slot in enumerate(env.slots):
        pelvis = positions[start, a, skeleton.JOINT_INDEX["pelvis"], :2]
        root = env.body_q[:, slot.root_body, :2].numpy()
        assert np.all(np.linalg.norm(root - pelvis, axis=1) < 0.1)
        quat = env.body_q[:, slot.root_body, 3:7].numpy().astype(np.float64)
        x, y, z, w = quat.T
        forward_x, forward_y = 1 - 2 * (y * y + z * z), 2 * (x * y + w * z)  # body x axis in the world
        expected = 0.0 if a == 0 else np.pi  # demonstrator 0 faces +x, demonstrator 1 faces -x
        heading_error = np.angle(np.exp(1j * (np.arctan2(forward_y, forward_x) - expected)))
        assert np.all(np.abs(heading_error) < 0.15)


def test_reset_scales_a_smaller_body_to_the_normalised_spacing(mixed_env):
    mixed_env.reset()
    positions = mixed_env.eig.clip.positions
    start = mixed_env.start_frame.numpy()
    for a, slot in enumerate(mixed_env.slots):
        scale = slot.embodiment.morphology_length / human_morphology_length(positions[:, a])
        pelvis = positions[start, a, skeleton.JOINT_INDEX["pelvis"], :2] * scale
        root = mixed_env.body_q[:, slot.root_body, :2].numpy()
        assert np.all(np.linalg.norm(root - pelvis, axis=1) < 0.05), (a, root, pelvis)
    assert mixed_env.align_scale[1] < 0.8  # the Stretch (L 0.695 m) stands nearer the origin


def test_a_go2ar_pair_starts_apart_where_the_scaled_spacing_would_put_it_inside_itself():
    """The facing adults stand 1.2 m apart: scaled to the go2ar's L, 0.36 m, for bodies whose trunks
    reach 0.34 m ahead of their roots and whose arms, held forward at one height, reach farther. The
    reset parts them until the grippers are the clearance apart, and the pair then stands still
    instead of being thrown apart by the overlap. The reward's root edge asks for the spacing their
    bodies can stand at, arms swung aside."""
    pair = InteractionEnv(("go2ar", "go2ar"), facing_pair_graph(), 2, "cpu", seed=0, config=SHORT)
    pair.reset_to(0)
    roots = [pair.body_q[:, s.root_body, :2].numpy().astype(np.float64) for s in pair.slots]
    front = pair.embodiments[0].neutral.footprint[:, 0].max()
    reach = pair.embodiments[0].neutral.shape_outlines[..., 0].max()
    assert reach > front + 0.15
    spacing = np.linalg.norm(roots[1] - roots[0], axis=-1)
    np.testing.assert_allclose(spacing, 2 * reach + CLEARANCE, atol=2e-3)
    middle = 0.5 * (roots[0] + roots[1])
    scaled_middle = 0.5 * 1.2 * np.array([pair.align_scale[1], 0.0])  # the scaled pelvises' midpoint
    np.testing.assert_allclose(middle, np.broadcast_to(scaled_middle, middle.shape), atol=2e-3)
    for _ in range(10):
        pair.step(zero_actions(pair))
    speed = [pair.joint_qd[:, s.dof_offset : s.dof_offset + 2].norm(dim=-1) for s in pair.slots]  # root planar velocity
    assert float(torch.stack(speed).max()) < 0.5, speed
    # the reward's root edge asks for that spacing, in normalised units, not for the unreachable one;
    # its other features and every other edge stay as demonstrated
    L_ref, L_sim = float(pair.L_ref[0]), float(pair.L_sim[0])
    ref = pair.ref_features.numpy()
    np.testing.assert_allclose(np.linalg.norm(ref[:, 0, :2], axis=-1) / L_ref, (2 * front + CLEARANCE) / L_sim, rtol=1e-5)
    original = pair.eig.features
    np.testing.assert_array_equal(ref[:, 0, 2:], original[:, 0, 2:])
    np.testing.assert_array_equal(ref[:, 1:], original[:, 1:])
    assert np.all(ref[:, 0, 0] * original[:, 0, 0] > 0) and np.allclose(ref[:, 0, 1], 0, atol=1e-6)


def test_the_reference_root_edge_is_the_demonstrations_where_the_pair_can_stand_it(env, mixed_env):
    for e in (env, mixed_env):
        assert torch.all(e.root_edge_stretch == 1.0)
        np.testing.assert_array_equal(e.ref_features.numpy(), e.eig.features)


def test_root_vertex_stands_at_the_morphology_length_for_every_body():
    from buddy_warp.embodiments import EMBODIMENT_NAMES, get_embodiment

    for name in EMBODIMENT_NAMES:
        e = get_embodiment(name)
        root = e.neutral.vertex_positions[e.root_vertex]
        assert root[2] == pytest.approx(e.morphology_length), name
    # and so a pair of Stretch robots standing at the scaled demonstrators' spacing matches the
    # standing demonstrators' normalised root-edge height (d_cp of the root edge ~ 0)
    stretch = get_embodiment("stretch")
    assert stretch.morphology_length == pytest.approx(0.695, abs=0.005)


def test_stagger_episodes_spreads_the_first_time_outs(env):
    env.reset()
    env.stagger_episodes()
    lengths = env.episode_length.clone()
    assert (lengths >= 1).all() and (lengths <= env.episode_steps).all() and lengths.unique().numel() > 1
    ended_at = torch.full((env.num_worlds,), -1)
    for t in range(env.episode_steps):
        _, _, done, info = env.step(zero_actions(env))
        ended_at = torch.where(done & (ended_at < 0), torch.full_like(ended_at, t + 1), ended_at)
        if (ended_at > 0).all():
            break
    assert torch.equal(ended_at, lengths)  # each world timed out at its own cut
    env.reset()


def test_reset_with_a_mask_changes_only_the_masked_worlds(env):
    env.reset()
    for _ in range(10):
        env.step(zero_actions(env))
    before_q = env.joint_q.clone()
    before_steps = env.steps.clone()
    mask = torch.tensor([False, True, False, True])
    env.reset(mask)
    after_q = env.joint_q
    assert torch.equal(after_q[~mask], before_q[~mask])
    assert torch.equal(env.steps[~mask], before_steps[~mask])
    assert (env.steps[mask] == 0).all()
    assert not torch.allclose(after_q[mask], before_q[mask])


@pytest.mark.filterwarnings("ignore::buddy_warp.mujoco_c.MujocoWarning")  # the NaN: MuJoCo warns of it
def test_nan_in_one_world_resets_that_world_and_leaves_the_others_as_without_it(env):
    env.reset()
    for _ in range(5):
        env.step(zero_actions(env))
    snapshot = [t.clone() for t in (env.joint_q, env.joint_qd, env.steps, env.start_frame, env.frame)]

    def restore() -> None:
        env.joint_q.copy_(snapshot[0])
        env.joint_qd.copy_(snapshot[1])
        env.steps.copy_(snapshot[2])
        env.start_frame.copy_(snapshot[3])
        env.frame.copy_(snapshot[4])
        env.solver.reset(env.state_0, flags=0)  # the same warm start in both runs

    restore()
    _, _, done_clean, _ = env.step(zero_actions(env))
    clean = env.joint_q.clone()
    restore()
    env.joint_q[1, 10] = float("nan")
    _, reward, done, info = env.step(zero_actions(env))
    assert done[1] and info["terminated"][1] and reward[1] == 0.0
    assert env.steps[1] == 0
    assert torch.isfinite(env.joint_q).all() and torch.isfinite(env.body_q).all()
    others = torch.tensor([0, 2, 3])
    assert not done[others].any() and not done_clean[others].any()
    torch.testing.assert_close(env.joint_q[others], clean[others], atol=1e-5, rtol=0)


def rotate(quat_xyzw: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate v [..., 3] by quaternions [..., 4] (x, y, z, w) through the rotation matrix, float64."""
    x, y, z, w = np.moveaxis(quat_xyzw, -1, 0)
    R = np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )
    return np.einsum("...ij,...j->...i", R, v)


def numpy_interaction_reward(env: InteractionEnv, frame: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """DESIGN.md's reward of every world from the body poses now in the state -> (r [W], terms [W, 4])."""
    body_q = env.body_q.numpy().astype(np.float64)  # [W, B, 7]
    vertices = []
    for slot in env.slots:
        emb = slot.embodiment
        corr = correspond(emb)
        bodies = np.array([slot.body_offset + emb.body_index(body) for body in corr.body])
        offsets = np.asarray(corr.offset, dtype=np.float64)
        pose = body_q[:, bodies]  # [W, 22, 7]
        vertices.append(pose[..., :3] + rotate(pose[..., 3:], offsets))
    L_sim = np.mean([s.embodiment.morphology_length for s in env.slots])
    positions = env.eig.clip.positions.astype(np.float64)
    L_ref = 0.5 * (human_morphology_length(positions[:, 0]) + human_morphology_length(positions[:, 1]))
    wts = env.reward_weights
    rewards, terms = [], []
    for w in range(env.num_worlds):
        edges = env.eig.edge_index[frame[w]]
        ref = env.eig.features[frame[w]].astype(np.float64)
        pa, pb = vertices[0][w, edges[:, 0]], vertices[1][w, edges[:, 1]]
        rel, mid_z = pb - pa, 0.5 * (pa[:, 2] + pb[:, 2])
        ref_length = np.linalg.norm(ref[:, :3], axis=1) / L_ref
        emphasis = 1.0 + wts.w_contact * np.exp(-ref_length / wts.contact_scale)
        d_l = np.sum(emphasis * np.abs(np.linalg.norm(rel, axis=1) / L_sim - ref_length))
        s, r = rel[0, :2], ref[0, :2]
        d_ed = 1.0 - s @ r / (np.linalg.norm(s) * np.linalg.norm(r))
        d_cp = np.sum(np.abs(mid_z / L_sim - ref[:, 5] / L_ref))
        d_far = d_l
        rewards.append(0.9 * np.exp(-wts.w_l * d_l) * np.exp(-wts.w_ed * d_ed) * np.exp(-wts.w_cp * d_cp) + 0.1 * np.exp(-wts.w_far * d_far))
        terms.append([d_l, d_ed, d_cp, d_far])
    return np.array(rewards), np.array(terms)


def test_reward_equals_a_numpy_computation_of_the_design_formula_on_the_state(env):
    env.reset()
    for _ in range(20):
        _, _, done, info = env.step([torch.rand(env.num_worlds, n) * 0.4 - 0.2 for n in env.action_dims])
    assert not done.any()
    expected_r, expected_terms = numpy_interaction_reward(env, info["frame"].numpy())
    np.testing.assert_allclose(info["r_ic"].numpy(), expected_r, rtol=1e-4, atol=1e-5)
    got_terms = np.stack([info[k].numpy() for k in ("d_l", "d_ed", "d_cp", "d_far")], axis=1)
    np.testing.assert_allclose(got_terms, expected_terms, rtol=1e-4, atol=1e-4)
    heights = root_heights(env)
    targets = np.array([s.embodiment.neutral_root_height for s in env.slots])
    np.testing.assert_allclose(info["height_error"].numpy(), heights - targets, atol=1e-5)


def test_observations_have_the_declared_shapes_and_are_finite(env):
    obs = env.reset()
    assert len(obs["agent"]) == 2
    for o, dim in zip(obs["agent"], env.obs_dims):
        assert tuple(o.shape) == (WORLDS, dim) and o.dtype == torch.float32
        assert torch.isfinite(o).all()
    assert tuple(obs["critic"].shape) == (WORLDS, env.critic_obs_dim)
    assert env.action_dims == (63, 63)


def test_the_root_state_columns_hold_what_they_are_named_for(mixed_env):
    from buddy_warp.env import ROOT_HEIGHT, ROOT_LINEAR_VELOCITY, ROOT_X_AXIS, ROOT_Z_AXIS

    obs = mixed_env.reset()
    body_q = mixed_env._views["state_0"][0]
    for a, slot in enumerate(mixed_env.slots):
        own = obs["agent"][a]
        np.testing.assert_allclose(own[:, ROOT_HEIGHT].squeeze(1), body_q[:, slot.root_body, 2], atol=1e-6)
        # standing, in its own heading frame: the body's x axis points ahead, its z axis up
        np.testing.assert_allclose(own[:, ROOT_Z_AXIS][:, 2], 1.0, atol=0.05)
        np.testing.assert_allclose(own[:, ROOT_X_AXIS][:, 1], 0.0, atol=0.05)
        assert torch.isfinite(own[:, ROOT_LINEAR_VELOCITY]).all()


def test_the_observation_matches_a_float64_reference_in_each_agents_heading_frame(mixed_env):
    from buddy_warp.embodiments import ROOT_COORDS
    from buddy_warp.env import ROOT_STATE_PARTS

    env = mixed_env
    env.reset()
    g = torch.Generator().manual_seed(4)
    for _ in range(5):
        env.step([torch.rand(env.num_worlds, n, generator=g) * 2 - 1 for n in env.action_dims])
    obs = env._observe()
    body_q, body_qd, q, qd = (v.double().numpy() for v in env._views["state_0"])
    sim = env._sim_features.double().numpy()  # [W, k, 6], the feature kernel's own tests cover it
    future = np.minimum(env.frame.long().numpy()[:, None] + env._future.numpy(), env.num_frames - 1)
    ref = env.ref_features.double().numpy()[future]  # [W, F, k, 6]
    L_ref, L_sim = env.L_ref.double().numpy(), env.L_sim.double().numpy()
    remaining = 1.0 - env.steps.double().numpy() / env.episode_length.double().numpy()
    roots = [slot.root_body for slot in env.slots]
    rot = [ref_impl.quaternion_matrix(body_q[:, r, 3:7]) for r in roots]
    yaw = [np.arctan2(m[:, 1, 0], m[:, 0, 0]) for m in rot]
    for a, slot in enumerate(env.slots):
        b = 1 - a
        c, s = np.cos(-yaw[a]), np.sin(-yaw[a])
        heading = np.zeros((env.num_worlds, 3, 3))
        heading[:, 0, 0], heading[:, 0, 1], heading[:, 1, 0], heading[:, 1, 1], heading[:, 2, 2] = c, -s, s, c, 1.0

        def local(v, m=heading):  # world vectors [W, ..., 3] into the heading frame
            return np.einsum("wij,w...j->w...i", m, v)

        own = body_q[:, roots[a], :3].copy()
        own[:, 2] = 0.0
        p = {k: v.double().numpy() for k, v in env._per_agent[a].items() if isinstance(v, torch.Tensor)}
        root_state = {
            "height": body_q[:, roots[a], 2:3],
            "x_axis": local(rot[a][:, :, 0]),
            "z_axis": local(rot[a][:, :, 2]),
            "linear_velocity": local(body_qd[:, roots[a], :3]),
            "angular_velocity": local(body_qd[:, roots[a], 3:6]),
        }
        ref_rel = local(ref[..., :3] / L_ref[:, None, None, None])
        ref_mid = local(ref[..., 3:] / L_ref[:, None, None, None] - own[:, None, None] / L_sim[:, None, None, None])
        sim_rel = local(sim[..., :3]) / L_sim[:, None, None]
        sim_mid = local(sim[..., 3:] - own[:, None]) / L_sim[:, None, None]
        expected = np.concatenate(
            [root_state[name] for name, _ in ROOT_STATE_PARTS]
            + [
                (q[:, slot.joint_coords] - p["neutral_q"][ROOT_COORDS:]) * p["position"],
                qd[:, slot.joint_dofs],
                local(body_q[:, roots[b], :3] - own),
                np.stack([np.cos(yaw[b] - yaw[a]), np.sin(yaw[b] - yaw[a])], 1),
                local(body_qd[:, roots[b], :3]),
                np.concatenate([ref_rel, ref_mid], -1).reshape(env.num_worlds, -1),
                np.concatenate([sim_rel, sim_mid], -1).reshape(env.num_worlds, -1),
                remaining[:, None],
            ],
            axis=1,
        )
        np.testing.assert_allclose(obs["agent"][a].numpy(), expected, rtol=1e-5, atol=2e-5)
    np.testing.assert_array_equal(obs["critic"].numpy(), torch.cat(obs["agent"], 1).numpy())


def test_done_at_the_episode_length_is_a_time_out_not_a_termination(env):
    env.reset()
    steps = int(round(EPISODE_SECONDS * 60))
    for i in range(1, steps + 1):
        _, _, done, info = env.step(zero_actions(env))
        if i < steps:
            assert not done.any()
    assert done.all() and info["time_out"].all() and not info["terminated"].any()
    assert (env.steps == 0).all()


def test_playing_the_neutral_trajectory_keeps_both_standing_and_reports_the_step_rewards(env):
    frames = env.num_frames
    neutral = []
    for a, slot in enumerate(env.slots):
        q = np.tile(slot.embodiment.neutral_joint_q.astype(np.float32), (frames, 1))
        pelvis = env.eig.clip.positions[:, a, skeleton.JOINT_INDEX["pelvis"]]
        q[:, :2] = pelvis[:, :2]
        if a == 1:  # demonstrator 1 faces -x: yaw by pi is the quaternion (0, 0, 1, 0)
            q[:, 3:7] = [0.0, 0.0, 1.0, 0.0]
        neutral.append(q)
    played = baselines.play_trajectories(env, (neutral[0], neutral[1]), start_frame=0)
    steps = int(round(EPISODE_SECONDS * 60))
    assert tuple(played["r_ic"].shape) == (steps, WORLDS)
    assert played["alive"].all()
    assert (played["frame"][1:] >= played["frame"][:-1]).all() and int(played["frame"][-1]) == steps // 2
    assert (played["r_ic"] > 0.3).all()  # standing where the demonstrators stand matches the root edge


WARP = EnvConfig(episode_seconds=EPISODE_SECONDS, physics="mujoco_warp")


def test_contact_buffers_hold_a_standing_go2ar_pair():
    """A standing Go2Ar pair touches the ground with eight feet and more: mujoco_warp's buffer is sized
    by the bodies' contact capacities, so none are dropped (an overflow drops contacts arbitrarily, feet included)."""
    env = InteractionEnv(("go2ar", "go2ar"), facing_pair_graph(), 2, "cpu", seed=0, config=WARP)
    env.reset()
    for _ in range(20):
        env.step(zero_actions(env))
    contacts = int(env.solver.mjw_data.nacon.numpy()[0])
    capacity = int(env.solver.mjw_data.naconmax)
    assert 0 < contacts <= capacity, (contacts, capacity)
    assert capacity >= 2 * sum(e.contact_capacity for e in env.embodiments) - 1


def test_buffer_usage_is_tracked_and_an_overflow_warns_once(capsys):
    env = InteractionEnv(("stretch", "stretch"), facing_pair_graph(), 2, "cpu", seed=0, config=WARP)
    env.reset()
    for _ in range(5):
        env.step(zero_actions(env))
    usage = env.buffer_usage()
    assert 0 < env.buffer_peak["contacts"] <= usage["contact_capacity"]
    assert 0 < env.buffer_peak["rows"] <= usage["row_capacity"]
    assert "overflowed" not in capsys.readouterr().err
    # rows for two wheels, a caster and the joint limits do not fit in 8
    config = EnvConfig(episode_seconds=EPISODE_SECONDS, solver_options={"njmax": 8}, physics="mujoco_warp")
    small = InteractionEnv(("stretch", "stretch"), facing_pair_graph(), 2, "cpu", seed=0, config=config)
    small.reset()
    for _ in range(3):
        small.step(zero_actions(small))
    assert small.buffer_peak["rows"] > small.buffer_usage()["row_capacity"] == 8
    err = capsys.readouterr().err
    assert err.count("overflowed") == 1 and "rows" in err and "constraint_capacity" in err


def test_c_physics_reports_what_mujoco_warp_counts(capsys):
    """C MuJoCo sizes contacts and rows per step: the env reports the same counts as mujoco_warp for
    the same standing pair, with no capacities, and warns of nothing."""
    counts = {}
    for physics in ("mujoco_c", "mujoco_warp"):
        config = EnvConfig(episode_seconds=EPISODE_SECONDS, physics=physics)
        env = InteractionEnv(("stretch", "stretch"), facing_pair_graph(), 2, "cpu", seed=0, config=config)
        assert env.physics == physics and (env.physics_core is not None) == (physics == "mujoco_c")
        env.reset()
        for _ in range(5):
            env.step(zero_actions(env))
        counts[physics] = env.buffer_usage()
    c, warp = counts["mujoco_c"], counts["mujoco_warp"]
    assert c["contact_capacity"] is None and c["row_capacity"] is None and c["full_worlds"] == 0
    assert c["contacts"] == warp["contacts"] > 0 and c["rows"] == warp["rows"] > 0
    assert "warning" not in capsys.readouterr().err


def test_physics_choice_is_checked():
    with pytest.raises(BuddyError, match="EnvConfig.physics: 'bullet'"):
        EnvConfig(physics="bullet")


def test_env_benchmark_writes_its_rows(tmp_path, capsys):
    import json

    from bench import env as bench_env

    out = tmp_path / "env.json"
    assert bench_env.main(["--agents", "stretch,stretch", "--worlds", "2", "--steps", "2", "--json", str(out)]) == 0
    rows = json.loads(out.read_text())["rows"]
    assert [(r["agents"], r["worlds"], r["physics"]) for r in rows] == [(["stretch", "stretch"], 2, "mujoco_c")]
    assert rows[0]["world_sim_steps_per_s"] == pytest.approx(2 * rows[0]["policy_steps_per_s"])
    with pytest.raises(SystemExit) as stop:
        bench_env.main(["--agents", "stretch,dog"])
    assert stop.value.code == 2 and "unknown embodiment 'dog'" in capsys.readouterr().err


def test_the_env_benchmark_counts_torch_operations_but_not_views():
    from bench.env import torch_ops_per_step

    class TwoOps:  # an add and an in-place multiply per step, around three views
        num_worlds, device, action_dims = 3, "cpu", (2,)

        def step(self, actions):
            x = actions[0].view(-1)[1:].unsqueeze(0) + 1.0
            x.mul_(2.0).t()

    assert torch_ops_per_step(TwoOps(), steps=4) == 2.0


# ----------------------------------------------------------------------------- EnvConfig


def test_env_config_round_trips_through_json():
    import json

    config = EnvConfig(
        episode_seconds=2.5,
        sim_dt=1.0 / 240.0,
        decimation=4,
        future_frames=(0, 5),
        reward_weights=RewardWeights(w_l=3.0, w_far=0.25),
        regulariser_weights=RegulariserWeights(w_torque=0.0, tilt_scale=0.5),
        reset_noise=ResetNoise(joint=0.0, yaw=0.2, xy=0.01),
        solver_options={"njmax": 96, "solver": "cg"},
        physics="mujoco_warp",
    )
    text = json.dumps(config.to_dict())
    back = EnvConfig.from_dict(json.loads(text))
    assert back == config
    assert back.future_frames == (0, 5) and back.reward_weights.w_ed == RewardWeights().w_ed
    assert EnvConfig.from_dict(EnvConfig().to_dict()) == EnvConfig()


def test_env_config_missing_keys_take_the_defaults():
    assert EnvConfig.from_dict({}) == EnvConfig()
    older = EnvConfig.from_dict({"episode_seconds": 3, "reward_weights": {"w_l": 1.5}})
    assert older.episode_seconds == 3.0 and isinstance(older.episode_seconds, float)
    assert older.reward_weights == RewardWeights(w_l=1.5)
    assert older.reset_noise == ResetNoise() and older.physics == "auto"


@pytest.mark.parametrize(
    "d, key",
    [
        ({"episode_length": 5.0}, "unknown key.*episode_length"),
        ({"reward_weights": {"w_x": 1.0}}, r"EnvConfig.reward_weights: unknown key.*w_x"),
        ({"episode_seconds": -1.0}, "EnvConfig.episode_seconds: must be > 0"),
        ({"sim_dt": "fast"}, "EnvConfig.sim_dt: expected a finite number"),
        ({"decimation": 1.5}, "EnvConfig.decimation"),
        ({"future_frames": [0, -3]}, "EnvConfig.future_frames"),
        ({"reset_noise": {"yaw": -0.1}}, "EnvConfig.reset_noise.yaw: must be >= 0"),
        ({"regulariser_weights": {"height_scale": 0.0}}, "EnvConfig.regulariser_weights.height_scale: must be > 0"),
        ({"regulariser_weights": 3}, "EnvConfig.regulariser_weights: expected an object"),
        ({"solver_options": {"bogus": 1}}, r"EnvConfig.solver_options: unknown SolverMuJoCo option.*bogus"),
        ({"physics": "bullet"}, "EnvConfig.physics: 'bullet'"),
    ],
)
def test_env_config_refuses_unknown_keys_and_bad_values_naming_them(d, key):
    with pytest.raises(BuddyError, match=key):
        EnvConfig.from_dict(d)
    with pytest.raises(BuddyError, match=r"^runs/x/run.json: EnvConfig"):
        EnvConfig.from_dict(d, source="runs/x/run.json")


def test_the_env_takes_its_options_from_the_config(env):
    assert env.config == SHORT and env.episode_steps == int(round(EPISODE_SECONDS / env.policy_dt))
    assert env.policy_dt == pytest.approx(SHORT.sim_dt * SHORT.decimation)


def test_reset_faces_the_heading_of_hips_and_shoulders_together():
    """A demonstrator whose shoulders are turned against the hips: the agent faces the mean of the
    two across-body directions (the heading the embedding uses), not the hips' alone."""
    rest = skeleton.rest_positions()
    twisted = rest.copy()
    upper = [skeleton.JOINT_INDEX[n] for n in ("l_shoulder", "r_shoulder")]
    pelvis = rest[skeleton.JOINT_INDEX["pelvis"]]
    turn = np.deg2rad(40.0)
    c, s = np.cos(turn), np.sin(turn)
    for j in upper:
        x, y = twisted[j, :2] - pelvis[:2]
        twisted[j, :2] = pelvis[:2] + (c * x - s * y, s * x + c * y)
    facing = rest * np.array([-1.0, -1.0, 1.0]) + np.array([1.2, 0.0, 0.0])
    positions = np.stack([np.broadcast_to(twisted, (FRAMES, 22, 3)), np.broadcast_to(facing, (FRAMES, 22, 3))], axis=1)
    clip = InteractionClip(positions.astype(np.float32), FPS, "twisted")
    graph = EmbeddedGraph.from_edges(clip, np.zeros((FRAMES, 1, 2), np.int32))
    env = InteractionEnv(("stretch", "stretch"), graph, 1, "cpu", seed=0, config=SHORT)
    env.reset_to(0)

    def forward(left: str, right: str) -> np.ndarray:  # (left - right) x up of one joint pair, in 3-D
        return np.cross(twisted[skeleton.JOINT_INDEX[left]] - twisted[skeleton.JOINT_INDEX[right]], [0.0, 0.0, 1.0])

    hips, shoulders = forward("l_hip", "r_hip"), forward("l_shoulder", "r_shoulder")
    expected = np.arctan2(hips[1] + shoulders[1], hips[0] + shoulders[0])  # both pairs, by their widths
    q = env.body_q[0, env.slots[0].root_body, 3:7].numpy().astype(np.float64)
    x, y, z, w = q
    got = np.arctan2(2 * (x * y + w * z), 1 - 2 * (y * y + z * z))
    assert abs(np.angle(np.exp(1j * (got - expected)))) < 1e-3
    assert abs(np.angle(np.exp(1j * (got - np.arctan2(hips[1], hips[0]))))) > 0.1


# ----------------------------------------------------------------------------- baselines


def ramp_trajectories(env: InteractionEnv) -> list[np.ndarray]:
    """Each agent's neutral coordinates with its first position-driven joint at 0.001 rad x frame."""
    out = []
    for slot in env.slots:
        q = np.tile(slot.embodiment.neutral_joint_q.astype(np.float32), (env.num_frames, 1))
        first = 7 + int(np.flatnonzero(~slot.embodiment.velocity_controlled)[0])
        q[:, first] = 0.001 * np.arange(env.num_frames)
        out.append(q)
    return out


def test_ik_controller_targets_the_trajectory_at_the_frame_each_step_ends_at(env):
    traj = ramp_trajectories(env)
    act, step = baselines.ik_controller(env, traj)
    assert step == env.step_targets
    obs = env.reset()
    start = env.start_frame.numpy()
    for s in range(4):
        targets = act(obs)
        # the step ends after s + 1 policy steps of 1/60 s: frame start + floor((s + 1) * 30 / 60)
        expected = np.minimum(start + (s + 1) // 2, env.num_frames - 1)
        for a in range(2):
            np.testing.assert_array_equal(targets[a].numpy(), traj[a][expected])
        obs, _, _, _ = step(targets)
        slot = env.slots[0]
        np.testing.assert_array_equal(env.target_q[:, slot.joint_coords].numpy(), traj[0][expected][:, 7:])
    with pytest.raises(BuddyError, match="trajectory of agent 1 must be"):
        baselines.ik_controller(env, (traj[0], traj[1][:-1]))


def test_zero_controller_scores_as_explicit_zero_actions(env):
    from buddy_warp.rl import evaluate_episodes

    act, step = baselines.zero_controller(env)
    assert step == env.step and [tuple(a.shape) for a in act(None)] == [(WORLDS, n) for n in env.action_dims]
    env.seed(7)
    ours = evaluate_episodes(env, act, 100, max_steps=6 * WORLDS, step=step)
    env.seed(7)
    explicit = evaluate_episodes(env, lambda obs: zero_actions(env), 100, max_steps=6 * WORLDS)
    assert ours == explicit and ours["r_ic_per_step"] > 0


def test_ik_trajectories_are_the_retargeted_coordinates_of_each_person():
    from buddy_warp.embodiments import get_embodiment
    from buddy_warp.retarget import ik_retarget

    clip = facing_pair_graph(8).clip
    bodies = (get_embodiment("stretch"), get_embodiment("humanoid"))
    traj = baselines.ik_trajectories(clip, bodies)
    assert [t.shape for t in traj] == [(8, bodies[0].coord_count), (8, bodies[1].coord_count)]
    assert all(t.dtype == np.float32 for t in traj)
    np.testing.assert_array_equal(traj[1], ik_retarget(clip, 1, bodies[1]))
    # each root follows its person's pelvis (xy)
    for a in range(2):
        pelvis = clip.positions[:, a, skeleton.JOINT_INDEX["pelvis"], :2]
        scale = bodies[a].morphology_length / human_morphology_length(clip.positions[:, a])
        assert np.abs(traj[a][:, :2] - pelvis * scale).max() < 0.1


def test_steps_and_resets_update_the_state_in_place_as_a_replayed_cuda_graph_needs(mixed_env):
    # a captured step reads and writes the memory it was captured with: every state tensor the
    # step touches must keep its storage through steps, resets of some worlds, resets of all and
    # the episode stagger, here on the CPU where the same code runs uncaptured
    env = mixed_env
    names = ("start_frame", "episode_length", "steps", "frame", "target_q", "target_qd", "_noise", "_torque", "_sim_features")
    env.reset()
    storage = {n: getattr(env, n).data_ptr() for n in names}
    views = {k: [t.data_ptr() for t in v] for k, v in env._views.items()}
    env.stagger_episodes()
    for _ in range(70):  # past the 1 s episodes: every world resets inside step at least once
        env.step([torch.rand(env.num_worlds, n) * 2 - 1 for n in env.action_dims])
    env.reset(torch.tensor([True, False]))
    env.reset_to(3)
    assert {n: getattr(env, n).data_ptr() for n in names} == storage
    assert {k: [t.data_ptr() for t in v] for k, v in env._views.items()} == views  # decimation 2: no net swap
    assert env.captured is False
    with pytest.raises(BuddyError, match="CUDA-graph capture needs a CUDA device"):
        InteractionEnv(("stretch", "stretch"), facing_pair_graph(), 1, "cpu", config=SHORT, capture=True)


def test_a_random_start_leaves_an_episode_to_the_clip_end_when_episodes_outlast_the_clip():
    config = EnvConfig(episode_seconds=60.0, first_frame_starts=0.0)
    env = InteractionEnv(("stretch", "stretch"), facing_pair_graph(), 64, "cpu", seed=3, config=config)
    env.reset()
    last = env.num_frames - 1
    start = env.start_frame.numpy()
    tail = int(round(env_module.MIN_EPISODE_SECONDS * env.eig.fps))
    assert start.min() >= 0 and start.max() < last - tail
    assert len(np.unique(start)) > 32  # spread over the clip, not all at frame 0
    # each episode runs to the clip's end: its length is the steps left until the last frame
    expected = np.floor((last - start) / (env.eig.fps * env.policy_dt)).clip(1, env.episode_steps)
    np.testing.assert_array_equal(env.episode_length.numpy(), expected)


def test_the_configured_fraction_of_resets_starts_at_the_first_frame():
    env = InteractionEnv(("stretch", "stretch"), facing_pair_graph(), 400, "cpu", seed=4, config=EnvConfig(first_frame_starts=0.25))
    env.reset()
    at_first = (env.start_frame == 0).float().mean().item()
    assert 0.18 < at_first < 0.32  # 100 of 400 expected; binomial sd 0.022
    with pytest.raises(BuddyError, match="first_frame_starts: must be <= 1"):
        EnvConfig(first_frame_starts=1.5)


def test_the_captured_step_makes_no_tensor_from_host_data(mixed_env):
    """A CUDA graph cannot capture a host-to-device copy: a tensor made from a Python list or
    number inside the step (``aten.lift_fresh``, e.g. indexing with a list) breaks the capture on
    the GPU, so the step function the env captures is checked on the CPU for any such tensor."""
    from torch.utils._python_dispatch import TorchDispatchMode

    class FreshTensors(TorchDispatchMode):
        def __init__(self) -> None:
            super().__init__()
            self.made: list[str] = []

        def __torch_dispatch__(self, func, types, args=(), kwargs=None):
            if func is torch.ops.aten.lift_fresh.default:
                self.made.append(f"{tuple(args[0].shape)} {args[0].dtype}")
            return func(*args, **(kwargs or {}))

    for kind, graph in mixed_env._steps.items():
        with FreshTensors() as mode:
            graph.fn()
        assert mode.made == [], f"the {kind} step makes tensors from host data: {mode.made}"
    # the check sees one: the same mode flags indexing with a list
    with FreshTensors() as mode:
        mixed_env.body_q[:, [0, 1]]
    assert len(mode.made) == 1


def test_frozen_benchmark_leaves_the_policy_as_it_starts(tmp_path, capsys):
    import json

    from bench import frozen

    env, policy, _ = frozen.build("handshake", ("stretch", "stretch"), 2, 0)
    before = {k: v.clone() for k, v in policy.state_dict().items()}
    rows = frozen.frozen_rollouts(env, policy, {}, "sampled", rollouts=2, steps=3)
    assert [r["rollout"] for r in rows] == [1, 2]
    assert all(0 <= r["episode_age"] <= 3 * r["rollout"] and 0 <= r["r_ic"] <= 1 and r["d_l"] >= 0 and r["latent_error"] >= 0 for r in rows)
    after = policy.state_dict()
    assert all(torch.equal(before[k], after[k]) for k in before)

    vertices = ref_impl.vertex_positions(env.state_0.body_q.numpy(), env.vertex_body.numpy(), env.vertex_offset.numpy())
    expected = [np.linalg.norm(vertices[:, 0, skeleton.JOINT_INDEX[j]] - vertices[:, 1, skeleton.JOINT_INDEX[j]], axis=-1)
                for j in ("pelvis", "r_wrist")]
    ref_impl.assert_close(frozen.pair_distances(env).numpy(), np.stack(expected, axis=1))

    first = env.action_columns(0)[0]
    assert frozen.set_action_std(env, policy, frozen.parse_std([f"{first}=0.05"])) == [f"stretch:{first}"]
    assert policy.low_level_of(0).log_std[0].exp().item() == pytest.approx(0.05)
    with pytest.raises(BuddyError, match="matches no action column"):
        frozen.set_action_std(env, policy, {"no_such_joint*": 0.1})
    for bad in ("x=0", "x=nan", "=0.1", "x"):
        with pytest.raises(BuddyError, match="expected PATTERN=STD"):
            frozen.parse_std([bad])

    out = tmp_path / "frozen.json"
    assert frozen.main(["--scene", "handshake", "--agents", "stretch,stretch", "--worlds", "2", "--rollouts", "1", "--json", str(out)]) == 0
    payload = json.loads(out.read_text())
    assert sorted(payload["modes"]) == ["mean", "sampled"] and all(len(v) == 1 for v in payload["modes"].values())
    with pytest.raises(SystemExit) as stop:
        frozen.main(["--scene", "tango"])
    assert stop.value.code == 2 and "unknown scene 'tango'" in capsys.readouterr().err
