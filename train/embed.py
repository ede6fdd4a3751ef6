"""Learn a scene's embedded interaction graph, or run the paper's ablation of it.

    python -m train.embed --scene handshake --edges 4 --out runs/handshake
    python -m train.embed evaluate --scene handshake --out runs/ablation [--quick]

The first writes ``DIR/eig.npz`` (edge 0 the root edge; per frame character 1's selection as
(vertex of character 1, vertex of character 2)) and ``DIR/selected_edges.png``. ``evaluate``
trains E0, E1, E4, E8, EF and ER with the same budget (``--seeds`` models each, default 3), rolls
each out for 120 frames from 500 random starts, scores the world joint MSE (mean over the seeds),
and writes ``DIR/ablation.json``, ``DIR/ablation.png`` and ``DIR/region_heatmap.png``.
The decoder is the library's pretrained MVAE (trained and cached on first use) unless ``--mvae``
names a checkpoint of ``python -m train.mvae``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import asdict
from pathlib import Path

from buddy_warp.atomic import write_text_atomic
from buddy_warp.clip import InteractionClip, load_clip
from buddy_warp.errors import BuddyError, report_errors

# The model code (torch, Warp) is imported once the options and the clip are known to be good, so
# a bad option or an unknown scene answers with one line and nothing else.


def _common(p: argparse.ArgumentParser, out_default: str) -> None:
    p.add_argument("--scene", default="handshake", help="scene name (python -m scenes list); default handshake")
    p.add_argument("--scene-seed", type=int, default=0, help="variant of the scene (default 0)")
    p.add_argument("--clip", type=Path, default=None, help="a clip .npz to use instead of --scene")
    p.add_argument("--out", type=Path, default=Path(out_default), help=f"output folder (default {out_default})")
    p.add_argument("--mvae", type=Path, default=None, help="MVAE checkpoint (default: the library's, cached)")
    p.add_argument("--quick", action="store_true", help="small models and short training")
    p.add_argument("--iterations", type=int, default=None, help="embedding training iterations per model")
    p.add_argument("--seed", type=int, default=0, help="training seed")
    p.add_argument("--device", default="cpu", help="torch device (default cpu)")
    p.add_argument("--threads", type=int, default=1,
                   help="torch CPU threads (default 1: the models are small and extra threads mostly "
                   "contend; 0: torch's choice)")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m train.embed", description=__doc__.splitlines()[0],
                                epilog="python -m train.embed evaluate --help: the ablation")
    _common(p, "runs/embed")
    p.add_argument("--edges", type=int, default=4, help="edges of the graph, the root edge included (default 4)")
    return p


def build_evaluate_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m train.embed evaluate",
                                description="The ablation: E0, E1, E4, E8, EF, ER with the same budget each, "
                                "scored by the world joint MSE (m^2) of autoregressive rollouts of both "
                                "characters, averaged over the start frames and the training seeds; "
                                "ablation.json also splits it into body pose (local) and root drift (root).")
    _common(p, "runs/ablation")
    p.add_argument("--starts", type=int, default=500, help="random rollout start frames (default 500)")
    p.add_argument("--frames", type=int, default=120, help="frames per rollout (default 120)")
    p.add_argument("--seeds", type=int, default=3,
                   help="models trained per variant, with training seeds --seed, --seed+1, ...; the score "
                   "is their mean (default 3: one model's score varies by tens of percent with the seed)")
    return p


def _clip(args: argparse.Namespace) -> InteractionClip:
    if args.clip is not None:
        return load_clip(args.clip)
    import scenes

    return scenes.generate(args.scene, args.scene_seed)


def _mvae(args: argparse.Namespace):
    from buddy_warp.embedding.mvae import library_mvae, load_mvae

    if args.mvae is not None:
        return load_mvae(args.mvae, args.device)
    return library_mvae(quick=args.quick, device=args.device)


def _check_counts(args: argparse.Namespace, names: tuple[str, ...]) -> None:
    for name in names:
        value = getattr(args, name)
        if value is not None and value < 1:
            raise BuddyError(f"--{name} must be at least 1, got {value}")


def fit(args: argparse.Namespace) -> None:
    if args.edges < 1:
        raise BuddyError(f"--edges must be at least 1 (edge 0 is the root edge), got {args.edges}")
    _check_counts(args, ("iterations",))
    clip = _clip(args)
    from buddy_warp.embedding.embed import build_eig
    from buddy_warp.embedding.plots import plot_selected_edges

    eig = build_eig(clip, edges=args.edges, quick=args.quick, iterations=args.iterations, mvae=_mvae(args),
                    device=args.device, seed=args.seed, progress=True)
    eig.save(args.out / "eig.npz")
    plot_selected_edges(eig, args.out / "selected_edges.png")
    print(f"wrote {args.out / 'eig.npz'} ({eig.num_frames} frames, {eig.num_edges} edges) and selected_edges.png")


def evaluate(args: argparse.Namespace) -> None:
    _check_counts(args, ("iterations", "starts", "frames", "seeds"))
    start = time.perf_counter()
    clip = _clip(args)
    from buddy_warp.embedding.ablation import AblationConfig, run_ablation
    from buddy_warp.embedding.embed import EmbedConfig
    from buddy_warp.embedding.plots import plot_ablation, plot_region_heatmap
    from buddy_warp.embedding.selector import ABLATION_VARIANTS

    mvae = _mvae(args)
    embed_config = EmbedConfig.quick() if args.quick else EmbedConfig()
    embed_config.seed = args.seed
    if args.iterations is not None:
        embed_config.iterations = args.iterations
    config = AblationConfig(starts=args.starts, frames=args.frames, seed=args.seed, seeds=args.seeds)
    result = run_ablation(clip, mvae, embed_config, config, device=args.device)
    names = [v.name for v in ABLATION_VARIANTS]
    result["scene"] = clip.scene
    result["embed_config"] = asdict(embed_config)
    result["ablation_config"] = asdict(config)
    result["mvae_config"] = asdict(mvae.config)
    result["wall_s"] = round(time.perf_counter() - start, 1)
    write_text_atomic(args.out / "ablation.json", json.dumps(result, indent=1))
    plot_ablation(result, names, args.out / "ablation.png")
    plot_region_heatmap(result["regions"], result["region_names"], args.out / "region_heatmap.png")
    print("  ".join(f"{n} {result[n]:.4g}±{result['std'][n]:.2g}" for n in names)
          + f"   (world joint MSE, m^2; mean±std over {args.seeds} seeds; {result['wall_s']} s)")
    print(f"wrote {args.out / 'ablation.json'}, ablation.png, region_heatmap.png")


@report_errors
def main(argv: list[str] | None = None) -> None:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["evaluate"]:
        args = build_evaluate_parser().parse_args(argv[1:])
        command = evaluate
    else:
        args = build_parser().parse_args(argv)
        command = fit
    if args.threads > 0:
        import torch

        torch.set_num_threads(args.threads)
    command(args)


if __name__ == "__main__":
    main()
