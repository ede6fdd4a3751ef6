"""The hindsight warm start of the commands pretraining: its held random actions, its labels against
a float64 replay of the same play, and its fit on a known command-to-action map."""

from __future__ import annotations

import json
from dataclasses import replace

import pytest
import torch

import scenes
from buddy_warp.gait import gait_joints
from buddy_warp.pretraining import make_task
from buddy_warp.rl import hindsight
from buddy_warp.rl.commands import PLANAR_VELOCITY, YAW_RATE
from buddy_warp.rl.modules import PrivilegedImitationPolicy

SMALL = hindsight.HindsightConfig(segments=2, strides=2, settle=1)


def library():
    return [scenes.generate(name, 0) for name in scenes.SCENE_NAMES]


def go2ar_generator_task():
    return make_task("go2ar", "commands", library(), 3, "cpu", 0, gait_generator=True)[0]


@pytest.fixture(scope="module")
def go2ar_task():
    return go2ar_generator_task()


def test_a_segment_holds_amplitudes_in_their_ranges_the_gait_legs_still_and_the_arm_in_its_range(go2ar_task):
    task = go2ar_task
    config = replace(hindsight.HindsightConfig(), p_zero=0.5)
    rng = torch.Generator().manual_seed(3)
    actions = torch.cat([hindsight.segment_actions(task, 0, config, rng) for _ in range(200)])  # [600, A]
    hips, abductions, knees, _, _ = gait_joints(task.env.embodiments[0])
    legs = hips + abductions + knees
    joints = task.env.joint_dims[0]
    arm = [k for k in range(joints) if k not in legs]
    assert actions.shape[1] == task.action_dims[0] == joints + 4
    assert torch.all(actions[:, legs] == 0.0)
    assert float(actions[:, arm].abs().max()) <= config.joint_range and float(actions[:, arm].std()) > 0.1
    for k, (low, high) in enumerate(config.amplitudes):
        column = actions[:, joints + k]
        drawn = column[column != 0.0]
        assert float(drawn.min()) >= low and float(drawn.max()) <= high
        assert 0.35 < float((column == 0.0).float().mean()) < 0.65  # p_zero


def test_the_labels_are_the_motion_after_the_settling_strides_and_the_samples_the_segments_first_views(go2ar_task):
    task = go2ar_task
    data = hindsight.collect(task, SMALL, seed=5)

    # the same play replayed step by step in a twin task (same seed), its figures in float64
    task = go2ar_generator_task()
    rng = torch.Generator().manual_seed(5)
    obs = task.reset()
    stride = hindsight.stride_steps(task.env)
    assert stride == round(1.0 / task.env.gaits[0].cycles_per_step)
    want_obs, want_label, want_action = [], [], []
    for _ in range(SMALL.segments):
        actions = [hindsight.segment_actions(task, a, SMALL, rng) for a in range(2)]
        first = [obs["agent"][a][:, : task.proprio_dim].double() for a in range(2)]
        motion = [[] for _ in range(2)]
        ended = torch.zeros(task.num_worlds, dtype=torch.bool)
        for t in range(SMALL.strides * stride):
            obs, _, done, _ = task.step(actions)
            ended |= done
            for a in range(2):
                own = obs["agent"][a].double()
                hands = task.hand_positions(a).double().reshape(task.num_worlds, -1)
                row = torch.cat((own[:, PLANAR_VELOCITY], own[:, YAW_RATE, None], hands), dim=1)
                if t >= SMALL.settle * stride:
                    motion[a].append(row)
        for a in range(2):
            keep = ~ended
            want_obs.append(first[a][keep])
            want_label.append(torch.stack(motion[a]).mean(0)[keep])
            want_action.append(actions[a][keep])
    assert data.segments == 2 * task.num_worlds * SMALL.segments
    assert data.obs.shape[0] == sum(o.shape[0] for o in want_obs) > 0
    torch.testing.assert_close(data.obs.double(), torch.cat(want_obs), rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(data.command.double(), torch.cat(want_label), rtol=1e-4, atol=1e-5)
    torch.testing.assert_close(data.action, torch.cat(want_action))
    assert data.command.shape[1] == task.command_dim


def test_the_fit_learns_a_command_to_action_map_and_merges_the_normalizers():
    torch.manual_seed(0)
    n, obs_dim, command_dim, action_dim = 4096, 6, 3, 4
    policy = PrivilegedImitationPolicy("body", 2, obs_dim, command_dim, action_dim, 2 * (obs_dim + command_dim))
    mixing = torch.randn(command_dim, action_dim) * 0.5
    command = torch.randn(n, command_dim) * torch.tensor([0.3, 0.2, 0.5]) + 0.1
    action = torch.tanh((command / command.std(0)) @ mixing)
    data = hindsight.HindsightData(torch.randn(n, obs_dim) * 2.0 + 1.0, command, action, segments=n)
    train = hindsight.HindsightData(data.obs[:3584], data.command[:3584], data.action[:3584], 3584)
    losses = hindsight.fit(policy, train, replace(hindsight.HindsightConfig(), epochs=40, batch=256))
    with torch.no_grad():
        held_out = ((policy.character_mean(data.obs[3584:], data.command[3584:]) - data.action[3584:]) ** 2).mean()
    assert losses[-1] < 0.5 * losses[0]
    assert float(held_out) < 0.1 * float(data.action.var(0).mean())
    assert float(policy.reference_normalizer.count) == 3584
    torch.testing.assert_close(policy.reference_normalizer.mean, train.command.double().mean(0))


def test_pretrain_warm_starts_a_commands_run_and_refuses_it_for_imitation(tmp_path, capsys):
    from train.pretrain import main

    main(["--agent", "stretch", "--scenes", "handshake", "--worlds", "2", "--iterations", "1", "--out", str(tmp_path / "w"),
          "--no-progress", "--no-eval", "--warm-start"])
    err = capsys.readouterr().err
    assert "hindsight warm start: " in err and " samples of 48 segments" in err
    saved = torch.load(tmp_path / "w" / "checkpoint.pt", weights_only=False)
    assert saved["run"]["warm_start"] is True
    with pytest.raises(SystemExit) as info:
        main(["--agent", "stretch", "--task", "imitation", "--warm-start", "--out", str(tmp_path / "x")])
    assert info.value.code == 2
    lines = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert lines == ["error: --warm-start: only for the commands task, not --task imitation"]
    assert not (tmp_path / "x").exists()
    json.dumps(saved["run"])  # the run's record stays plain data
