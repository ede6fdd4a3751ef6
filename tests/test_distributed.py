"""Data-parallel training on two CPU processes with gloo, the path that torchrun runs with one rank
per GPU and NCCL: each rank's backend and device, bit-identical parameters and observation
statistics after an update on different data, per-rank exploration, and a torchrun run that
resumes on one process and then on two again."""

from __future__ import annotations

import csv
import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch
import torch.multiprocessing as mp

from buddy_warp import pipeline
from buddy_warp.errors import BuddyError
from buddy_warp.rl import (
    PPO,
    HierarchicalActorCritic,
    OnPolicyRunner,
    PolicyConfig,
    PPOConfig,
    RolloutStorage,
    RunnerConfig,
    RunningNormalizer,
)

REPO = Path(__file__).resolve().parents[1]
WORLDS = 3
#: seconds a two-process launch may take before the test ends it as hung
LAUNCH_TIMEOUT_S = 240
TINY_POLICY = PolicyConfig(latent_dim=4, high_level_hidden=(16,), low_level_hidden=(16,), critic_hidden=(16,))
# one minibatch, a learning rate pinned by its adaptive bounds and no effective gradient clipping:
# the update is exactly one Adam step on the (rank-averaged) gradient
ONE_STEP = PPOConfig(
    steps_per_iteration=4, epochs=1, minibatches=1,
    learning_rate=1e-3, min_learning_rate=1e-3, max_learning_rate=1e-3, max_grad_norm=1e9,
)  # fmt: skip
#: the storage fields a PPO update reads
UPDATE_FIELDS = ("actor_obs", "critic_obs", "actions", "action_means", "action_stds", "log_probs", "values", "advantages", "returns")


def tiny_policy() -> HierarchicalActorCritic:
    return HierarchicalActorCritic(("point", "point"), (2, 2), (2, 2), 4, TINY_POLICY)


def tiny_rollout(policy: HierarchicalActorCritic, seed: int) -> RolloutStorage:
    """A rollout of made-up observations and rewards (``seed`` draws them) acted on by ``policy``."""
    g = torch.Generator().manual_seed(seed)
    storage = RolloutStorage(ONE_STEP.steps_per_iteration, WORLDS, 4, 4, 4)
    never = torch.zeros(WORLDS, dtype=torch.bool)
    for _ in range(storage.steps):
        obs = torch.randn(WORLDS, 4, generator=g) * 2 + seed
        with torch.no_grad():
            d = policy.distribution(obs)
            actions = d.mean + d.stddev * torch.randn(WORLDS, 4, generator=g)
            storage.add(obs, obs, actions, d.log_prob(actions).sum(-1), policy.value(obs),
                        torch.randn(WORLDS, generator=g), never, never, d.mean, d.stddev)  # fmt: skip
    storage.compute_returns(torch.zeros(WORLDS), ONE_STEP.gamma, ONE_STEP.lam)
    return storage


def stepped_gradient(policy: HierarchicalActorCritic, storage: RolloutStorage) -> tuple[list[torch.Tensor], dict]:
    """(the gradients the optimiser stepped with, PPO statistics) of one ``ONE_STEP`` update."""
    ppo = PPO(policy, ONE_STEP)
    grads: list[list[torch.Tensor]] = []
    ppo.optimizer.register_step_pre_hook(lambda *_: grads.append([p.grad.clone() for p in policy.parameters()]))
    stats = ppo.update(storage, torch.Generator().manual_seed(0))
    assert len(grads) == 1
    return grads[0], stats


class DriftPair:
    """Two points per world moved by their actions, from start positions that ``seed`` draws; no
    episode ends. ``buddy_warp.env.InteractionEnv``'s interface."""

    obs_dims = (2, 2)
    action_dims = (2, 2)
    critic_obs_dim = 4

    def __init__(self, num_worlds: int, seed: int) -> None:
        self.num_worlds = num_worlds
        self.start = torch.rand(num_worlds, 2, 2, generator=torch.Generator().manual_seed(seed))

    def _obs(self) -> dict:
        return {"agent": [self.pos[:, 0], self.pos[:, 1]], "critic": self.pos.reshape(self.num_worlds, 4)}

    def reset(self) -> dict:
        self.pos = self.start.clone()
        return self._obs()

    def step(self, actions: list[torch.Tensor]):
        self.pos = self.pos + 0.1 * torch.stack(actions, dim=1)
        never = torch.zeros(self.num_worlds, dtype=torch.bool)
        return self._obs(), -self.pos.norm(dim=-1).mean(-1), never, {"time_out": never}


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _rank_main(rank: int, port: int, out: str) -> None:
    """One of two gloo ranks: a PPO update and normaliser updates on this rank's own data, then a
    short training on per-rank seeds; what it ends with goes to ``out/rank<rank>.pt``."""
    os.environ.update(MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port), RANK=str(rank), LOCAL_RANK=str(rank),
                      WORLD_SIZE="2", LOCAL_WORLD_SIZE="2")  # fmt: skip
    torch.set_num_threads(1)
    result: dict = {"device": pipeline.init_distributed("cpu")}

    torch.manual_seed(rank)  # each rank builds other initial parameters: the broadcast must unify them
    policy = tiny_policy()
    PPO(policy).broadcast_parameters()
    result["initial"] = {k: v.clone() for k, v in policy.state_dict().items()}
    storage = tiny_rollout(policy, seed=10 + rank)
    result["storage"] = {k: getattr(storage, k).clone() for k in UPDATE_FIELDS}
    result["grads"], result["ppo_stats"] = stepped_gradient(policy, storage)
    result["updated"] = {k: v.clone() for k, v in policy.state_dict().items()}

    rng = np.random.default_rng(rank)
    batches = [rng.normal(2.0 * rank, [0.5, 2.0, 7.0], size=(n, 3)).astype(np.float32) for n in ((5, 2) if rank == 0 else (11, 7))]
    normalizer = RunningNormalizer(3)
    for batch in batches:
        normalizer.update(torch.from_numpy(batch))
    result["batches"] = batches
    result["normalizer"] = {k: v.clone() for k, v in normalizer.state_dict().items()}

    torch.manual_seed(0)  # one global generator state on every rank, as at a process's start
    seed = pipeline.seed_this_rank(0)
    result["seed"] = seed
    for name, env_seed in (("own_worlds", seed), ("same_worlds", 0)):
        runner = OnPolicyRunner(DriftPair(WORLDS, env_seed), tiny_policy(), ONE_STEP, RunnerConfig(iterations=1, seed=seed))
        runner.learn(progress=False)
        result[name] = {
            "actor_obs": runner.storage.actor_obs.clone(),
            "actions": runner.storage.actions.clone(),
            "policy": {k: v.clone() for k, v in runner.policy.state_dict().items()},
            "row": runner.history[-1],
        }
    torch.save(result, Path(out) / f"rank{rank}.pt")
    pipeline.finish_distributed()


@pytest.fixture(scope="module")
def ranks(tmp_path_factory) -> list[dict]:
    out = tmp_path_factory.mktemp("ranks")
    context = mp.spawn(_rank_main, args=(free_port(), str(out)), nprocs=2, join=False)
    deadline = time.monotonic() + LAUNCH_TIMEOUT_S
    while not context.join(timeout=1):  # raises where a rank failed
        if time.monotonic() > deadline:
            for process in context.processes:
                process.kill()
            pytest.fail("the two gloo ranks did not finish (a collective waits for a rank that never calls it)")
    return [torch.load(out / f"rank{r}.pt", weights_only=False) for r in range(2)]


def assert_same_bits(a: dict[str, torch.Tensor], b: dict[str, torch.Tensor]) -> None:
    assert a.keys() == b.keys()
    for key in a:
        assert torch.equal(a[key], b[key]), key


# ---- the pure decisions of a rank --------------------------------------------------------------
@pytest.mark.parametrize("device, backend", [("cpu", "gloo"), ("cuda", "nccl"), ("cuda:1", "nccl")])
def test_backend_is_gloo_between_cpus_and_nccl_between_gpus(device, backend):
    assert pipeline.distributed_backend(device) == backend


def test_each_local_rank_gets_its_own_gpu_and_cpu_ranks_stay_on_the_cpu():
    assert [pipeline.rank_device("cuda", r, 4) for r in range(4)] == ["cuda:0", "cuda:1", "cuda:2", "cuda:3"]
    assert pipeline.rank_device("cuda:0", 1, 2) == "cuda:1"
    assert pipeline.rank_device("cpu", 3, 0) == "cpu"


@pytest.mark.parametrize("local_rank, gpus", [(2, 2), (0, 0)])
def test_a_rank_without_a_gpu_is_one_clear_error_naming_rank_and_count(local_rank, gpus):
    with pytest.raises(BuddyError) as exc:
        pipeline.rank_device("cuda", local_rank, gpus)
    message = str(exc.value)
    assert "\n" not in message
    assert f"local rank {local_rank} " in message and f"has {gpus} CUDA device(s)" in message


def test_nccl_path_forces_nvlink_multicast_off_and_gloo_leaves_the_environment_alone():
    environ = {"NCCL_NVLS_ENABLE": "1"}
    pipeline.backend_environment("nccl", environ)
    assert environ == {"NCCL_NVLS_ENABLE": "0"}
    environ = {}
    pipeline.backend_environment("gloo", environ)
    assert environ == {}


def test_init_distributed_on_gpus_binds_the_local_rank_and_starts_nccl_without_multicast(monkeypatch):
    import torch.distributed as dist

    calls = {}
    monkeypatch.setattr(dist, "init_process_group", lambda backend: calls.setdefault("backend", backend))
    monkeypatch.setattr(torch.cuda, "device_count", lambda: 2)
    monkeypatch.setattr(torch.cuda, "set_device", lambda device: calls.setdefault("device", device))
    monkeypatch.setenv("WORLD_SIZE", "2")
    monkeypatch.setenv("LOCAL_RANK", "1")
    monkeypatch.setenv("NCCL_NVLS_ENABLE", "1")
    assert pipeline.init_distributed("cuda") == "cuda:1"
    assert calls == {"backend": "nccl", "device": "cuda:1"}
    assert os.environ["NCCL_NVLS_ENABLE"] == "0"
    monkeypatch.setenv("LOCAL_RANK", "2")
    with pytest.raises(BuddyError, match="local rank 2 has no GPU, this host has 2"):
        pipeline.init_distributed("cuda")


# ---- two gloo ranks ----------------------------------------------------------------------------
def test_ppo_update_on_two_ranks_is_one_step_on_the_mean_of_their_gradients(ranks):
    r0, r1 = ranks
    assert r0["device"] == r1["device"] == "cpu"
    # each rank built its own parameters; both started from rank 0's, then saw different data
    assert_same_bits(r0["initial"], r1["initial"])
    assert not torch.allclose(r0["storage"]["actor_obs"], r1["storage"]["actor_obs"])
    assert_same_bits(r0["updated"], r1["updated"])
    assert r0["ppo_stats"]["kl"] == r1["ppo_stats"]["kl"]

    # reference: each rank's own gradient in this (undistributed) process, averaged here
    local = []
    for r in ranks:
        policy = tiny_policy()
        policy.load_state_dict(r["initial"])
        storage = RolloutStorage(ONE_STEP.steps_per_iteration, WORLDS, 4, 4, 4)
        for key, value in r["storage"].items():
            setattr(storage, key, value)
        local.append(stepped_gradient(policy, storage)[0])
    mean = [(a + b) / 2 for a, b in zip(*local)]
    assert any(not torch.allclose(m, a, rtol=1e-3) for m, a in zip(mean, local[0]))
    for got0, got1, want in zip(r0["grads"], r1["grads"], mean):
        assert torch.equal(got0, got1)
        torch.testing.assert_close(got0, want, rtol=1e-6, atol=1e-9)

    reference = tiny_policy()
    reference.load_state_dict(r0["initial"])
    optimizer = torch.optim.Adam(reference.parameters(), lr=ONE_STEP.learning_rate)
    for p, g in zip(reference.parameters(), mean):
        p.grad = g
    optimizer.step()
    for key, value in reference.state_dict().items():
        torch.testing.assert_close(r0["updated"][key], value, rtol=1e-6, atol=1e-8)
    assert any(not torch.equal(r0["updated"][k], r0["initial"][k]) for k in r0["initial"])


def test_normalizer_statistics_are_identical_on_both_ranks_and_those_of_all_their_data(ranks):
    r0, r1 = ranks
    assert_same_bits(r0["normalizer"], r1["normalizer"])
    everything = np.concatenate(r0["batches"] + r1["batches"]).astype(np.float64)
    assert len(everything) == 5 + 2 + 11 + 7
    np.testing.assert_allclose(r0["normalizer"]["mean"].numpy(), everything.mean(0), rtol=1e-12)
    np.testing.assert_allclose(r0["normalizer"]["var"].numpy(), everything.var(0), rtol=1e-10)
    assert r0["normalizer"]["count"].item() == len(everything)


def test_ranks_get_their_own_seed_worlds_and_exploration_noise_and_train_one_policy(ranks):
    r0, r1 = ranks
    assert (r0["seed"], r1["seed"]) == (0, 1000)
    # worlds seeded by rank start elsewhere
    assert not torch.allclose(r0["own_worlds"]["actor_obs"][0], r1["own_worlds"]["actor_obs"][0])
    # the same worlds on both ranks, one policy: only the exploration noise can tell them apart
    same0, same1 = r0["same_worlds"], r1["same_worlds"]
    assert torch.equal(same0["actor_obs"][0], same1["actor_obs"][0])
    assert not torch.allclose(same0["actions"][0], same1["actions"][0])
    for name in ("own_worlds", "same_worlds"):
        a, b = r0[name], r1[name]
        assert_same_bits(a["policy"], b["policy"])
        # the metrics of an iteration are both ranks' (their mean), counted over both ranks' worlds
        for key in ("mean_reward", "policy_loss", "value_loss", "kl", "learning_rate"):
            assert a["row"][key] == b["row"][key], key
        assert a["row"]["total_steps"] == ONE_STEP.steps_per_iteration * WORLDS * 2


# ---- torchrun, end to end ----------------------------------------------------------------------
def transfer(out: Path, processes: int, iterations: int, resume: bool) -> subprocess.CompletedProcess:
    """``train.transfer`` on ``processes`` torchrun processes with gloo (tiny: 4 worlds each)."""
    command = [sys.executable, "-m", "torch.distributed.run", "--nnodes=1", f"--nproc_per_node={processes}",
               "--master_addr=127.0.0.1", f"--master_port={free_port()}", "-m", "train.transfer",
               "--scene", "circling", "--agents", "stretch,stretch", "--worlds", "4", "--iterations", str(iterations),
               "--no-eval", "--no-progress", "--out", str(out)] + (["--resume"] if resume else [])  # fmt: skip
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    # its own session, so that a hung launch is ended with every rank it started
    with subprocess.Popen(command, cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                          start_new_session=True) as launch:  # fmt: skip
        try:
            stdout, stderr = launch.communicate(timeout=LAUNCH_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            os.killpg(launch.pid, signal.SIGKILL)
            raise
    assert launch.returncode == 0, stderr[-3000:]
    return subprocess.CompletedProcess(command, launch.returncode, stdout, stderr)


def metrics(out: Path) -> list[dict[str, str]]:
    with open(out / "metrics.csv", newline="") as f:
        return list(csv.DictReader(f))


def test_torchrun_run_on_two_processes_resumes_on_one_and_on_two_again(tmp_path):
    out = tmp_path / "run"
    per_process = PPOConfig().steps_per_iteration * 4  # steps of one iteration on one process

    first = transfer(out, processes=2, iterations=2, resume=False)
    assert sorted(p.name for p in out.iterdir()) == ["checkpoint.pt", "eig.npz", "metrics.csv", "run.json", "tensorboard"]
    assert len(list((out / "tensorboard").iterdir())) == 1  # one writer: rank 0
    assert first.stderr.count("training stretch + stretch on circling") == 1
    info = json.loads((out / "run.json").read_text())
    assert info["processes"] == 2 and info["worlds_per_process"] == 4
    assert info["device"] == info["card"] == "cpu"  # on a GPU: the card's name
    assert [int(r["total_steps"]) for r in metrics(out)] == [2 * per_process, 4 * per_process]

    transfer(out, processes=1, iterations=3, resume=True)
    assert json.loads((out / "run.json").read_text())["processes"] == 1
    assert [int(r["total_steps"]) for r in metrics(out)] == [2 * per_process, 4 * per_process, 5 * per_process]

    again = transfer(out, processes=2, iterations=4, resume=True)
    assert again.stderr.count("resuming") == 1
    rows = metrics(out)
    assert [int(r["iteration"]) for r in rows] == [1, 2, 3, 4]
    assert [int(r["total_steps"]) for r in rows] == [n * per_process for n in (2, 4, 5, 7)]
    state = torch.load(out / "checkpoint.pt", weights_only=False)
    assert state["iteration"] == 4 and state["total_steps"] == 7 * per_process
    assert state["run"]["processes"] == 2
    # one optimiser throughout: Adam's step count covers the four iterations
    c = PPOConfig()
    assert int(next(iter(state["optimizer"]["state"].values()))["step"]) == 4 * c.epochs * c.minibatches
