"""The learning system: PPO learns a small control task, GAE and the normaliser match NumPy,
the hierarchy shares low levels by morphology, checkpoints round-trip, the transfer CLI works."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from buddy_warp import pipeline
from buddy_warp.embodiments import get_embodiment
from buddy_warp.env import EnvConfig
from buddy_warp.errors import BuddyError
from buddy_warp.rl import (
    HierarchicalActorCritic,
    OnPolicyRunner,
    PolicyConfig,
    PPOConfig,
    RunnerConfig,
    RunningNormalizer,
    compute_gae,
    evaluate_episodes,
)

torch.set_num_threads(1)

SMALL_POLICY = PolicyConfig(latent_dim=8, high_level_hidden=(64,), low_level_hidden=(64, 64), critic_hidden=(64, 64))


class PointMassPair:
    """Two point masses in the unit square, each pushed by its action toward its own random goal;
    reward = minus the mean distance to the goals; 50-step episodes that end by time-out.
    Same interface as ``buddy_warp.env.InteractionEnv``."""

    obs_dims = (6, 6)
    action_dims = (2, 2)
    critic_obs_dim = 12

    def __init__(self, num_worlds: int, seed: int = 0, horizon: int = 50) -> None:
        self.num_worlds, self.horizon = num_worlds, horizon
        self.generator = torch.Generator().manual_seed(seed)
        self.pos = torch.zeros(num_worlds, 2, 2)
        self.vel = torch.zeros(num_worlds, 2, 2)
        self.goal = torch.zeros(num_worlds, 2, 2)
        self.t = torch.zeros(num_worlds, dtype=torch.long)

    def _reset(self, mask: torch.Tensor) -> None:
        n = int(mask.sum())
        self.pos[mask] = torch.rand(n, 2, 2, generator=self.generator) * 2 - 1
        self.goal[mask] = torch.rand(n, 2, 2, generator=self.generator) * 2 - 1
        self.vel[mask] = 0.0
        self.t[mask] = 0

    def _obs(self) -> dict:
        per = torch.cat([self.pos, self.vel, self.goal], dim=-1)
        return {"agent": [per[:, 0], per[:, 1]], "critic": per.reshape(self.num_worlds, -1)}

    def reset(self) -> dict:
        self._reset(torch.ones(self.num_worlds, dtype=torch.bool))
        return self._obs()

    def step(self, actions: list[torch.Tensor]):
        self.vel = 0.8 * self.vel + 0.2 * torch.stack(actions, dim=1)
        self.pos = self.pos + 0.2 * self.vel
        reward = -(self.pos - self.goal).norm(dim=-1).mean(-1)
        self.t += 1
        time_out = self.t >= self.horizon
        self._reset(time_out)
        return self._obs(), reward, time_out.clone(), {"time_out": time_out, "r_ic": reward}


def make_policy(env) -> HierarchicalActorCritic:
    return HierarchicalActorCritic(("point", "point"), env.obs_dims, env.action_dims, env.critic_obs_dim, SMALL_POLICY)


def test_ppo_learns_point_mass_reaching_far_better_than_zero_action():
    torch.manual_seed(0)
    env = PointMassPair(64, seed=0)
    policy = make_policy(env)
    runner = OnPolicyRunner(env, policy, PPOConfig(steps_per_iteration=25, learning_rate=1e-3), RunnerConfig(iterations=40))
    runner.learn(progress=False)
    zero = evaluate_episodes(PointMassPair(64, seed=7), lambda obs: [torch.zeros(64, 2)] * 2, episodes=64)
    trained = evaluate_episodes(
        PointMassPair(64, seed=7),
        lambda obs: policy.split_actions(policy.act(torch.cat(obs["agent"], -1), deterministic=True).clamp(-1, 1)),
        episodes=64,
    )
    # zero action stays at the start, ~1 m from the goal on average; a reaching policy closes most of it
    assert zero["r_ic_per_step"] < -0.8
    assert trained["r_ic_per_step"] > 0.5 * zero["r_ic_per_step"]


def gae_reference(rewards, values, dones, time_outs, last_values, gamma, lam):
    """Float64 NumPy GAE as the forward sum A_t = sum_l (gamma lam)^l delta_{t+l} within the episode."""
    steps, worlds = rewards.shape
    adv = np.zeros((steps, worlds))
    for w in range(worlds):
        deltas = np.zeros(steps)
        for t in range(steps):
            if dones[t, w]:
                # a time-out is cut, not terminal: the value of the cut state stands in for the future
                future = gamma * values[t, w] if time_outs[t, w] else 0.0
            else:
                future = gamma * (values[t + 1, w] if t + 1 < steps else last_values[w])
            deltas[t] = rewards[t, w] + future - values[t, w]
        for t in range(steps):
            total, factor = 0.0, 1.0
            for u in range(t, steps):
                total += factor * deltas[u]
                if dones[u, w]:
                    break
                factor *= gamma * lam
            adv[t, w] = total
    return adv, adv + values


def test_gae_matches_numpy_reference_with_falls_and_time_outs():
    rng = np.random.default_rng(3)
    steps, worlds = 12, 5
    rewards = rng.normal(size=(steps, worlds))
    values = rng.normal(size=(steps, worlds))
    last_values = rng.normal(size=worlds)
    dones = rng.random((steps, worlds)) < 0.25
    time_outs = dones & (rng.random((steps, worlds)) < 0.5)
    assert time_outs.any() and (dones & ~time_outs).any()
    ref_adv, ref_ret = gae_reference(rewards, values, dones, time_outs, last_values, 0.97, 0.9)
    adv, ret = compute_gae(*(torch.as_tensor(a) for a in (rewards, values, dones, time_outs, last_values)), 0.97, 0.9)
    np.testing.assert_allclose(adv.numpy(), ref_adv, rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(ret.numpy(), ref_ret, rtol=1e-10, atol=1e-10)


def test_normalizer_statistics_match_numpy_over_uneven_batches():
    rng = np.random.default_rng(1)
    batches = [rng.normal(loc=3.0, scale=[0.5, 2.0, 7.0], size=(n, 3)) for n in (1, 17, 250, 4)]
    norm = RunningNormalizer(3)
    for b in batches:
        norm.update(torch.as_tensor(b, dtype=torch.float32))
    everything = np.concatenate(batches).astype(np.float32).astype(np.float64)
    np.testing.assert_allclose(norm.mean.numpy(), everything.mean(0), rtol=1e-9)
    np.testing.assert_allclose(norm.var.numpy(), everything.var(0), rtol=1e-9)
    assert norm.count.item() == len(everything)
    x = torch.as_tensor(everything[:5], dtype=torch.float32)
    expected = (everything[:5] - everything.mean(0)) / np.sqrt(everything.var(0) + norm.epsilon)
    np.testing.assert_allclose(norm(x).numpy(), expected, rtol=1e-5, atol=1e-5)


def test_normalizer_does_not_blow_up_an_input_that_barely_varied():
    norm = RunningNormalizer(2)
    norm.update(torch.tensor([[1.0, 0.0], [1.0, 2.0], [1.0 + 1e-6, 4.0]]))
    out = norm(torch.tensor([[1.001, 2.0]]))
    # the near-constant input's 1e-3 change is scaled by at most 1/sqrt(epsilon), far below the clip
    assert 0.0 < out[0, 0].item() <= 1e-3 / norm.epsilon**0.5 + 1e-6
    assert out[0, 1].item() == pytest.approx(0.0, abs=1e-6)


def test_same_morphology_characters_share_one_low_level_and_different_ones_do_not():
    same = HierarchicalActorCritic(("stretch", "stretch"), (10, 10), (4, 4), 30, SMALL_POLICY)
    assert same.low_level_of(0) is same.low_level_of(1)
    assert same.low_level_of(0).net[0].weight is same.low_level_of(1).net[0].weight
    assert len(same.low_level) == 1
    mixed = HierarchicalActorCritic(("humanoid", "go2ar"), (12, 9), (5, 3), 30, SMALL_POLICY)
    assert mixed.low_level_of(0) is not mixed.low_level_of(1)
    ids_a = {id(p) for p in mixed.low_level_of(0).parameters()}
    ids_b = {id(p) for p in mixed.low_level_of(1).parameters()}
    assert not ids_a & ids_b
    # the shared module really drives both characters: a gradient from either reaches it
    obs = torch.randn(3, 20)
    mean, _ = same.action_mean_and_std(obs)
    mean[:, 4:].sum().backward()
    assert same.low_level_of(0).net[-1].weight.grad.abs().sum() > 0


def test_a_body_that_declares_an_exploration_std_starts_from_it_the_others_from_the_default():
    from buddy_warp.embodiments import get_embodiment

    assert get_embodiment("stretch").exploration_std_array is None
    per_joint = [0.05, 0.2, 0.05, 0.2, 0.1]
    mixed = HierarchicalActorCritic(("humanoid", "stretch"), (12, 9), (5, 3), 30, SMALL_POLICY, init_stds={"humanoid": per_joint})
    _, std = mixed.action_mean_and_std(torch.randn(2, 21))
    np.testing.assert_allclose(std[:, :5].detach().numpy(), np.broadcast_to(per_joint, (2, 5)), rtol=1e-6)
    np.testing.assert_allclose(std[:, 5:].detach().numpy(), np.exp(SMALL_POLICY.init_log_std), rtol=1e-6)
    one = HierarchicalActorCritic(("humanoid", "stretch"), (12, 9), (5, 3), 30, SMALL_POLICY, init_stds={"stretch": 0.3})
    np.testing.assert_allclose(one.action_mean_and_std(torch.randn(2, 21))[1][:, 5:].detach().numpy(), 0.3, rtol=1e-6)


def test_the_humans_explore_with_their_arms_four_times_wider_than_with_legs_and_trunk():
    from buddy_warp.embodiments import get_embodiment
    from buddy_warp.embodiments.catalog import describe

    for name in ("humanoid", "child"):
        body = get_embodiment(name)
        std = body.exploration_std_array
        names = [j.name for j in body.actuated_joints]
        assert std.shape == (body.action_dim,)
        arm = np.array([any(p in n for p in ("collar", "shoulder", "elbow", "wrist")) for n in names])
        assert arm.sum() == 24  # collar, shoulder, elbow and wrist, three hinges each, both sides
        np.testing.assert_array_equal(std[arm], 0.2)
        np.testing.assert_array_equal(std[~arm], 0.05)
        listed = {j["name"]: j["exploration_std"] for j in describe(body)["actuated_joints"]}
        assert listed["r_elbow_y"] == 0.2 and listed["l_ankle_x"] == 0.05
    assert all(j["exploration_std"] is None for j in describe(get_embodiment("stretch"))["actuated_joints"])
    # the transfer's hierarchy starts each body's low level from its declared stds
    from types import SimpleNamespace

    from buddy_warp import pipeline

    bodies = (get_embodiment("humanoid"), get_embodiment("stretch"))
    dims = tuple(b.action_dim for b in bodies)
    env = SimpleNamespace(embodiments=bodies, obs_dims=(300, 100), action_dims=dims, critic_obs_dim=400,
                          exploration_std=lambda a: bodies[a].exploration_std_array, proprioceptive_dim=lambda a: 13 + 2 * dims[a])
    policy = pipeline.make_policy(env, ("humanoid", "stretch"), SMALL_POLICY)
    np.testing.assert_allclose(policy.low_level["humanoid"].log_std.exp().detach().numpy(), bodies[0].exploration_std_array, rtol=1e-6)
    np.testing.assert_allclose(policy.low_level["stretch"].log_std.exp().detach().numpy(), np.exp(SMALL_POLICY.init_log_std), rtol=1e-6)


def test_checkpoint_resume_restores_iteration_optimizer_and_normalizer(tmp_path):
    torch.manual_seed(0)
    env = PointMassPair(16)
    runner = OnPolicyRunner(env, make_policy(env), PPOConfig(steps_per_iteration=8), RunnerConfig(iterations=2), out_dir=tmp_path)
    runner.learn(progress=False)
    assert (tmp_path / "checkpoint.pt").is_file() and (tmp_path / "metrics.csv").is_file()
    resumed = OnPolicyRunner(env, make_policy(env), PPOConfig(steps_per_iteration=8), RunnerConfig(iterations=3), out_dir=tmp_path)
    resumed.load(tmp_path / "checkpoint.pt")
    assert resumed.iteration == 2 and resumed.total_steps == runner.total_steps
    assert resumed.ppo.learning_rate == runner.ppo.learning_rate
    before = runner.policy.state_dict()
    for key, value in resumed.policy.state_dict().items():
        assert torch.equal(value, before[key]), key
    assert resumed.policy.low_level["point"].obs_normalizer.count.item() == 2 * 8 * 16 * 2
    old_opt, new_opt = runner.ppo.optimizer.state_dict()["state"], resumed.ppo.optimizer.state_dict()["state"]
    assert old_opt.keys() == new_opt.keys() and len(old_opt) > 0
    for k in old_opt:
        assert torch.equal(old_opt[k]["exp_avg"], new_opt[k]["exp_avg"])
        assert torch.equal(old_opt[k]["exp_avg_sq"], new_opt[k]["exp_avg_sq"])
    resumed.learn(progress=False)
    assert resumed.iteration == 3
    assert [row["iteration"] for row in resumed.history] == [1, 2, 3]
    lines = (tmp_path / "metrics.csv").read_text().splitlines()
    assert len(lines) == 4 and lines[0].startswith("iteration,")
    # TensorBoard holds exactly the CSV's rows: the resumed run replaced, not duplicated, 1 and 2
    runner.close()
    resumed.close()
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = EventAccumulator(str(tmp_path / "tensorboard"))
    events.Reload()
    for key in ("mean_reward", "policy_loss", "total_steps"):
        scalars = events.Scalars(f"train/{key}")
        assert [s.step for s in scalars] == [1, 2, 3], key
        np.testing.assert_allclose([s.value for s in scalars], [row[key] for row in resumed.history], rtol=1e-6)


@pytest.mark.parametrize(
    "argv",
    [
        ["--worlds", "0"],
        ["--scene", "no-such-scene"],
        ["--agents", "stretch"],
        ["--agents", "stretch,no-such-body"],
        ["--iterations", "0"],
        ["--eig", "no-such-eig.npz"],
    ],
)
def test_transfer_cli_bad_input_is_one_line_and_exit_2(argv, capsys, tmp_path):
    from train.transfer import main

    with pytest.raises(SystemExit) as exc:
        main([*argv, "--out", str(tmp_path / "run")])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ")
    assert not (tmp_path / "run").exists()


def test_the_default_budget_is_iterations_on_the_cpu_and_the_minutes_left_on_cuda():
    assert pipeline.default_budget("cpu", 1.5) == (pipeline.DEFAULT_CPU_ITERATIONS, None)
    left = pipeline.DEFAULT_TOTAL_MINUTES - pipeline.EVALUATION_RESERVE_MINUTES - 1.5
    assert pipeline.default_budget("cuda", 1.5) == (None, left)
    # a build that took longer than the whole budget still trains the minimum
    assert pipeline.default_budget("cuda:0", 60.0) == (None, pipeline.MIN_DEFAULT_TRAINING_MINUTES)


def test_tiny_transfer_run_through_the_real_env_resumes_and_evaluates(tmp_path, monkeypatch):
    """Once, small: 2 worlds, 1 + 1 iterations of the CLI (the second by --resume), then the evaluation.
    The graph is the placeholder graph so the test does not train the embedding."""
    import json

    import train.transfer as transfer
    from buddy_warp.evaluation import evaluate_run
    from buddy_warp.pipeline import placeholder_graph

    monkeypatch.setattr(transfer, "graph_for_clip", lambda clip, **kwargs: (placeholder_graph(clip), "placeholder"))
    # no budget given: the CPU's default, a number of iterations (made 1 here)
    monkeypatch.setattr(pipeline, "DEFAULT_CPU_ITERATIONS", 1)
    out = tmp_path / "run"
    common = ["--scene", "circling", "--worlds", "2", "--out", str(out), "--no-eval", "--no-progress"]
    transfer.main(common)
    first = torch.load(out / "checkpoint.pt", weights_only=False)
    assert first["iteration"] == 1 and first["run"]["agents"] == ["stretch", "stretch"]
    assert json.loads((out / "run.json").read_text())["budget"] == {"iterations": 1, "minutes": None}
    transfer.main([*common, "--iterations", "2", "--resume"])
    second = torch.load(out / "checkpoint.pt", weights_only=False)
    assert second["iteration"] == 2 and [r["iteration"] for r in second["history"]] == [1, 2]
    assert second["total_steps"] == 2 * 2 * PPOConfig().steps_per_iteration
    # the optimiser state continued rather than restarted: Adam's step count covers both iterations
    c = PPOConfig()
    adam_steps = next(iter(second["optimizer"]["state"].values()))["step"]
    assert int(adam_steps) == 2 * c.epochs * c.minibatches

    report = evaluate_run(out, episodes=2, json_path=tmp_path / "eval.json")
    written = json.loads((tmp_path / "eval.json").read_text())
    assert written["interaction_reward"] == report["interaction_reward"]
    assert {"policy", "zero_action"} <= set(written["interaction_reward"])
    for value in written["interaction_reward"].values():
        assert 0.0 <= value <= 1.0
    assert (out / "learning_curves.png").is_file()
    # the run records the env's configuration, and the evaluation rebuilt the env from it
    recorded = json.loads((out / "run.json").read_text())["env_config"]
    assert recorded["episode_seconds"] == EnvConfig().episode_seconds and recorded["physics"] == "mujoco_c"


def test_pretrained_low_level_loads_into_the_transfer_hierarchy_and_the_encoder_stays_behind(tmp_path):
    from buddy_warp.pipeline import load_pretrained_low_levels
    from buddy_warp.pretraining import save_low_level
    from buddy_warp.rl.modules import PrivilegedImitationPolicy

    torch.manual_seed(0)
    pretrained = PrivilegedImitationPolicy("stretch", 2, 25, 9, 6, 68)
    pretrained.update_normalizers(torch.randn(40, 68) * 3 + 1, torch.randn(40, 68))
    save_low_level(tmp_path / "low_level.pt", pretrained, "stretch", iteration=3, tracking=0.5)
    saved = torch.load(tmp_path / "low_level.pt", weights_only=False)
    assert not any(key.startswith("encoder") for key in saved["low_level"])

    transfer = HierarchicalActorCritic(("stretch", "go2ar"), (60, 70), (6, 8), 130, low_level_obs_dims=(25, 30))
    obs = torch.randn(64, 130) * 3

    def pre_activation() -> torch.Tensor:
        high_in = torch.cat([norm(o) for norm, o in zip(transfer.obs_normalizers, transfer.split_obs(obs))], dim=-1)
        return transfer.high_level(high_in).detach()

    fresh = pre_activation()
    assert torch.tanh(fresh).abs().max() > 0.5  # a fresh high level commands arbitrary latents
    lines = load_pretrained_low_levels(transfer, {"stretch": tmp_path / "low_level.pt", "go2ar": tmp_path / "missing.pt"})
    # ... and from pretrained low levels it starts near the centre of their latent space: the
    # output layer a hundredth of the fresh one's, no bias
    torch.testing.assert_close(pre_activation(), 0.01 * (fresh - transfer.high_level[-1].bias.detach()))
    assert torch.tanh(pre_activation()).abs().max() < 0.1
    assert "loaded" in lines[0] and "from scratch" in lines[1]
    for key, value in pretrained.low.state_dict().items():
        assert torch.equal(transfer.low_level["stretch"].state_dict()[key], value), key
    assert transfer.low_level["stretch"].obs_normalizer.count.item() == 80


def test_pretrained_none_trains_every_low_level_from_scratch_and_a_missing_file_is_one_clear_error(tmp_path, monkeypatch):
    from buddy_warp.pipeline import load_pretrained_low_levels, pretrained_paths, shipped_pretrained_path
    from buddy_warp.pretraining import save_low_level
    from buddy_warp.rl.modules import PrivilegedImitationPolicy

    monkeypatch.chdir(tmp_path)  # no low level of the user's own: the humanoid's shipped one is the default
    assert pretrained_paths(None, ("stretch", "humanoid")) == {
        "stretch": Path("runs/pretrain-stretch/low_level.pt"), "humanoid": shipped_pretrained_path("humanoid")}  # fmt: skip
    assert pretrained_paths("none", ("stretch", "go2ar")) == {}
    transfer = HierarchicalActorCritic(("stretch", "stretch"), (60, 60), (6, 6), 120, low_level_obs_dims=(25, 25))
    before = {k: v.clone() for k, v in transfer.state_dict().items()}
    assert load_pretrained_low_levels(transfer, {}) == ["stretch: low level trained from scratch (--pretrained none)"]
    for key, value in transfer.state_dict().items():  # the high level too: nothing loaded, nothing changed
        assert torch.equal(value, before[key]), key
    save_low_level(tmp_path / "s.pt", PrivilegedImitationPolicy("stretch", 2, 25, 9, 6, 68), "stretch", iteration=1, tracking=0.0)
    assert pretrained_paths(f"{tmp_path / 's.pt'}", ("stretch", "stretch")) == {"stretch": tmp_path / "s.pt"}
    with pytest.raises(BuddyError, match=f"--pretrained {tmp_path / 'gone.pt'}: no such file"):
        pretrained_paths(str(tmp_path / "gone.pt"), ("stretch", "stretch"))


def test_the_user_s_own_low_level_comes_before_the_shipped_one_and_one_of_another_body_version_is_refused(
    tmp_path, monkeypatch, capsys
):
    import shutil

    from buddy_warp import pipeline
    from buddy_warp.pretraining import save_low_level, ship_low_level
    from buddy_warp.rl.modules import PrivilegedImitationPolicy
    from train.pretrain import main

    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(pipeline, "SHIPPED_LOW_LEVELS", tmp_path / "shipped")
    own = pipeline.own_pretrained_path("stretch")
    assert pipeline.default_pretrained_path("stretch") == own  # neither exists: from scratch
    (tmp_path / "run").mkdir()
    save_low_level(tmp_path / "run" / "low_level.pt", PrivilegedImitationPolicy("stretch", 2, 25, 9, 6, 68), "stretch", 1, 0.0)
    main(["--agent", "stretch", "--out", str(tmp_path / "run"), "--ship"])
    shipped = tmp_path / "shipped" / "stretch.pt"
    assert capsys.readouterr().out.strip().endswith(f"as {shipped}")
    assert pipeline.default_pretrained_path("stretch") == shipped
    transfer = HierarchicalActorCritic(("stretch", "stretch"), (60, 60), (6, 6), 120, low_level_obs_dims=(25, 25))
    assert pipeline.load_pretrained_low_levels(transfer, {"stretch": shipped}) == [f"stretch: loaded the shipped low level {shipped}"]
    own.parent.mkdir(parents=True)
    shutil.copy(shipped, own)
    assert pipeline.default_pretrained_path("stretch") == own
    own.unlink()
    # shipped for --pretrained FILE alone: no default, still loaded where named
    main(["--agent", "stretch", "--out", str(tmp_path / "run"), "--ship", "explicit"])
    assert capsys.readouterr().out.strip().endswith("(for --pretrained FILE alone)")
    assert pipeline.default_pretrained_path("stretch") == own
    assert pipeline.load_pretrained_low_levels(transfer, {"stretch": shipped}) == [f"stretch: loaded the shipped low level {shipped}"]
    main(["--agent", "stretch", "--out", str(tmp_path / "run"), "--ship"])
    # trained on another version of the body: the shipped one is passed over, a named one refused
    state = torch.load(shipped, weights_only=False)
    assert state["body_key"] == get_embodiment("stretch").content_key
    state["body_key"] = "0" * 16
    torch.save(state, shipped)
    assert pipeline.default_pretrained_path("stretch") == own
    with pytest.raises(BuddyError, match=f"{shipped}: pretrained on another version of the stretch body"):
        pipeline.load_pretrained_low_levels(transfer, {"stretch": shipped})
    with pytest.raises(BuddyError, match="another version of the stretch body"):
        ship_low_level(shipped, "stretch")
    with pytest.raises(BuddyError, match="a low level of 'stretch', not of --agent go2ar"):
        ship_low_level(tmp_path / "run" / "low_level.pt", "go2ar")
    with pytest.raises(BuddyError, match="no low level to ship"):
        ship_low_level(tmp_path / "nothing.pt", "stretch")


def test_a_body_that_keeps_its_pretrained_low_level_keeps_it_through_training_and_resume(tmp_path, monkeypatch):
    """The humanoid declares ``fine_tune_pretrained=False``: in a transfer its loaded low level
    stays bit for bit as pretrained over iterations and a resume, while the Stretch's trains."""
    import json

    import train.transfer as transfer
    from buddy_warp.env import ROOT_STATE_DIM
    from buddy_warp.pipeline import placeholder_graph
    from buddy_warp.pretraining import save_low_level
    from buddy_warp.rl.modules import PrivilegedImitationPolicy

    torch.manual_seed(0)
    pretrained = PrivilegedImitationPolicy("humanoid", 2, ROOT_STATE_DIM + 2 * 63, 9, 63, 40)
    save_low_level(tmp_path / "humanoid.pt", pretrained, "humanoid", iteration=1, tracking=0.5)
    monkeypatch.setattr(transfer, "graph_for_clip", lambda clip, **kwargs: (placeholder_graph(clip), "placeholder"))
    out = tmp_path / "run"
    common = ["--scene", "handshake", "--agents", "humanoid,stretch", "--worlds", "2", "--out", str(out), "--no-eval",
              "--no-progress", "--pretrained", str(tmp_path / "humanoid.pt")]  # fmt: skip
    transfer.main([*common, "--iterations", "1"])
    first = torch.load(out / "checkpoint.pt", weights_only=False)["policy"]
    transfer.main([*common, "--iterations", "2", "--resume"])
    second = torch.load(out / "checkpoint.pt", weights_only=False)["policy"]
    run = json.loads((out / "run.json").read_text())
    assert run["fixed_low_levels"] == ["humanoid"]
    assert any("humanoid: loaded pretrained low level" in line and "kept as pretrained" in line for line in run["low_level"])
    for key, value in pretrained.low.state_dict().items():
        if "normalizer" not in key:  # the observation statistics go on gathering the transfer's
            assert torch.equal(second[f"low_level.humanoid.{key}"], value), key
    assert not torch.equal(first["low_level.stretch.net.0.weight"], second["low_level.stretch.net.0.weight"])
    assert not torch.equal(first["high_level.0.weight"], second["high_level.0.weight"])


def test_the_rest_latent_is_the_encoder_at_the_rest_command_and_the_high_level_is_fitted_to_it():
    from buddy_warp.rl.modules import PrivilegedImitationPolicy
    from buddy_warp.rl.rest import fit_high_level_at_rest, rest_latent, rest_state

    torch.manual_seed(0)
    pretrained = PrivilegedImitationPolicy("point", 2, 6, 3, 2, 18, SMALL_POLICY)
    pretrained.update_normalizers(torch.randn(256, 18) * 2 + 1, torch.randn(256, 18))
    command = torch.tensor([0.0, 0.0, 0.7])
    rest = rest_latent(rest_state(pretrained, command, SMALL_POLICY.high_level_hidden), 6, SMALL_POLICY.latent_dim)
    own = torch.randn(32, 6)
    with torch.no_grad():
        expected = torch.tanh(pretrained.encoder(torch.cat([own, pretrained.reference_normalizer(command.expand(32, -1))], -1)))
        torch.testing.assert_close(rest(own), expected)

    # a mixed pair: character 0's morphology has a rest latent, character 1's does not (latent 0)
    env = PointMassPair(64, seed=0)
    policy = HierarchicalActorCritic(("point", "other"), env.obs_dims, env.action_dims, env.critic_obs_dim, SMALL_POLICY)
    policy.low_level["point"].load_state_dict(pretrained.low.state_dict())
    fresh = PointMassPair(64, seed=1).reset()  # states the fit never saw

    def latent_errors() -> tuple[float, float]:
        with torch.no_grad():
            high_in = torch.cat([norm(o) for norm, o in zip(policy.obs_normalizers, fresh["agent"])], dim=-1)
            latents = torch.tanh(policy.high_level(high_in)).split(SMALL_POLICY.latent_dim, dim=-1)
            target = rest(policy.low_level["point"].obs_normalizer(fresh["agent"][0]))
        return float((latents[0] - target).abs().mean()), float(latents[1].abs().mean())

    before = latent_errors()
    figures = fit_high_level_at_rest(env, policy, {"point": rest}, steps=20, updates=400)
    assert figures["samples"] == 20 * 64 and figures["last_error"] < 0.1 * figures["first_error"]
    assert policy.obs_normalizers[0].count.item() == 20 * 64
    after = latent_errors()
    assert after[0] < 0.2 * before[0] and after[1] < 0.2 * before[1]


class _DistancesEnv:
    """Steps that report given graph distances and a reward of 0."""

    def __init__(self, d_l, d_ed, d_cp):
        from kernels.rewards import RewardWeights

        self.reward_weights = RewardWeights()
        self.info = {"d_l": torch.tensor(d_l), "d_ed": torch.tensor(d_ed), "d_cp": torch.tensor(d_cp)}

    def step(self, actions):
        return {}, torch.zeros(len(self.info["d_l"])), torch.zeros(len(self.info["d_l"]), dtype=torch.bool), self.info


def test_the_shaping_is_linear_in_the_distances_up_to_its_knee_and_never_flat_beyond():
    from buddy_warp.rl.shaping import OFFSET, TAIL, ShapedInteractionReward

    knee = OFFSET - TAIL
    rng = np.random.default_rng(3)
    n = 64
    d_l, d_ed, d_cp = 30 * rng.uniform(0, 1, n) ** 2, rng.uniform(0, 1, n), rng.uniform(0, 5, n)
    shaped = ShapedInteractionReward(_DistancesEnv(d_l, d_ed, d_cp), weight=0.1)
    _, reward, _, _ = shaped.step([])
    w = shaped.env.reward_weights
    log_main = w.w_l * d_l + w.w_ed * d_ed + w.w_cp * d_cp
    assert (log_main < knee).any() and (log_main > knee + 4 * TAIL).any()
    expected = [0.1 * ((OFFSET - x) if x <= knee else TAIL / (1.0 + (x - knee) / TAIL)) for x in log_main]
    np.testing.assert_allclose(reward.numpy(), expected, rtol=1e-6)
    assert (reward > 0).all()
    # strictly decreasing, its slope continuous at the knee and nowhere zero
    x = torch.linspace(0.0, 60.0, 1201, dtype=torch.float64)
    zeros = np.zeros(len(x))
    _, along, _, _ = ShapedInteractionReward(_DistancesEnv(x.numpy(), zeros, zeros), weight=1.0).step([])
    slope = torch.diff(along.double()) / torch.diff(w.w_l * x)
    assert (slope < 0).all()
    h = 1e-4
    at = np.array([knee - 2 * h, knee - h, knee + h, knee + 2 * h]) / w.w_l
    _, near, _, _ = ShapedInteractionReward(_DistancesEnv(at, np.zeros(4), np.zeros(4)), weight=1.0).step([])
    left, right = (near[1] - near[0]) / h, (near[3] - near[2]) / h
    assert float(left) == pytest.approx(-1.0, rel=1e-3) and float(right) == pytest.approx(-1.0, rel=1e-3)


def test_a_go2ar_pair_standing_still_gets_a_shaping_gradient():
    """Two go2ar on the handshake's shipped graph, under the zero action: in almost every step the
    shaping's slope is at least a quarter of its linear part's (log_main below its offset), so it ranks
    their motions where r_ic is nearly flat."""
    import scenes
    from buddy_warp.embedding import graph_for_clip
    from buddy_warp.rl.shaping import OFFSET

    graph, _ = graph_for_clip(scenes.generate("handshake"), progress=False)
    env = pipeline.make_env(("go2ar", "go2ar"), graph, 8, "cpu", seed=0)
    env.reset()
    zero = [torch.zeros(8, d) for d in env.action_dims]
    w = env.reward_weights
    log_main = []
    for _ in range(30):
        _, _, _, info = env.step(zero)
        log_main.append(w.w_l * info["d_l"] + w.w_ed * info["d_ed"] + w.w_cp * info["d_cp"])
    assert float((torch.stack(log_main) < OFFSET).float().mean()) > 0.9
