"""The gait generator (``buddy_warp.gait``): its trot against a float64 loop over the legs' joints by
name, the env's action columns and phase observation, and that the trot walks the go2ar; the
open-loop trots of ``bench.gait``."""

from __future__ import annotations

import json
import math
from dataclasses import replace

import numpy as np
import pytest
import torch

import scenes
from buddy_warp import pipeline
from buddy_warp.embodiments import get_embodiment
from buddy_warp.env import ROOT_STATE_DIM, EnvConfig, InteractionEnv
from buddy_warp.errors import BuddyError
from buddy_warp.gait import PHASE_DIM, GaitGenerator, trot_actions

# the go2ar's legs: hip pitch "<leg>_thigh", abduction "<leg>_hip", knee "<leg>_calf"; diagonal
# FL+RR first, then FR+RL
LEG_OFFSETS = {"FL": 0.0, "RR": 0.0, "FR": 0.5, "RL": 0.5}
LEFT = {"FL": 1.0, "RL": 1.0, "FR": -1.0, "RR": -1.0}
FEET = ("FL", "RR", "FR", "RL")


def reference_pattern(names: list[str], modulation: np.ndarray, cycles: float) -> np.ndarray:
    """The module docstring's trot, one float64 loop per leg."""
    swing, turn, lateral, lift = modulation
    out = np.zeros(len(names))
    for leg in FEET:
        phase = 2.0 * math.pi * (cycles + LEG_OFFSETS[leg])
        out[names.index(f"{leg}_thigh")] = (swing + LEFT[leg] * turn) * math.sin(phase)
        out[names.index(f"{leg}_hip")] = lateral * math.sin(phase)
        out[names.index(f"{leg}_calf")] = lift * max(0.0, math.cos(phase))
    return out


@pytest.fixture(scope="module")
def go2ar_env() -> InteractionEnv:
    graph = pipeline.placeholder_graph(scenes.generate("circling", 0))
    return pipeline.make_env(("go2ar", "go2ar"), graph, 5, "cpu", 0, EnvConfig(gait_generator=True))


def test_the_trot_matches_a_float64_loop_over_the_legs_by_name_on_random_amplitudes_and_times():
    body = get_embodiment("go2ar")
    names = [j.name for j in body.actuated_joints]
    gen = GaitGenerator(body, policy_dt=1 / 60)
    assert (gen.feet, gen.dims, gen.joint_dim) == (4, 4, body.action_dim)
    rng = np.random.default_rng(3)
    modulation = rng.uniform(-1, 1, (16, gen.dims))
    cycles = rng.uniform(0, 7, 16)
    got = gen.pattern(torch.tensor(modulation), torch.tensor(cycles)).numpy()
    want = np.stack([reference_pattern(names, m, c) for m, c in zip(modulation, cycles)])
    np.testing.assert_allclose(got, want, atol=1e-12)
    # the env's joint actions over 45 steps of 4 worlds, one 5 steps into its episode: each column
    # clipped first, the amplitudes read where a stride begins (every 20 steps at 3 Hz) and held
    gen = GaitGenerator(body, policy_dt=1 / 60, num_worlds=4)
    held = np.zeros((4, gen.dims))
    for t in range(45):
        steps = torch.tensor([t, t, t, t + 5])
        actions = torch.tensor(rng.uniform(-1.5, 1.5, (4, body.action_dim + gen.dims)), dtype=torch.float32)
        clipped = actions.double().clamp(-1, 1).numpy()
        for w, step in enumerate(steps.tolist()):
            if step % 20 == 0:
                held[w] = clipped[w, body.action_dim :]
        want = clipped[:, : body.action_dim] + np.stack([reference_pattern(names, m, s * 3.0 / 60) for m, s in zip(held, steps.tolist())])
        np.testing.assert_allclose(gen.joint_actions(actions, steps).numpy(), want, atol=1e-5)
        assert gen.stride_starts(steps).tolist() == [s % 20 == 0 for s in steps.tolist()]
    angle = 2 * np.pi * steps.numpy() * 3.0 / 60
    np.testing.assert_allclose(gen.phase(steps).numpy(), np.stack([np.cos(angle), np.sin(angle)], 1), atol=1e-4)
    with pytest.raises(BuddyError, match="declares no gait"):
        GaitGenerator(get_embodiment("stretch"), 1 / 60)
    with pytest.raises(BuddyError, match="gait_frequency"):
        GaitGenerator(replace(body, gait_frequency=0.0), 1 / 60)


def test_a_go2ar_acts_through_its_gait_columns_and_observes_the_stride_phase(go2ar_env):
    env = go2ar_env
    joints = get_embodiment("go2ar").action_dim
    assert env.joint_dims == (joints, joints) and env.action_dims == (joints + 4, joints + 4)
    assert env.proprioceptive_dim(0) == ROOT_STATE_DIM + 2 * joints + PHASE_DIM
    plain = pipeline.make_env(("go2ar", "go2ar"), env.eig, 1, "cpu", 0, EnvConfig(gait_generator=False))
    assert plain.action_dims == (joints, joints) and plain.gaits == (None, None)
    assert env.obs_dims[0] == plain.obs_dims[0] + PHASE_DIM
    obs = env.reset()
    gen, p = env.gaits[0], env._per_agent[0]
    rng = torch.Generator().manual_seed(0)
    names = [j.name for j in env.embodiments[0].actuated_joints]
    held = torch.zeros(env.num_worlds, gen.dims)
    for _ in range(25):  # past the second stride's start
        steps = env.steps.clone()
        actions = [torch.rand(env.num_worlds, n, generator=rng) * 2 - 1 for n in env.action_dims]
        starts = (steps % 20 == 0)[:, None]
        held = torch.where(starts, actions[0][:, joints:], held)
        trot = torch.tensor(np.stack([reference_pattern(names, m, s * 3.0 / 60) for m, s in zip(held.double().numpy(), steps.tolist())]))
        obs, _, done, _ = env.step(actions)
        assert not done.any()
        # the targets the step set: the neutral plus the scaled, clipped joint actions with the trot
        expected = p["offset"] + (actions[0][:, :joints] + trot.float()).clamp(-1, 1) * p["scale"]
        torch.testing.assert_close(env.target_q[:, env.slots[0].joint_coords], expected, rtol=1e-5, atol=1e-5)
        phase = obs["agent"][0][:, ROOT_STATE_DIM + 2 * joints : ROOT_STATE_DIM + 2 * joints + PHASE_DIM]
        torch.testing.assert_close(phase, gen.phase(env.steps))
    # the zero action holds the neutral pose, as without the generator, from the next stride on
    for _ in range(20):
        env.step([torch.zeros(env.num_worlds, n) for n in env.action_dims])
    torch.testing.assert_close(env.target_q[:, env.slots[0].joint_coords], p["offset"].expand(env.num_worlds, -1))


def test_gait_generator_is_an_env_option_off_by_default_that_round_trips_and_rejects_a_non_boolean():
    assert EnvConfig().gait_generator is False
    for on in (True, False):
        assert EnvConfig.from_dict(EnvConfig(gait_generator=on).to_dict()).gait_generator is on
    assert EnvConfig.from_dict({"episode_seconds": 5.0}).gait_generator is False
    with pytest.raises(BuddyError, match="gait_generator"):
        EnvConfig.from_dict({"gait_generator": "yes"})


def _stand_in(body, gait) -> InteractionEnv:
    """An env that holds one agent's body and gait generator and nothing else (no worlds built)."""
    env = object.__new__(InteractionEnv)
    env.embodiments, env.gaits = (body,), (gait,)
    return env


def test_a_declared_exploration_std_extends_to_the_gait_columns_by_name_or_at_the_bodys_default():
    body = replace(get_embodiment("go2ar"), exploration_std={"default": 0.2, "FL_calf": 0.1, "turn": 0.05})
    gen = GaitGenerator(body, 1 / 60)
    stds = _stand_in(body, gen).exploration_std(0)
    assert stds.shape == (body.action_dim + gen.dims,)
    np.testing.assert_array_equal(stds[body.action_dim :], [0.2, 0.05, 0.2, 0.2])  # swing, turn, lateral, lift
    np.testing.assert_array_equal(stds[: body.action_dim], body.exploration_std_array)
    assert _stand_in(replace(body, exploration_std=None), gen).exploration_std(0) is None
    # the go2ar's own: its legs and its generator's amplitudes narrow, its arm at the policy's default
    go2ar = get_embodiment("go2ar")
    stds = _stand_in(go2ar, gen).exploration_std(0)
    legs = np.array([j.name.split("_")[0] in ("FL", "FR", "RL", "RR") for j in go2ar.actuated_joints])
    assert legs.sum() == 12
    np.testing.assert_array_equal(stds[: go2ar.action_dim][legs], 0.15)
    np.testing.assert_array_equal(stds[: go2ar.action_dim][~legs], 0.37)
    np.testing.assert_array_equal(stds[go2ar.action_dim :], 0.15)


def test_the_open_loop_trot_moves_each_diagonal_in_turn():
    body = get_embodiment("go2ar")
    names = [j.name for j in body.actuated_joints]

    def at(t):
        return dict(zip(names, trot_actions(body, t, 2.0, 0.7, 0.4)))

    start, quarter = at(0.0), at(0.125)  # phase 0 and pi/2 of group 0
    for leg in ("FL", "RR"):
        assert start[f"{leg}_calf"] == pytest.approx(0.4) and quarter[f"{leg}_thigh"] == pytest.approx(0.7)
    for leg in ("FR", "RL"):
        assert start[f"{leg}_calf"] == 0.0 and quarter[f"{leg}_thigh"] == pytest.approx(-0.7)
    moving = {f"{leg}_{j}" for leg in ("FL", "FR", "RL", "RR") for j in ("thigh", "calf")}
    assert all(v == 0.0 for n, v in start.items() if n not in moving)  # hips and arm hold their targets
    with pytest.raises(BuddyError, match="declares no gait"):
        trot_actions(get_embodiment("stretch"), 0.0, 2.0, 1.0, 1.0)


def test_the_go2ar_walks_by_an_open_loop_trot_within_its_action_space(tmp_path, capsys):
    from bench.gait import main

    main(["--frequencies", "3", "--seconds", "4", "--json", str(tmp_path / "gait.json")])
    rows = json.loads((tmp_path / "gait.json").read_text())["trots"]
    best = max(rows, key=lambda r: abs(r["forward_m_s"]))
    assert abs(best["forward_m_s"]) > 0.4 and abs(best["sideways_m_s"]) < 0.1 and best["falls"] == 0
    assert "| 3 | +1 | +1 |" in capsys.readouterr().out


def test_the_gait_columns_walk_the_go2ar_forward_sideways_and_turn_it_without_a_fall(tmp_path, capsys):
    from bench.gait import GENERATOR_SWEEP, main

    main(["--generator", "--seconds", "2.5", "--json", str(tmp_path / "gen.json")])
    rows = {(r["swing"], r["turn"], r["lateral"], r["lift"]): r for r in json.loads((tmp_path / "gen.json").read_text())["trots"]}
    assert list(rows) == list(GENERATOR_SWEEP)
    still = rows[(0.0, 0.0, 0.0, 0.0)]
    assert max(abs(still[k]) for k in ("forward_m_s", "sideways_m_s", "turn_rad_s")) < 0.02
    assert 0.2 < rows[(0.6, 0.0, 0.0, 0.6)]["forward_m_s"] < rows[(1.0, 0.0, 0.0, 1.0)]["forward_m_s"]
    assert rows[(1.0, 0.0, 0.0, 1.0)]["forward_m_s"] > 0.5
    moves = [(0.6, 0.0, 0.0, 0.6), (1.0, 0.0, 0.0, 1.0), (0.0, 0.0, 0.5, 1.0), (0.0, 0.0, -0.5, 1.0), (0.0, 0.5, 0.0, 1.0)]
    assert all(rows[m]["falls"] == 0 for m in moves)
    left, right = rows[(0.0, 0.0, -0.5, 1.0)]["sideways_m_s"], rows[(0.0, 0.0, 0.5, 1.0)]["sideways_m_s"]
    assert min(abs(left), abs(right)) > 0.2 and left * right < 0  # either way by the lateral swing's sign
    turns = rows[(0.0, 0.5, 0.0, 1.0)]["turn_rad_s"], rows[(0.0, -0.5, 0.0, 1.0)]["turn_rad_s"]
    assert min(map(abs, turns)) > 0.3 and turns[0] * turns[1] < 0
    assert "| swing | turn | lateral | lift |" in capsys.readouterr().out


def test_pretraining_through_the_gait_generator_is_evaluated_and_resumed_with_it(tmp_path, capsys):
    from train.pretrain import main

    args = ["--agent", "go2ar", "--scenes", "handshake", "--worlds", "2", "--out", str(tmp_path), "--no-progress"]
    # a body with a gait pretrains through its generator after a warm start unless told otherwise
    main([*args, "--iterations", "1", "--eval-worlds", "2", "--eval-seconds", "0.1"])
    saved = torch.load(tmp_path / "low_level.pt", weights_only=False)
    assert saved["action_dim"] == get_embodiment("go2ar").action_dim + 4 and saved["gait_generator"] is True
    run = torch.load(tmp_path / "checkpoint.pt", weights_only=False)["run"]
    assert (run["gait_generator"], run["warm_start"]) == (True, True)
    assert "hindsight warm start: " in capsys.readouterr().err
    assert json.loads((tmp_path / "evaluation.json").read_text())["steps"] == 6  # rebuilt with the generator
    main([*args, "--iterations", "2", "--resume", "--no-eval", "--no-gait-generator"])  # a resumed run keeps its own
    resumed = torch.load(tmp_path / "low_level.pt", weights_only=False)
    assert (resumed["iteration"], resumed["gait_generator"]) == (2, True)
    err = capsys.readouterr().err
    assert "resuming" in err and "hindsight warm start" not in err


def test_pretraining_a_body_with_a_gait_without_its_generator_skips_the_warm_start(tmp_path, capsys):
    from train.pretrain import main

    main(["--agent", "go2ar", "--scenes", "handshake", "--worlds", "2", "--out", str(tmp_path), "--no-progress", "--iterations", "1",
          "--no-eval", "--no-gait-generator"])  # fmt: skip
    saved = torch.load(tmp_path / "low_level.pt", weights_only=False)
    run = torch.load(tmp_path / "checkpoint.pt", weights_only=False)["run"]
    assert saved["action_dim"] == get_embodiment("go2ar").action_dim and saved["gait_generator"] is False
    assert (run["gait_generator"], run["warm_start"], run["worlds"]) == (False, False, 2)
    assert "hindsight warm start" not in capsys.readouterr().err


def test_a_transfer_run_records_its_gait_generator_and_its_policy_acts_through_it(tmp_path):
    import train.transfer as transfer
    from buddy_warp.pipeline import RunFolder

    out = tmp_path / "run"
    transfer.main(["--scene", "circling", "--agents", "go2ar,go2ar", "--gait-generator", "--worlds", "2", "--iterations", "1",
                   "--pretrained", "none", "--out", str(out), "--no-eval", "--no-progress"])  # fmt: skip
    assert RunFolder(out).env_config().gait_generator is True
    policy = torch.load(out / "checkpoint.pt", weights_only=False)["policy"]
    assert policy["low_level.go2ar.log_std"].shape == (get_embodiment("go2ar").action_dim + 4,)


def test_a_transfer_acts_through_the_generator_its_pretrained_low_level_was_trained_through(tmp_path):
    from buddy_warp.pipeline import pretrained_gait_generator
    from buddy_warp.pretraining import save_low_level
    from buddy_warp.rl.modules import PrivilegedImitationPolicy

    def low_level(name: str, generator: bool):
        path = tmp_path / f"{name}-{generator}.pt"
        save_low_level(path, PrivilegedImitationPolicy(name, 2, 25, 9, 6, 68), name, iteration=1, tracking=0.0,
                       gait_generator=generator)  # fmt: skip
        return path

    on, lines = pretrained_gait_generator({"go2ar": low_level("go2ar", True), "stretch": low_level("stretch", False)}, False)
    assert on and len(lines) == 1 and "go2ar" in lines[0]
    assert pretrained_gait_generator({"go2ar": low_level("go2ar", False)}, False) == (False, [])
    assert pretrained_gait_generator({"go2ar": tmp_path / "absent.pt"}, True) == (True, [])
    # a body without a gait has no generator to disagree with
    assert pretrained_gait_generator({"stretch": low_level("stretch", False)}, True) == (True, [])
    with pytest.raises(BuddyError, match="trained without it"):
        pretrained_gait_generator({"go2ar": low_level("go2ar", False)}, True)
