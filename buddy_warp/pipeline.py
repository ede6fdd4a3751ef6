"""The transfer pipeline that every entry point shares: bodies and devices checked, the env and the
policy built, and the run folder written and read back.

A run folder (``runs/<scene>-<A>-<B>/`` by default) holds:

- ``run.json``: what the run is (scene, agents, seed, device, physics, where its graph came from, its
  budget) and how it was built: the env's options (``env_config``, an ``EnvConfig``), the policy's
  and PPO's configurations. Evaluation, export, resume and playback rebuild the env from it, so a
  run is rebuilt as it was trained, not with today's defaults (a run written before ``env_config``
  was recorded is rebuilt with the defaults).
- ``eig.npz``: the embedded interaction graph the run imitates.
- ``checkpoint.pt``, ``metrics.csv``, ``tensorboard/``: written by ``buddy_warp.rl.OnPolicyRunner``.
- ``evaluation.json``, ``learning_curves.png``, ``export.usda``, ``export.rrd``: written at the end.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable, MutableMapping
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from buddy_warp.atomic import write_text_atomic
from buddy_warp.eig import EmbeddedGraph, load_eig
from buddy_warp.embodiments import EMBODIMENT_NAMES, get_embodiment
from buddy_warp.env import EnvConfig, InteractionEnv
from buddy_warp.errors import BuddyError
from buddy_warp.mujoco_c import default_threads
from buddy_warp.rl import HierarchicalActorCritic, PolicyConfig
from buddy_warp.rl.imitation import proprioceptive_dims
from buddy_warp.rl.rest import fit_high_level_at_rest, rest_latent
from buddy_warp.rl.runner import CHECKPOINT_NAME, rank
from buddy_warp.skeleton import JOINT_INDEX

RUN_NAME = "run.json"
EIG_NAME = "eig.npz"
EVALUATION_NAME = "evaluation.json"
PRETRAINED_NAME = "low_level.pt"
#: the low levels shipped with the package, one per body (``train.pretrain --ship``)
SHIPPED_LOW_LEVELS = Path(__file__).parent / "assets" / "low_levels"
#: seconds of episode beyond the clip in a whole-clip playback, so the time limit never cuts it short
EPISODE_MARGIN_S = 1.0


def whole_clip_config(config: EnvConfig, eig: EmbeddedGraph) -> EnvConfig:
    """``config`` with episodes long enough to play ``eig``'s whole clip from its first frame."""
    from dataclasses import replace

    return replace(config, episode_seconds=eig.clip.duration + EPISODE_MARGIN_S)


def parse_agents(text: str | None, default: tuple[str, str]) -> tuple[str, str]:
    """``"A,B"`` -> two known embodiment names; ``None`` -> ``default`` (e.g. a scene's pair)."""
    if text is None:
        return default[0], default[1]
    names = [n.strip() for n in text.split(",")]
    if len(names) != 2 or not all(names):
        raise BuddyError(f"--agents {text!r}: expected two embodiment names, e.g. stretch,stretch")
    for name in names:
        if name not in EMBODIMENT_NAMES:
            raise BuddyError(f"--agents: unknown embodiment {name!r}; known: {', '.join(EMBODIMENT_NAMES)}")
    return names[0], names[1]


#: parallel worlds per process by device: what fills this CPU's cores, and a GPU
DEFAULT_WORLDS = {"cpu": 512, "cuda": 4096}


def default_worlds(device: str) -> int:
    """The parallel worlds per process of a run on ``device`` that names none."""
    return DEFAULT_WORLDS["cuda" if str(device).startswith("cuda") else "cpu"]


def check_device(device: str) -> str:
    """``device`` if it is ``cpu`` or an available CUDA device; a BuddyError otherwise."""
    if device not in ("cpu", "cuda") and not device.startswith("cuda:"):
        raise BuddyError(f"--device {device!r}: expected cpu or cuda")
    if device.startswith("cuda") and not torch.cuda.is_available():
        raise BuddyError(f"--device {device}: CUDA is not available on this machine")
    return device


def device_card(device: str) -> str:
    """What ran the work, for the records: the GPU's name on CUDA, else ``cpu``."""
    return torch.cuda.get_device_name(torch.device(device)) if str(device).startswith("cuda") else "cpu"


def check_budget(worlds: int, minutes: float | None, iterations: int | None) -> None:
    """A BuddyError unless a training job's worlds and budget (either may be None) are possible."""
    if worlds < 1:
        raise BuddyError(f"--worlds {worlds}: need at least one world")
    if minutes is not None and not minutes > 0:
        raise BuddyError(f"--minutes {minutes}: must be positive")
    if iterations is not None and iterations < 1:
        raise BuddyError(f"--iterations {iterations}: must be at least 1")


def torch_threads(physics: str) -> int:
    """Torch threads of a training process. With mujoco_c the physics and the PPO update take turns,
    so the update gets this process's share of the cores; with mujoco_warp one (Warp runs a CPU
    kernel on one thread, and a second torch thread only contends with it)."""
    return default_threads() if physics == "mujoco_c" else 1


def placeholder_graph(clip) -> EmbeddedGraph:
    """A graph for envs that are not rewarded by it (low-level pretraining): the root edge plus,
    per frame, the closest pair of wrists (one of each person). Not a learned EIG."""
    pos = clip.positions
    wrists = (JOINT_INDEX["l_wrist"], JOINT_INDEX["r_wrist"])
    pairs = np.array([(i, j) for i in wrists for j in wrists], dtype=np.int32)  # [4, 2]
    dist = np.linalg.norm(pos[:, 1, pairs[:, 1]] - pos[:, 0, pairs[:, 0]], axis=-1)  # [T, 4]
    closest = pairs[dist.argmin(axis=1)]  # [T, 2]
    edge_index = np.stack([np.zeros_like(closest), closest], axis=1)  # [T, 2, 2], edge 0 = root
    return EmbeddedGraph.from_edges(clip, edge_index)


def make_env(
    agents: tuple[str, str],
    eig: EmbeddedGraph,
    worlds: int,
    device: str,
    seed: int,
    config: EnvConfig | None = None,
    physics_threads: int | None = None,
    capture: bool | None = None,
) -> InteractionEnv:
    """The env of a pair on ``eig``: ``worlds`` worlds on ``device``, built with ``config``;
    ``capture``: its step replayed as a CUDA graph (default: on CUDA)."""
    return InteractionEnv(
        agents=agents, eig=eig, num_worlds=worlds, device=device, seed=seed, config=config or EnvConfig(),
        physics_threads=physics_threads, capture=capture,
    )


def make_policy(env: Any, agents: tuple[str, str], config: PolicyConfig | None = None) -> HierarchicalActorCritic:
    """The hierarchy for ``env``: each low level reads its own body's proprioceptive prefix and
    starts from the exploration std its body declares."""
    stds = {e.name: env.exploration_std(a) for a, e in enumerate(env.embodiments) if e.exploration_std is not None}
    return HierarchicalActorCritic(
        agents, env.obs_dims, env.action_dims, env.critic_obs_dim, config or PolicyConfig(), proprioceptive_dims(env), stds
    )


def own_pretrained_path(agent: str) -> Path:
    """Where ``train.pretrain`` writes a body's low level by default."""
    return Path("runs") / f"pretrain-{agent}" / PRETRAINED_NAME


def shipped_pretrained_path(agent: str) -> Path:
    """The body's low level shipped with the package (``train.pretrain --ship``), present or not."""
    return SHIPPED_LOW_LEVELS / f"{agent}.pt"


def default_pretrained_path(agent: str) -> Path:
    """The low level a transfer takes by default: the user's own (``own_pretrained_path``) where it
    exists, else the one shipped with the package where it was trained on this version of the body
    (its ``body_key``) and shipped as the default (``"default"``: one measured not to pay yet ships
    for ``--pretrained FILE`` alone), else the user's path (missing: trained from scratch)."""
    own = own_pretrained_path(agent)
    shipped = shipped_pretrained_path(agent)
    if not own.is_file() and shipped.is_file():
        state = torch.load(shipped, map_location="cpu", weights_only=False)
        if state.get("body_key") == get_embodiment(agent).content_key and state.get("default", True):
            return shipped
    return own


def pretrained_paths(spec: str | None, agents: tuple[str, str]) -> dict[str, Path]:
    """Morphology -> pretrained low-level file, from ``--pretrained``: None, each agent's
    ``default_pretrained_path`` (used where it exists); ``"none"``, no file (every low level from scratch); else
    comma-separated files, each naming its morphology (a missing one is a BuddyError)."""
    if not spec:
        return {name: default_pretrained_path(name) for name in set(agents)}
    if spec.strip().lower() == "none":
        return {}
    paths = {}
    for path in (Path(p.strip()) for p in spec.split(",")):
        if not path.is_file():
            raise BuddyError(f"--pretrained {path}: no such file")
        paths[torch.load(path, map_location="cpu", weights_only=False)["agent"]] = path
    return paths


def pretrained_gait_generator(paths: dict[str, Path], requested: bool) -> tuple[bool, list[str]]:
    """Whether a transfer's bodies act through their gait generators (``EnvConfig.gait_generator``):
    ``requested`` (``--gait-generator``), or on where a pretrained low level of ``paths`` that exists
    was trained through one (its action space is the generator's); with the lines that say so. A
    low level trained without one, under ``requested``, is a BuddyError naming its file."""
    lines = []
    on = requested
    for name, path in sorted(paths.items()):
        if not path.is_file():
            continue
        declared = bool(torch.load(path, map_location="cpu", weights_only=False).get("gait_generator", False))
        if declared and not requested:
            on = True
            lines.append(f"{name}: its pretrained low level {path} acts through its gait generator; so does this run")
        elif requested and not declared and get_embodiment(name).gait:
            raise BuddyError(f"--gait-generator: the pretrained low level {path} of {name} was trained without it "
                             "(pass --pretrained none or another file)")
    return on, lines


def load_pretrained_low_levels(
    policy: HierarchicalActorCritic, paths: dict[str, Path], env: Any = None, seed: int = 0
) -> list[str]:
    """Load each morphology's pretrained low level (parameters, log-std, observation statistics)
    where its file exists; returns one line per morphology saying what happened. Where any was
    loaded, the high level starts its latents at the centre (``start_latents_at_the_centre``); given
    ``env``, where a loaded file keeps its rest latent (``rl.rest``), the high level's latents are then
    fitted to it on ``env`` (every other character's to latent 0), and one more line says so."""
    lines = []
    loaded = False
    rests = {}
    for name, low in policy.low_level.items():
        path = paths.get(name)
        if path is None:
            lines.append(f"{name}: low level trained from scratch (--pretrained none)")
            continue
        if not path.is_file():
            lines.append(f"{name}: no pretrained low level ({path}); training it from scratch")
            continue
        state = torch.load(path, map_location="cpu", weights_only=False)
        if (state["obs_dim"], state["action_dim"], state["latent_dim"]) != (low.obs_dim, low.action_dim, low.latent_dim):
            raise BuddyError(f"{path}: pretrained low level does not fit {name} (observation/action/latent sizes differ)")
        body = get_embodiment(name)
        if state.get("body_key", body.content_key) != body.content_key:
            raise BuddyError(f"{path}: pretrained on another version of the {name} body; pretrain it again "
                             f"(python -m train.pretrain --agent {name}) or pass --pretrained none")
        low.load_state_dict(state["low_level"])
        loaded = True
        if "rest" in state:
            rests[name] = rest_latent(state["rest"], low.obs_dim, low.latent_dim, next(policy.parameters()).device)
        shipped = path.resolve() == shipped_pretrained_path(name).resolve()
        what = f"the shipped low level {path}" if shipped else f"pretrained low level {path}"
        if body.fine_tune_pretrained:
            lines.append(f"{name}: loaded {what}")
        else:
            keep_low_levels_fixed(policy, [name])
            lines.append(f"{name}: loaded {what}, kept as pretrained (the body's default)")
    if loaded:
        policy.start_latents_at_the_centre()
    if env is not None and rests:
        figures = fit_high_level_at_rest(env, policy, rests, seed=seed)
        lines.append(f"high level fitted to the rest latents of {', '.join(sorted(rests))} on {figures['samples']} states "
                     f"(latent error {figures['first_error']:.4f} -> {figures['last_error']:.4f})")
    return lines


def keep_low_levels_fixed(policy: HierarchicalActorCritic, names: list[str]) -> None:
    """Exclude the low levels of morphologies ``names`` from training (their parameters get no
    gradient, so the optimiser leaves them as they are); a resumed run calls it again."""
    for name in names:
        policy.low_level[name].requires_grad_(False)


def fixed_low_levels(policy: HierarchicalActorCritic) -> list[str]:
    """The morphologies whose low level is kept out of training."""
    return sorted(name for name, low in policy.low_level.items() if not any(p.requires_grad for p in low.parameters()))


def distributed_backend(device: str) -> str:
    """The process group's backend for ranks on ``device``: NCCL between GPUs, gloo between CPUs."""
    return "nccl" if device.startswith("cuda") else "gloo"


def rank_device(device: str, local_rank: int, cuda_devices: int) -> str:
    """The device of the rank ``local_rank`` of its host, which has ``cuda_devices`` GPUs: one GPU per
    rank (``cuda:<local_rank>``) on CUDA, ``device`` itself on the CPU; a BuddyError where the
    host has no GPU for this rank."""
    if not device.startswith("cuda"):
        return device
    if local_rank >= cuda_devices:
        raise BuddyError(
            f"--device {device}: local rank {local_rank} has no GPU, this host has {cuda_devices} CUDA device(s); "
            f"launch at most {cuda_devices} process(es) per node"
        )
    return f"cuda:{local_rank}"


def backend_environment(backend: str, environ: MutableMapping[str, str]) -> None:
    """Set in ``environ`` what ``backend`` must read before the process group starts."""
    if backend == "nccl":
        # NVLink multicast (NVLS) makes NCCL reserve multicast memory through the host's NVSwitch
        # fabric; where that fails or is left behind by a killed job, the GPUs can drop out of
        # service for every user of a shared host. The data-parallel all-reduces (one flat gradient
        # per minibatch) need no multicast, so it is always off, whatever the launching shell says.
        environ["NCCL_NVLS_ENABLE"] = "0"


def init_distributed(device: str) -> str:
    """Join the torchrun process group when launched by torchrun (gloo on CPUs, NCCL on GPUs, one
    GPU per local rank); returns this rank's device."""
    if int(os.environ.get("WORLD_SIZE", "1")) <= 1:
        return device
    import torch.distributed as dist

    backend = distributed_backend(device)
    local_device = rank_device(device, int(os.environ.get("LOCAL_RANK", "0")), torch.cuda.device_count())
    backend_environment(backend, os.environ)
    if local_device.startswith("cuda"):
        torch.cuda.set_device(local_device)  # before the group starts, so NCCL binds this rank's GPU
    dist.init_process_group(backend=backend)
    return local_device


def seed_this_rank(seed: int) -> int:
    """This rank's seed, ``seed + 1000 * rank``, also seeding torch's global generator with it: the
    policy samples its exploration noise from that generator, and ranks that drew the same noise
    would explore as copies (rank 0's initial parameters are broadcast, so they need no common seed)."""
    seed = seed + 1000 * rank()
    torch.manual_seed(seed)
    return seed


@dataclass(frozen=True)
class RunFolder:
    """A transfer run's folder (see the module docstring)."""

    path: Path

    @property
    def info_path(self) -> Path:
        return self.path / RUN_NAME

    @property
    def eig_path(self) -> Path:
        return self.path / EIG_NAME

    @property
    def checkpoint_path(self) -> Path:
        return self.path / CHECKPOINT_NAME

    def write(self, info: dict[str, Any], eig: EmbeddedGraph) -> None:
        """Write ``run.json`` and ``eig.npz`` (atomically)."""
        self.path.mkdir(parents=True, exist_ok=True)
        write_text_atomic(self.info_path, json.dumps(info, indent=2) + "\n")
        eig.save(self.eig_path)

    def check(self, need_checkpoint: bool = True) -> None:
        """A BuddyError unless the folder holds a run (``run.json``, ``eig.npz``, a checkpoint)."""
        if not self.path.is_dir():
            raise BuddyError(f"--run {self.path}: no such folder")
        names = (RUN_NAME, EIG_NAME) + ((CHECKPOINT_NAME,) if need_checkpoint else ())
        for name in names:
            if not (self.path / name).is_file():
                raise BuddyError(f"--run {self.path}: not a transfer run (no {name})")

    def info(self) -> dict[str, Any]:
        """``run.json``, checked for what rebuilding the run needs."""
        try:
            info = json.loads(self.info_path.read_text())
        except (OSError, ValueError) as exc:
            raise BuddyError(f"{self.info_path}: not readable JSON ({exc})") from None
        if not isinstance(info, dict) or "scene" not in info or len(info.get("agents", ())) != 2:
            raise BuddyError(f"{self.info_path}: needs 'scene' and two 'agents'")
        known = set(EMBODIMENT_NAMES)
        for name in info["agents"]:
            if name not in known:
                raise BuddyError(f"{self.info_path}: unknown embodiment {name!r}; known: {', '.join(EMBODIMENT_NAMES)}")
        return info

    def agents(self, info: dict[str, Any] | None = None) -> tuple[str, str]:
        """The run's pair (from ``info``, ``run.json`` already read, where given)."""
        a, b = (info or self.info())["agents"]
        return str(a), str(b)

    def env_config(self, info: dict[str, Any] | None = None) -> EnvConfig:
        """The env's options the run was trained with (the defaults for a run that predates them)."""
        return EnvConfig.from_dict((info or self.info()).get("env_config", {}), source=str(self.info_path))

    def policy_config(self, info: dict[str, Any] | None = None) -> PolicyConfig:
        fields = (info or self.info()).get("policy_config", {})
        try:
            return PolicyConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in fields.items()})
        except TypeError as exc:
            raise BuddyError(f"{self.info_path}: policy_config does not fit this version ({exc})") from None

    def eig(self) -> EmbeddedGraph:
        return load_eig(self.eig_path)

    def load_checkpoint(self, device: str = "cpu") -> dict[str, Any]:
        import pickle

        try:
            state = torch.load(self.checkpoint_path, map_location=device, weights_only=False)
            state["policy"]
        except (RuntimeError, KeyError, TypeError, EOFError, OSError, ValueError, pickle.UnpicklingError) as exc:
            text = str(exc).strip().splitlines()
            raise BuddyError(f"{self.checkpoint_path}: not a policy checkpoint ({text[0] if text else type(exc).__name__})") from None
        return state

    def rebuild(
        self, worlds: int, device: str = "cpu", seed: int = 0, whole_clip: bool = False, **env_overrides: Any
    ) -> tuple[dict[str, Any], InteractionEnv, HierarchicalActorCritic, dict[str, Any]]:
        """(run info, env, policy with the checkpoint's parameters in eval mode, checkpoint state):
        the run's env rebuilt from its own ``env_config`` (``whole_clip``: episodes that play the
        whole clip; ``env_overrides`` replace fields, e.g. another ``physics``). A run trained on the
        CPU's mujoco_c is rebuilt on mujoco_warp on a GPU: the same MuJoCo model and step."""
        from dataclasses import replace

        self.check()
        info = self.info()
        agents = self.agents(info)
        eig = self.eig()
        config = replace(self.env_config(info), **env_overrides)
        if whole_clip:
            config = whole_clip_config(config, eig)
        if config.physics == "mujoco_c" and device.startswith("cuda"):
            config = replace(config, physics="mujoco_warp")
        env = make_env(agents, eig, worlds, device, seed, config)
        policy = make_policy(env, agents, self.policy_config(info)).to(device)
        state = self.load_checkpoint(device)
        try:
            policy.load_state_dict(state["policy"])
        except RuntimeError as exc:
            raise BuddyError(f"{self.checkpoint_path}: its policy does not fit this env ({str(exc).splitlines()[0]})") from None
        policy.eval()
        return info, env, policy, state


def run_info(
    scene: str,
    agents: tuple[str, str],
    eig_origin: str,
    env_config: EnvConfig,
    policy_config: PolicyConfig,
    ppo_config: Any,
    **fields: Any,
) -> dict[str, Any]:
    """The ``run.json`` description of a new run; ``fields`` add the rest (seed, device, budget...)."""
    return {
        "scene": scene,
        "agents": list(agents),
        "eig": eig_origin,
        **fields,
        "env_config": env_config.to_dict(),
        "policy_config": asdict(policy_config),
        "ppo_config": asdict(ppo_config),
        "metrics": "metrics.csv and TensorBoard scalars in tensorboard/",
    }


def run_or_scene(
    run: str | None,
    scene: str | None,
    agents: str | None,
    scene_names: tuple[str, ...],
    default_agents: Callable[[str], tuple[str, str]],
    default_scene: str,
) -> tuple[RunFolder | None, dict[str, Any] | None, str, tuple[str, str]]:
    """What a command that plays either a run (``--run``) or a scene's baseline is asked for:
    (the run's folder and description, or None; the scene; the pair). A run fixes its scene and
    pair, and ``--scene``/``--agents`` must agree with them; a scene takes its default pair."""
    folder = RunFolder(Path(run)) if run is not None else None
    info = None
    if folder is not None:
        folder.check()
        info = folder.info()
    name = scene or (info["scene"] if info else default_scene)
    if name not in scene_names:
        raise BuddyError(f"--scene: unknown scene {name!r}; known: {', '.join(scene_names)}")
    if folder is None:
        return None, None, name, parse_agents(agents, default_agents(name))
    pair = folder.agents(info)
    if name != info["scene"] or (agents is not None and parse_agents(agents, pair) != pair):
        raise BuddyError(f"--run {folder.path}: trained {info['scene']} with {','.join(pair)}, not what --scene/--agents ask")
    return folder, info, name, pair


def given_eig(path: Path, scene: str) -> EmbeddedGraph:
    """An EIG file given by the user, checked to be of ``scene``."""
    if not path.is_file():
        raise BuddyError(f"--eig {path}: no such file")
    eig = load_eig(path)
    if eig.clip.scene != scene:
        raise BuddyError(f"--eig {path}: holds scene {eig.clip.scene!r}, not {scene!r}")
    return eig


def resumed_run(folder: RunFolder, scene: str, agents: tuple[str, str]) -> dict[str, Any]:
    """The description of the run in ``folder`` that is to be resumed, checked to be of ``scene``
    with ``agents``."""
    folder.check()
    info = folder.info()
    if info["scene"] != scene or tuple(info["agents"]) != tuple(agents):
        raise BuddyError(
            f"{folder.checkpoint_path}: holds {info['scene']} with {info['agents']}, not {scene} with "
            f"{list(agents)}; choose another --out"
        )
    info.setdefault("budget", {})
    return info


#: A transfer's default budget on the CPU, in PPO iterations (8.6 M policy steps at the default 512
#: worlds): a budget of experience, not of minutes, so that what the main job learns does not depend
#: on how fast the machine runs that day (the same 2-core machine class varies about twofold).
DEFAULT_CPU_ITERATIONS = 700
#: On CUDA, where a minute is tens of millions of steps, the default is minutes: the whole command
#: (build, training, evaluation, exports) aims at DEFAULT_TOTAL_MINUTES, training gets what is left.
DEFAULT_TOTAL_MINUTES = 20.0
EVALUATION_RESERVE_MINUTES = 3.0
MIN_DEFAULT_TRAINING_MINUTES = 4.0


def default_budget(device: str, minutes_spent: float) -> tuple[int | None, float | None]:
    """(iterations, minutes) of a transfer given no budget, ``minutes_spent`` already on building it:
    ``DEFAULT_CPU_ITERATIONS`` on the CPU; on CUDA, what is left of ``DEFAULT_TOTAL_MINUTES`` after the
    build and the evaluation's reserve (at least ``MIN_DEFAULT_TRAINING_MINUTES``), agreed by every rank."""
    if not device.startswith("cuda"):
        return DEFAULT_CPU_ITERATIONS, None
    left = DEFAULT_TOTAL_MINUTES - EVALUATION_RESERVE_MINUTES - minutes_spent
    return None, agreed_minutes(max(MIN_DEFAULT_TRAINING_MINUTES, left), device)


def agreed_minutes(minutes: float, device: str) -> float:
    """``minutes`` rounded, and rank 0's value on every rank (all must stop at the same iteration)."""
    minutes = round(minutes, 2)
    if int(os.environ.get("WORLD_SIZE", "1")) <= 1:
        return minutes
    import torch.distributed as dist

    agreed = torch.tensor(minutes, device=device)
    dist.broadcast(agreed, src=0)
    return float(agreed)


def finish_distributed() -> None:
    """Wait for every rank, then leave the process group (nothing where there is none)."""
    import torch.distributed as dist

    if dist.is_available() and dist.is_initialized():
        dist.barrier()
        dist.destroy_process_group()


def finished_run_message(folder: RunFolder, report: dict[str, Any], table: str, written: dict[str, Path]) -> str:
    """What a finished transfer run prints: where it is, how to look at it, the evaluation's table."""
    lines = [f"run folder: {folder.path}", "", table, "", "look at it:"]
    lines.append(f"  tensorboard --logdir {folder.path}")
    if "rrd" in written:
        lines.append(f"  rerun {written['rrd']}        (the rerun viewer: pip install rerun-sdk gives it)")
    if "usd" in written:
        lines.append(f"  usdview {written['usd']}      (or any USD viewer)")
    for kind, path in written.items():
        if kind not in ("usd", "rrd"):
            lines.append(f"  {kind}: {path}")
    if report.get("learning_curves"):
        lines.append(f"  learning curves: {report['learning_curves']}")
    lines.append(f"  evaluation: {folder.path / EVALUATION_NAME}")
    return "\n".join(lines)
