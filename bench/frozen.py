"""Training r_ic of a transfer's untrained policy, rollout by rollout, with no update.

    python -m bench.frozen --scene sparring --agents go2ar,go2ar --json FILE

Builds a transfer exactly as ``train.transfer`` starts one (the scene's EIG, the pretrained low
levels, the high level fitted to their rest latents), then plays ``--rollouts`` rollouts of the
runner's steps from the runner's start (every world reset, episodes staggered), without any PPO
update or change to the observation statistics. Per rollout it prints the mean r_ic, the reward's
edge-length distance d_l, the mean age of the worlds' episodes, how far apart the roots and the
hands are, and the high level's distance from the rest latents, for the policy's sampled actions
and for its mean action. ``--std 'FL_*=0.05'`` first sets the action std
of the matching columns (what exploration noise of that size does from the start). Training r_ic
that falls as the episodes grow, with the policy frozen, is what the rollouts measure, not what the
updates do.
"""

from __future__ import annotations

import argparse
import fnmatch
import json
import math
import sys
from dataclasses import replace
from pathlib import Path

import torch

from buddy_warp.atomic import write_text_atomic
from buddy_warp.errors import BuddyError, report_errors

MODES = ("sampled", "mean")


def build(scene: str, agents: tuple[str, str], worlds: int, seed: int):
    """The env and the freshly started policy of a CPU transfer run on ``scene``."""
    import scenes
    from buddy_warp import pipeline
    from buddy_warp.embedding import graph_for_clip
    from buddy_warp.env import EnvConfig

    clip = scenes.generate(scene, 0)
    eig, _ = graph_for_clip(clip)
    pretrained = pipeline.pretrained_paths(None, agents)
    generator, _ = pipeline.pretrained_gait_generator(pretrained, False)
    config = replace(EnvConfig(), physics="mujoco_c", gait_generator=generator)
    env = pipeline.make_env(agents, eig, worlds, "cpu", seed, config)
    policy = pipeline.make_policy(env, agents)
    lines = pipeline.load_pretrained_low_levels(policy, pretrained, env, seed)
    return env, policy, lines


def rest_targets(policy, agents: tuple[str, str]) -> dict:
    """Each morphology's rest latent (``rl.rest``) where its low level keeps one."""
    from buddy_warp import pipeline
    from buddy_warp.rl.rest import rest_latent

    rests = {}
    for name, path in pipeline.pretrained_paths(None, agents).items():
        state = torch.load(path, map_location="cpu", weights_only=False) if path.is_file() else {}
        if "rest" in state:
            low = policy.low_level[name]
            rests[name] = rest_latent(state["rest"], low.obs_dim, low.latent_dim, "cpu")
    return rests


def parse_std(items: list[str]) -> dict[str, float]:
    """``PATTERN=STD`` items -> {pattern: std}; a BuddyError names a malformed one."""
    out = {}
    for item in items:
        pattern, _, value = item.partition("=")
        try:
            std = float(value)
        except ValueError:
            std = float("nan")
        if not pattern or not (math.isfinite(std) and std > 0):
            raise BuddyError(f"--std {item!r}: expected PATTERN=STD with a positive STD, e.g. 'FL_*=0.05'")
        out[pattern] = std
    return out


@torch.no_grad()
def set_action_std(env, policy, stds: dict[str, float]) -> list[str]:
    """Set the policy's action std of every column whose name matches a pattern of ``stds``
    (``fnmatch``, against ``InteractionEnv.action_columns``); returns the columns set, as ``morphology:column``."""
    changed, matched = [], set()
    for a, body in enumerate(env.embodiments):
        low = policy.low_level_of(a)
        for c, name in enumerate(env.action_columns(a)):
            for pattern, std in stds.items():
                if fnmatch.fnmatchcase(name, pattern):
                    low.log_std[c] = math.log(std)
                    matched.add(pattern)
                    changed.append(f"{body.name}:{name}")
    missing = sorted(set(stds) - matched)
    if missing:
        columns = ", ".join(sorted({n for a in range(len(env.embodiments)) for n in env.action_columns(a)}))
        raise BuddyError(f"--std {missing[0]!r}: matches no action column (columns: {columns})")
    return sorted(set(changed))


def pair_distances(env) -> torch.Tensor:
    """[W, 2]: each world's distance (m) between the two agents' root vertices and between their
    right-hand vertices (a one-armed body's gripper), in the env's current state."""
    from buddy_warp.skeleton import JOINT_INDEX
    from kernels.interaction_graph import embedded_graph_features_from_body_q

    pairs = [(JOINT_INDEX["pelvis"],) * 2, (JOINT_INDEX["r_wrist"],) * 2]
    edges = torch.tensor([pairs] * env.num_worlds, dtype=torch.int32, device=env.device)
    features = torch.zeros(env.num_worlds, len(pairs), 6, device=env.device)
    embedded_graph_features_from_body_q(env.state_0.body_q, env.vertex_body, env.vertex_offset, edges, out=features)
    return torch.linalg.vector_norm(features[..., :3], dim=-1)


@torch.no_grad()
def frozen_rollouts(env, policy, rests: dict, mode: str, rollouts: int, steps: int | None = None, seed: int = 0) -> list[dict]:
    """Per rollout of ``steps`` policy steps (the runner's, by default): mean r_ic and edge-length
    distance d_l (``kernels.rewards``), mean episode age (steps), the latents' mean squared
    distance from ``rests`` (latent 0 where none), and the median distance (m) between the two
    agents' roots and between their right-hand vertices (the gripper of a one-armed body) at the
    rollout's start."""
    from buddy_warp.rl import PPOConfig

    steps = steps or PPOConfig().steps_per_iteration
    torch.manual_seed(seed)
    obs = env.reset()
    env.stagger_episodes()
    age = torch.zeros(env.num_worlds)
    rows = []
    for rollout in range(rollouts):
        r_ic = d_l = latent_error = 0.0
        apart = pair_distances(env).median(dim=0).values.tolist()
        for _ in range(steps):
            actor_obs = torch.cat(obs["agent"], dim=-1)
            latents = policy.high_level_latents(actor_obs).split(policy.latent_dim, dim=-1)
            for i, (o, latent) in enumerate(zip(policy.split_obs(actor_obs), latents)):
                rest = rests.get(policy.morphologies[i])
                own = policy.low_level_of(i).obs_normalizer(o[:, : policy.low_level_obs_dims[i]])
                target = rest(own) if rest is not None else torch.zeros_like(latent)
                latent_error += float(((latent - target) ** 2).mean()) / len(latents)
            mean, std = policy.action_mean_and_std(actor_obs)
            actions = mean + std * torch.randn_like(mean) if mode == "sampled" else mean
            obs, _, done, info = env.step([a.clamp(-1.0, 1.0) for a in policy.split_actions(actions)])
            r_ic += float(info["r_ic"].mean())
            d_l += float(info["d_l"].mean())
            age += 1
            age[done] = 0
        rows.append({"rollout": rollout + 1, "r_ic": r_ic / steps, "d_l": d_l / steps, "episode_age": float(age.mean()),
                     "latent_error": latent_error / steps, "roots_m": apart[0], "hands_m": apart[1]})
    return rows


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="python -m bench.frozen", description=__doc__.split("\n\n")[0])
    p.add_argument("--scene", default="sparring")
    p.add_argument("--agents", default="go2ar,go2ar")
    p.add_argument("--worlds", type=int, default=256)
    p.add_argument("--rollouts", type=int, default=10)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--std", nargs="*", default=[], metavar="PATTERN=STD",
                   help="set the action std of the columns matching PATTERN (joint or gait-column names, fnmatch)")
    p.add_argument("--json", default=None, help="write the rows to this file")
    return p.parse_args(argv)


@report_errors
def main(argv: list[str] | None = None) -> int:
    from buddy_warp import pipeline
    from buddy_warp.console import configure_output

    args = parse_args(argv)
    configure_output(False)
    agents = pipeline.parse_agents(args.agents, ("go2ar", "go2ar"))
    pipeline.check_budget(args.worlds, None, args.rollouts)
    stds = parse_std(args.std)
    torch.set_num_threads(1)
    payload = {"scene": args.scene, "agents": list(agents), "worlds": args.worlds, "std": stds, "modes": {}}
    for mode in MODES:
        env, policy, lines = build(args.scene, agents, args.worlds, args.seed)
        payload["low_level"] = lines
        payload["std_set"] = set_action_std(env, policy, stds)
        rows = frozen_rollouts(env, policy, rest_targets(policy, agents), mode, args.rollouts, seed=args.seed)
        payload["modes"][mode] = rows
    columns = (("episode age", "episode_age", ".0f"), ("r_ic", "r_ic", ".4f"), ("d_l", "d_l", ".2f"),
               ("roots m", "roots_m", ".2f"), ("hands m", "hands_m", ".2f"), ("latent err", "latent_error", ".4f"))
    for mode in MODES:
        print(f"\n{args.scene}, {' + '.join(agents)}, {args.worlds} worlds, the policy frozen at its start: {mode} actions")
        print(f"{'rollout':>7} " + " ".join(f"{title:>11}" for title, _, _ in columns))
        for row in payload["modes"][mode]:
            print(f"{row['rollout']:>7} " + " ".join(f"{row[key]:>11{spec}}" for _, key, spec in columns))
    if args.json:
        write_text_atomic(Path(args.json), json.dumps(payload, indent=2) + "\n")
        print(f"wrote {args.json}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    main()
