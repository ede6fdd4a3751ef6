"""The command-tracking pretraining task: commands read from a demonstration whose motion is known
by construction, and the task's observation and reward against a float64 reference computed from
the env's state."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import torch

import scenes
from buddy_warp import pipeline
from buddy_warp.clip import InteractionClip
from buddy_warp.embodiments import get_embodiment
from buddy_warp.env import EnvConfig
from buddy_warp.retarget import body_scale, retarget_targets
from buddy_warp.rl.commands import CommandNoise, CommandReward, CommandTrackingTask, library_commands
from buddy_warp.skeleton import rest_positions

FPS = 30.0
T = 40


def rot_z(theta: np.ndarray) -> np.ndarray:
    """[T] angles -> [T, 3, 3] rotations about +Z."""
    c, s = np.cos(theta), np.sin(theta)
    z, o = np.zeros_like(theta), np.ones_like(theta)
    return np.stack([np.stack([c, -s, z], -1), np.stack([s, c, z], -1), np.stack([z, z, o], -1)], -2)


def moving_clip(heading: float, speed: float, turn: float) -> InteractionClip:
    """Person 0: the rest pose turned to ``heading`` + ``turn`` t about its pelvis and walked at
    ``speed`` (m/s) along world +X; person 1 stands 2 m away."""
    rest = rest_positions().astype(np.float64)  # [22, 3], faces +X
    t = np.arange(T) / FPS
    pelvis = rest[0]
    body = np.einsum("tij,kj->tki", rot_z(heading + turn * t), rest - pelvis) + pelvis
    body[:, :, 0] += speed * t[:, None]
    other = np.broadcast_to(rest + np.array([2.0, 0.0, 0.0]), (T, 22, 3))
    return InteractionClip(np.stack([body, other], axis=1), FPS, "test")


@pytest.mark.parametrize("agent", ["go2ar", "stretch", "humanoid"])
def test_commands_are_the_scaled_walk_in_the_heading_frame_and_the_turning_rate(agent):
    heading, speed, turn = 0.7, 0.5, 0.4
    clip = moving_clip(heading, speed, turn)
    commands, hands = library_commands(clip, 0, agent, horizon=10)
    scale = body_scale(get_embodiment(agent), clip.positions[:, 0].astype(np.float64))
    yaw = heading + turn * np.arange(T) / FPS
    # the world +X walk seen from a body facing yaw, at the body's size
    expected_v = scale * speed * np.stack([np.cos(-yaw), np.sin(-yaw)], axis=1)
    np.testing.assert_allclose(commands[:, :2], expected_v, atol=1e-5)
    np.testing.assert_allclose(commands[:, 2], turn, atol=1e-4)  # positions are float32
    # a rigid motion: the hands stay where they are in the heading frame, at their height
    targets = retarget_targets(clip, 0, agent)
    for h, wrists in enumerate(hands.wrists):
        k = [targets.names.index(w) for w in wrists]
        point0 = targets.points[0, k].mean(0)
        planar0 = rot_z(np.array([-yaw[0]]))[0, :2, :2] @ (point0[:2] - targets.points[0, 0, :2])
        np.testing.assert_allclose(commands[:, 3 + 3 * h : 5 + 3 * h], np.broadcast_to(planar0, (T, 2)), atol=1e-5)
        np.testing.assert_allclose(commands[:, 5 + 3 * h], point0[2], atol=1e-6)
    assert commands.shape == (T, 3 + 3 * len(hands.bodies))


def test_the_grippers_stand_for_both_wrists_and_the_humans_have_two_hands():
    clip = moving_clip(0.0, 0.0, 0.0)
    assert library_commands(clip, 0, "go2ar")[1].wrists == (("l_wrist", "r_wrist"),)
    assert library_commands(clip, 0, "stretch")[1].wrists == (("l_wrist", "r_wrist"),)
    assert library_commands(clip, 0, "humanoid")[1].wrists == (("l_wrist",), ("r_wrist",))


def test_a_clip_end_repeats_the_last_difference_and_the_velocity_window_shortens():
    clip = moving_clip(0.0, 0.3, 0.0)
    commands, _ = library_commands(clip, 0, "stretch", horizon=10)
    assert np.all(np.isfinite(commands))
    np.testing.assert_allclose(commands[-1], commands[-2], atol=1e-6)


def library(frames: int = 30) -> list[InteractionClip]:
    return [replace(scenes.generate(name, 0), positions=scenes.generate(name, 0).positions[:frames]) for name in ("handshake", "circling")]


@pytest.fixture(scope="module")
def task() -> CommandTrackingTask:
    clips = library()
    joined = InteractionClip(np.concatenate([c.positions for c in clips]), FPS, "library")
    env = pipeline.make_env(("go2ar", "go2ar"), pipeline.placeholder_graph(joined), 3, "cpu", 0, EnvConfig(), physics_threads=1)
    return CommandTrackingTask(env, clips, seed=0)


@pytest.fixture(scope="module")
def generator_task() -> CommandTrackingTask:
    """The go2ar's task through its gait generator: no air-time term."""
    clips = library()
    joined = InteractionClip(np.concatenate([c.positions for c in clips]), FPS, "library")
    config = EnvConfig(gait_generator=True)
    env = pipeline.make_env(("go2ar", "go2ar"), pipeline.placeholder_graph(joined), 3, "cpu", 0, config, physics_threads=1)
    return CommandTrackingTask(env, clips, seed=0)


def numpy_yaw(q: np.ndarray) -> np.ndarray:
    """Heading of quaternions [..., 4] (x, y, z, w) about the vertical, float64."""
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


def numpy_heading_frame(d: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    """Planar vectors d [W, 2] turned by -yaw [W] into the heading frame, float64."""
    return np.stack([np.cos(yaw) * d[:, 0] + np.sin(yaw) * d[:, 1], -np.sin(yaw) * d[:, 0] + np.cos(yaw) * d[:, 1]], 1)


def numpy_body_point(body: np.ndarray, offset) -> np.ndarray:
    """World position [W, 3] of the point at ``offset`` [3] in the frame of body poses ``body`` [W, 7], float64."""
    r = body[:, 3:7]
    # v' = v + 2 w (u x v) + 2 u x (u x v), u the vector part
    u, wq = r[:, :3], r[:, 3:4]
    tq = 2 * np.cross(u, np.broadcast_to(offset, u.shape))
    return body[:, :3] + offset + wq * tq + np.cross(u, tq)


def numpy_hand_points(body_q: np.ndarray, slot, bodies, offsets) -> np.ndarray:
    """[W, H, 3] float64: each hand point's planar offset from the root in its heading frame, and height."""
    root = body_q[:, slot.root_body]
    yaw = numpy_yaw(root[:, 3:7])
    out = []
    for b, off in zip(bodies, offsets):
        point = numpy_body_point(body_q[:, slot.body_offset + b], off)
        planar = numpy_heading_frame(point[:, :2] - root[:, :2], yaw)
        out.append(np.concatenate([planar, point[:, 2:3]], axis=1))
    return np.stack(out, axis=1)


def numpy_foot_heights(body_q: np.ndarray, slot, body) -> np.ndarray:
    """[W, F] float64: the height of each foot vertex of ``body`` (end effectors of role foot)."""
    feet = [body.vertex(e.vertex) for e in body.end_effectors if e.role == "foot"]
    return np.stack([numpy_body_point(body_q[:, slot.body_offset + body.body_index(v.body)], np.array(v.offset))[:, 2]
                     for v in feet], axis=1)  # fmt: skip


def numpy_touchdowns(air: np.ndarray, touching: np.ndarray, dt: float, target: float) -> np.ndarray:
    """One step of air-time bookkeeping in float64, ``air`` [W, F] updated in place; returns [W] the sum
    of (air time + dt - target) over the feet that land now."""
    paid = np.zeros(air.shape[0])
    for w in range(air.shape[0]):
        for f in range(air.shape[1]):
            if touching[w, f]:
                if air[w, f] > 0:
                    paid[w] += air[w, f] + dt - target
                air[w, f] = 0.0
            else:
                air[w, f] += dt
    return paid


def numpy_gait(touching: np.ndarray, foot_names: list[str], gait) -> np.ndarray:
    """[W] float64: the gait score of feet ``touching`` [W, F], world by world in plain Python."""
    score = np.zeros(touching.shape[0])
    for w in range(touching.shape[0]):
        states = [[bool(touching[w, foot_names.index(f)]) for f in group] for group in gait]
        unison = np.mean([len(set(s)) == 1 for s in states])
        alternate = len({s[0] for s in states}) > 1
        score[w] = 0.5 * (unison + alternate)
    return score


def reference_reward(task: CommandTrackingTask, obs: dict, frame: np.ndarray, actions, previous, offsets, air) -> np.ndarray:
    """The module docstring's reward in float64 numpy from the env's bodies and observation; ``air``
    [2, W, F], the feet's air times, is advanced in place."""
    w = CommandReward()
    env = task.env
    body_q = env.body_q.detach().numpy().astype(np.float64)
    body = env.embodiments[0]
    standing = np.array([body.neutral.vertex_positions[e.vertex][2] for e in body.end_effectors if e.role == "foot"])
    threshold = standing - body.neutral.lowest + w.contact_margin
    total = np.zeros(env.num_worlds)
    for a in range(2):
        own = obs["agent"][a].numpy().astype(np.float64)
        cmd = task.commands[a].numpy().astype(np.float64)[frame] + offsets[a]
        points = numpy_hand_points(body_q, env.slots[a], task.hands.bodies, task.hands.offsets)  # [W, H, 3]
        err_h = [((points[:, h] - cmd[:, 3 + 3 * h : 6 + 3 * h]) ** 2).sum(1) for h in range(len(task.hands.bodies))]
        hand_term = np.mean([w.w_hand * np.exp(-e / w.hand_scale**2) + w.w_reach * np.exp(-e / w.reach_scale**2) for e in err_h], axis=0)
        velocity = np.exp(-((own[:, 7:9] - cmd[:, :2]) ** 2).sum(1) / w.velocity_scale**2)
        turning = np.exp(-((own[:, 12] - cmd[:, 2]) ** 2) / w.yaw_scale**2)
        rate = ((np.clip(actions[a], -1, 1) - previous[a]) ** 2).mean(1)
        upright = np.clip(own[:, 6], 0, None)
        total += w.w_velocity * velocity + w.w_yaw * turning + hand_term + w.w_upright * upright - w.w_action_rate * rate
        touching = numpy_foot_heights(body_q, env.slots[a], body) < threshold
        moving = np.linalg.norm(cmd[:, :2], axis=1) > w.air_command_speed
        paid = numpy_touchdowns(air[a], touching, env.policy_dt, w.air_target)
        if env.gaits[a] is None:  # a body trotting through its gait generator has no air-time term
            total += w.w_air * paid * moving
        feet = [e.vertex for e in body.end_effectors if e.role == "foot"]
        total += w.w_gait * numpy_gait(touching, feet, body.gait) * moving
    return 0.5 * total


def test_the_observation_is_proprioception_then_the_command_with_its_episode_offset(task):
    obs = task.reset()
    frame = task.env.frame.long()
    for a in range(2):
        assert obs["agent"][a].shape == (3, task.proprio_dim + task.command_dim)
        expected = task.commands[a][frame] + task._offsets[a]
        torch.testing.assert_close(obs["agent"][a][:, task.proprio_dim :], expected)
    spread = task._offsets[0].std(0) / task._noise_scale
    assert torch.all(task._offsets != 0) and torch.all(spread < 3.0)
    assert task.command_dim == 6 and task.critic_obs_dim == 2 * obs["agent"][0].shape[1]


@pytest.mark.parametrize("name", ["task", "generator_task"])
def test_the_reward_matches_a_float64_reference_of_the_env_state_and_offsets_redraw_only_where_done(name, request):
    task = request.getfixturevalue(name)
    assert (task.env.gaits[0] is None) == (name == "task")
    task.reset()
    g = torch.Generator().manual_seed(3)
    previous = [np.zeros((3, d)) for d in task.action_dims]
    air = task.feet.air.numpy().astype(np.float64)
    assert air.shape == (2, 3, 4) and not air.any()
    for _ in range(5):
        actions = [torch.randn(3, d, generator=g) * 0.5 for d in task.action_dims]
        offsets = [o.numpy().astype(np.float64).copy() for o in task._offsets]
        before = task._offsets.clone()
        obs, reward, done, info = task.step(actions)
        # the state the reward read is the one the step leaves (its observation's own-body part)
        own = {"agent": [o[:, : task.proprio_dim] for o in obs["agent"]]}
        air[:, done.numpy()] = 0.0
        frame = info["frame"].long().numpy()
        expected = reference_reward(task, own, frame, [a.numpy() for a in actions], previous, offsets, air)
        np.testing.assert_allclose(reward.numpy(), expected, rtol=1e-4, atol=1e-5)
        np.testing.assert_allclose(task.feet.air.numpy(), air, rtol=1e-5, atol=1e-6)
        torch.testing.assert_close(task._offsets[:, ~done], before[:, ~done])
        previous = [np.clip(a.numpy(), -1, 1) for a in actions]


def test_air_time_pays_each_landing_foot_its_swing_beyond_the_target_as_a_float64_loop_does(task):
    from buddy_warp.rl.commands import FootContacts

    feet = FootContacts(task.env, 0.02)
    rng = np.random.default_rng(4)
    air, payments = np.zeros((3, feet.count)), []
    for _ in range(80):
        touching = rng.random((3, feet.count)) < 0.08
        # heights on either side of each foot's contact threshold
        heights = torch.as_tensor(np.where(touching, -1.0, 1.0) * 0.01 + feet._threshold.numpy(), dtype=torch.float32)
        feet.heights = lambda a, h=heights: h
        paid = feet.touchdowns(0, 1 / 60, 0.3)
        np.testing.assert_allclose(paid.numpy(), numpy_touchdowns(air, touching, 1 / 60, 0.3), rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(feet.air[0].numpy(), air, rtol=1e-5, atol=1e-6)
        payments += list(paid.numpy())
    # swings both longer and shorter than the target were paid, and the other character kept none
    assert max(payments) > 0 and min(payments) < 0 and not feet.air[1].any()


def test_the_gait_score_is_one_for_a_trot_half_for_standing_and_matches_a_plain_loop(task):
    from buddy_warp.rl.commands import FootContacts

    feet = FootContacts(task.env, 0.02)
    body = task.env.embodiments[0]
    names = [e.vertex for e in body.end_effectors if e.role == "foot"]
    assert body.gait == (("FL_foot", "RR_foot"), ("FR_foot", "RL_foot"))
    trot = np.array([[n in ("FL_foot", "RR_foot") for n in names]])
    bound = np.array([[n.startswith("F") for n in names]])  # front feet down, hind feet up: no diagonal in unison
    cases = np.concatenate([trot, ~trot, np.ones((1, 4), bool), np.zeros((1, 4), bool), bound,
                            np.random.default_rng(5).random((20, 4)) < 0.5])  # fmt: skip
    scores = []
    for touching in cases:
        feet.touching[1] = torch.as_tensor(np.broadcast_to(touching, (3, 4)).copy())
        scores.append(float(feet.gait_score(1)[0]))
    np.testing.assert_allclose(scores, numpy_gait(cases, names, body.gait), atol=1e-6)
    assert scores[:5] == [1.0, 1.0, 0.5, 0.5, 0.0]
    stretch = pipeline.make_env(("stretch", "stretch"), pipeline.placeholder_graph(moving_clip(0.0, 0.0, 0.0)), 2, "cpu", 0,
                                EnvConfig(), physics_threads=1)  # fmt: skip
    assert not FootContacts(stretch, 0.02).gait_score(0).any()  # no gait declared: no term


def test_noise_off_gives_the_demonstrated_commands(task):
    quiet = CommandTrackingTask(task.env, library(), noise=CommandNoise(0.0, 0.0, 0.0))
    obs = quiet.reset()
    frame = quiet.env.frame.long()
    torch.testing.assert_close(obs["agent"][1][:, quiet.proprio_dim :], quiet.commands[1][frame])


def test_the_commands_pretraining_draws_offsets_with_the_spread_its_body_declares():
    from buddy_warp.pretraining import make_task

    declared = get_embodiment("go2ar").command_spread
    assert declared is not None and declared[0] > CommandNoise().velocity
    assert get_embodiment("stretch").command_spread is None
    for agent, expected in (("go2ar", CommandNoise(*declared)), ("stretch", CommandNoise())):
        task, _ = make_task(agent, "commands", library(), 2, "cpu", 0)
        assert task.noise == expected
        scale = task._noise_scale.numpy()
        np.testing.assert_allclose(scale[:3], [expected.velocity, expected.velocity, expected.yaw_rate], rtol=1e-6)
        np.testing.assert_allclose(scale[3:], expected.hand, rtol=1e-6)


def test_pretrain_writes_a_low_level_that_fits_the_transfer_hierarchy(tmp_path, capsys):
    import json

    from train.pretrain import main

    main(["--agent", "stretch", "--scenes", "handshake", "--worlds", "2", "--iterations", "1", "--out", str(tmp_path), "--no-progress",
          "--eval-worlds", "2", "--eval-seconds", "0.2"])
    saved = torch.load(tmp_path / "low_level.pt", weights_only=False)
    evaluation = json.loads((tmp_path / "evaluation.json").read_text())
    assert (evaluation["task"], evaluation["worlds"], evaluation["steps"]) == ("commands", 2, 12)
    for figures in (evaluation, evaluation["zero_action"]):
        assert figures["speed_m_s"] >= 0.0 and figures["velocity_error_m_s"] >= 0.0 and figures["hand_error_m"] >= 0.0
    clip = scenes.generate("handshake", 0)
    env = pipeline.make_env(("stretch", "stretch"), pipeline.placeholder_graph(clip), 2, "cpu", 0, physics_threads=1)
    transfer = pipeline.make_policy(env, ("stretch", "stretch"))
    lines = pipeline.load_pretrained_low_levels(transfer, {"stretch": tmp_path / "low_level.pt"})
    assert lines == [f"stretch: loaded pretrained low level {tmp_path / 'low_level.pt'}"]
    assert saved["agent"] == "stretch" and saved["iteration"] == 1
    # the commands low level keeps its encoder at the rest command; rebuilt from the checkpoint alike
    assert saved["rest"]["reference"].shape == (3 + 3 * 1,) and "0.weight" in saved["rest"]["encoder"]
    from buddy_warp.pretraining import low_level_from_checkpoint

    rebuilt = torch.load(low_level_from_checkpoint(tmp_path, [clip]), weights_only=False)
    for key, value in saved["low_level"].items():
        assert torch.equal(rebuilt["low_level"][key], value), key
    torch.testing.assert_close(rebuilt["rest"]["reference"], saved["rest"]["reference"])
    run = torch.load(tmp_path / "checkpoint.pt", weights_only=False)["run"]
    assert (saved["gait_generator"], run["warm_start"]) == (False, False)  # no gait: no generator, no warm start
    err = capsys.readouterr().err
    assert "commands from" in err and "  zero action: speed " in err


@pytest.mark.parametrize("agent", ["go2ar", "humanoid", "child"])
def test_every_shipped_low_level_is_today_s_body_s_and_a_transfer_s_default(agent, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # no low level of the user's own
    path = pipeline.shipped_pretrained_path(agent)
    state = torch.load(path, weights_only=False)
    assert state["agent"] == agent and state["body_key"] == get_embodiment(agent).content_key
    # each ships as the default: the go2ar's since it measured to pay on circling (docs/results.md)
    assert state["default"]
    assert pipeline.default_pretrained_path(agent) == path
    clip = scenes.generate("handshake", 0)
    config = EnvConfig(gait_generator=state["gait_generator"])
    env = pipeline.make_env((agent, agent), pipeline.placeholder_graph(clip), 2, "cpu", 0, config, physics_threads=1)
    transfer = pipeline.make_policy(env, (agent, agent))
    lines = pipeline.load_pretrained_low_levels(transfer, {agent: path}, env, seed=0)
    assert lines[0].startswith(f"{agent}: loaded the shipped low level {path}")
    for key, value in state["low_level"].items():
        assert torch.equal(transfer.low_level[agent].state_dict()[key], value), key
    # the go2ar's commands low level keeps its rest latent, and the high level starts there; the
    # humans' imitation low levels stand at latent 0, where the high level already starts
    rest_lines = lines[1:]
    assert ("rest" in state) == (agent == "go2ar")
    assert len(rest_lines) == (agent == "go2ar") and all(f"rest latents of {agent} on 96 states" in line for line in rest_lines)


def test_pretrain_with_an_unknown_task_or_body_is_one_line_and_exit_2(tmp_path, capsys):
    from train.pretrain import main

    cases = ((["--agent", "robot"], "--agent: unknown embodiment 'robot'"), (["--agent", "go2ar", "--task", "dance"], "invalid choice"))
    for argv, expected in cases:
        with pytest.raises(SystemExit) as info:
            main([*argv, "--out", str(tmp_path / "x")])
        assert info.value.code == 2
        assert expected in capsys.readouterr().err
    assert not (tmp_path / "x").exists()


def test_imitation_pretraining_ends_with_an_evaluation_of_its_falls(tmp_path, capsys):
    import json

    from train.pretrain import main

    out = tmp_path / "run"
    common = ["--agent", "stretch", "--task", "imitation", "--scenes", "handshake", "--out", str(out), "--no-progress"]
    main([*common, "--worlds", "2", "--iterations", "1", "--eval-worlds", "3", "--eval-seconds", "0.5"])
    result = json.loads((out / "evaluation.json").read_text())
    # a wheeled base does not fall: every world plays the whole half second
    assert (result["worlds"], result["steps"], result["iteration"]) == (3, 30, 1)
    assert result["falls"] == 0 and result["worlds_without_a_fall"] == 3
    assert result["mean_time_to_first_fall_s"] == pytest.approx(0.5)
    assert 0.0 < result["mean_tracking_reward"] <= 1.0
    assert "evaluation, 3 worlds x 0.5 s on cpu" in capsys.readouterr().out
    for argv, expected in (
        (["--agent", "go2ar", "--task", "imitation", "--out", str(out)],
         "pretraining of stretch on the imitation task, not of --agent go2ar"),
        (["--agent", "stretch", "--task", "imitation", "--out", str(tmp_path / "none")], "no pretraining run to evaluate"),
    ):
        with pytest.raises(SystemExit) as info:
            main([*argv, "--evaluate"])
        assert info.value.code == 2 and expected in capsys.readouterr().err


@pytest.mark.parametrize("agent", ["stretch", "humanoid"])
def test_the_imitation_reward_matches_a_float64_reference_over_the_position_driven_hinges_and_the_hands(agent):
    from buddy_warp.embodiments import ROOT_COORDS
    from buddy_warp.pretraining import make_task
    from buddy_warp.retarget import retarget_targets

    clip = scenes.generate("handshake", 0)
    task, _ = make_task(agent, "imitation", [clip], 3, "cpu", 0)
    env = task.env
    task.reset()
    generator = torch.Generator().manual_seed(1)
    for _ in range(3):
        obs, reward, done, info = task.step([torch.rand(3, d, generator=generator) * 2 - 1 for d in env.action_dims])
    frame = info["frame"].long().numpy()
    position = env.position_driven(0).numpy().astype(np.float64)
    body_q = env.body_q.numpy().astype(np.float64)
    hands = task.hands
    want = np.zeros(3)
    for a in range(2):
        q = env.agent_joint_q(a).numpy().astype(np.float64)
        ref = task.reference_q[a].numpy().astype(np.float64)[frame]
        joint = (((q[:, ROOT_COORDS:] - ref[:, ROOT_COORDS:]) * position) ** 2).mean(1)
        root = ((q[:, :2] - ref[:, :2]) ** 2).sum(1)
        # the demonstrator's wrists (their mean where one hand stands for both), from the root target, heading frame
        targets = retarget_targets(clip, a, agent)
        yaw = numpy_yaw(targets.root_rotation[frame])
        held = numpy_hand_points(body_q, env.slots[a], hands.bodies, hands.offsets)
        hand_terms = []
        for h, wrists in enumerate(hands.wrists):
            point = np.mean([targets.points[frame, targets.names.index(w)] for w in wrists], axis=0)
            planar = numpy_heading_frame(point[:, :2] - targets.points[frame, 0, :2], yaw)
            err = ((held[:, h, :2] - planar) ** 2).sum(1) + (held[:, h, 2] - point[:, 2]) ** 2
            hand_terms.append(np.exp(-err / task.hand_scale**2))
        want += 0.5 * (0.5 * np.exp(-task.w_joint * joint) + 0.3 * np.exp(-task.w_root * root) + 0.2 * np.mean(hand_terms, axis=0))
    if agent == "stretch":
        assert position.min() == 0.0 < position.max()  # the wheels are left out
        assert len(hands.wrists) == 1  # one gripper stands for both wrists
    else:
        assert hands.wrists == (("l_wrist",), ("r_wrist",))
    np.testing.assert_allclose(reward.numpy(), want, rtol=1e-5)


def test_the_imitation_evaluation_counts_every_fall_and_the_time_to_the_first():
    from buddy_warp.pretraining import make_task
    from buddy_warp.rl.imitation import evaluate_imitation

    task, policy = make_task("stretch", "imitation", [scenes.generate("handshake", 0)], 2, "cpu", 0)
    for per_agent in task.env._per_agent:
        per_agent["fall_height"] = 10.0  # above any root: every step of every world ends in a fall
    result = evaluate_imitation(task, policy, 5)
    assert (result["falls"], result["time_outs"], result["worlds_without_a_fall"]) == (10, 0, 0)
    assert result["mean_time_to_first_fall_s"] == 0.0


def test_the_commands_evaluation_of_a_still_body_reads_its_commands_as_its_errors():
    from buddy_warp.rl.commands import evaluate_commands, stride_steps

    heading, speed, turn = 0.3, 0.5, 0.4
    clip = moving_clip(heading, speed, turn)
    env = pipeline.make_env(("stretch", "stretch"), pipeline.placeholder_graph(clip), 2, "cpu", 0, EnvConfig(), physics_threads=1)
    task = CommandTrackingTask(env, [clip], noise=CommandNoise(0.0, 0.0, 0.0))
    result = evaluate_commands(task, None, 20)  # the zero action: the wheels hold still
    scale = body_scale(get_embodiment("stretch"), clip.positions[:, 0].astype(np.float64))
    # person 0 walks and turns, person 1 stands: the mean over both characters
    assert result["commanded_speed_m_s"] == pytest.approx(0.5 * scale * speed, abs=1e-4)
    assert result["speed_m_s"] < 0.02
    # |v - c| and |c| differ by at most |v|, step by step
    assert abs(result["velocity_error_m_s"] - result["commanded_speed_m_s"]) <= result["speed_m_s"] + 1e-6
    assert result["yaw_rate_error_rad_s"] == pytest.approx(0.5 * turn, abs=0.02)
    assert (result["worlds"], result["steps"], result["falls"]) == (2, 20, 0)
    # over whole strides the still body misses the same commands by the same amounts
    assert result["stride_steps"] == stride_steps(env) == round(1.0 / (3.0 * env.policy_dt)) <= 20
    assert result["stride_velocity_error_m_s"] == pytest.approx(0.5 * scale * speed, abs=0.02)
    assert result["stride_yaw_rate_error_rad_s"] == pytest.approx(0.5 * turn, abs=0.02)
    assert result["gait_score"] is None  # the Stretch declares no gait


def test_a_commands_evaluation_where_every_step_ends_an_episode_has_no_motion_figures():
    from buddy_warp.pretraining import make_task
    from buddy_warp.rl.commands import evaluate_commands

    task, policy = make_task("stretch", "commands", [scenes.generate("handshake", 0)], 2, "cpu", 0)
    for per_agent in task.env._per_agent:
        per_agent["fall_height"] = 10.0
    result = evaluate_commands(task, policy, 3)
    assert result["falls"] == 6 and result["speed_m_s"] is None and result["hand_error_m"] is None
    assert result["stride_velocity_error_m_s"] is None and result["stride_yaw_rate_error_rad_s"] is None


@pytest.mark.parametrize("agent", ["go2ar", "humanoid"])
def test_the_pretraining_library_moves_the_second_person_apart_in_the_body_s_size(agent):
    from buddy_warp.pretraining import SEPARATION, library_clip

    clips = library()
    together, apart = library_clip(clips), library_clip(clips, agent)
    np.testing.assert_array_equal(apart.positions[:, 0], together.positions[:, 0])
    first = [retarget_targets(c, 1, agent).points[:, 0] for c in (together, apart)]
    np.testing.assert_allclose(first[1] - first[0], np.broadcast_to([0.0, SEPARATION, 0.0], first[0].shape), atol=1e-4)
    # the commands read each person's own motion, which the move leaves as it was
    for person in range(2):
        np.testing.assert_allclose(library_commands(apart, person, agent)[0], library_commands(together, person, agent)[0],
                                   atol=1e-4)  # fmt: skip


def test_a_held_trot_walks_the_go2ar_from_the_pretraining_s_starts():
    from buddy_warp.pretraining import make_task
    from buddy_warp.rl.commands import PLANAR_VELOCITY

    task, _ = make_task("go2ar", "commands", library(), 4, "cpu", 0, gait_generator=True)
    obs = task.reset()
    roots = [task.env.body_q[:, slot.root_body, :2] for slot in task.env.slots]
    assert float((roots[0] - roots[1]).norm(dim=1).min()) > 2.0
    action = torch.zeros(4, task.action_dims[0])
    action[:, -4:] = torch.tensor([1.0, 0.0, 0.0, 1.0])  # swing and lift: +0.98 m/s alone (bench.gait)
    forward = []
    for _ in range(60):
        obs, _, done, _ = task.step([action, action])
        assert not bool(done.any())
        forward.append(torch.stack([o[:, PLANAR_VELOCITY.start] for o in obs["agent"]]))
    assert float(torch.stack(forward[40:]).mean()) > 0.5


class _RandomActions:
    """A stand-in policy: seeded uniform actions in [-1, 1] (the same sequence for twin tasks)."""

    def __init__(self, dims: tuple[int, ...], seed: int) -> None:
        self.dims, self.generator = dims, torch.Generator().manual_seed(seed)

    def act(self, obs: torch.Tensor, deterministic: bool = False) -> torch.Tensor:
        return torch.rand(obs.shape[0], sum(self.dims), generator=self.generator) * 2.0 - 1.0

    def split_actions(self, actions: torch.Tensor) -> list[torch.Tensor]:
        return list(torch.split(actions, self.dims, dim=-1))


def test_the_stride_figures_match_a_float64_loop_over_windows_that_episode_ends_cut():
    from buddy_warp.rl.commands import PLANAR_VELOCITY, YAW_RATE, evaluate_commands, stride_steps

    clips = library()
    joined = InteractionClip(np.concatenate([c.positions for c in clips]), FPS, "library")

    def twin() -> CommandTrackingTask:
        # episodes of 0.6 s: windows of one stride (1/3 s) are cut by the time-outs
        config = EnvConfig(gait_generator=True, episode_seconds=0.6)
        env = pipeline.make_env(("go2ar", "go2ar"), pipeline.placeholder_graph(joined), 2, "cpu", 0, config, physics_threads=1)
        return CommandTrackingTask(env, clips, seed=0)

    task = twin()
    steps = 90
    result = evaluate_commands(task, _RandomActions(task.action_dims, 7), steps)

    replay = twin()
    policy = _RandomActions(replay.action_dims, 7)
    window = stride_steps(replay.env)
    obs = replay.reset()
    open_windows = {(w, a): [] for w in range(2) for a in range(2)}
    velocity_errors, yaw_errors, ends = [], [], 0
    for _ in range(steps):
        actions = policy.split_actions(policy.act(torch.cat(obs["agent"], dim=1)))
        obs, _, done, info = replay.step(actions)
        ends += int(done.sum())
        for (w, a), rows in open_windows.items():
            if bool(done[w]):
                rows.clear()
                continue
            own = obs["agent"][a][w].double()
            command = replay.command(a, info["frame"])[w, :3].double()
            rows.append((torch.cat((own[PLANAR_VELOCITY], own[YAW_RATE, None])), command))
            if len(rows) == window:
                moved = torch.stack([m for m, _ in rows]).mean(0)
                asked = torch.stack([c for _, c in rows]).mean(0)
                velocity_errors.append(float((moved[:2] - asked[:2]).norm()))
                yaw_errors.append(float((moved[2] - asked[2]).abs()))
                rows.clear()
    assert ends >= 4 and len(velocity_errors) >= 8  # the time-outs cut windows, and whole ones remain
    assert result["stride_steps"] == window == 20  # the go2ar's 3 Hz stride at 60 policy steps a second
    assert result["stride_velocity_error_m_s"] == pytest.approx(np.mean(velocity_errors), rel=1e-4)
    assert result["stride_yaw_rate_error_rad_s"] == pytest.approx(np.mean(yaw_errors), rel=1e-4)
