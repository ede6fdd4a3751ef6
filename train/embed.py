"""Learn a scene's embedded interaction graph, ship the built-in scenes' graphs, or run the paper's ablation.

    python -m train.embed --scene handshake --edges 4 --out runs/handshake [--rebuild]
    python -m train.embed --demo A.bvh,B.bvh --out runs/mine     (one's own demonstration: scenes.demo)
    python -m train.embed ship [--rebuild]
    python -m train.embed evaluate --scene handshake --out runs/ablation [--quick] [--workers N]
    python -m train.embed report [--figure docs/embedding_heatmap.png]

The first writes ``DIR/eig.npz`` (edge 0 the root edge; per frame character 1's selection as
(vertex of character 1, vertex of character 2)) and ``DIR/selected_edges.png``; the graph comes
from ``buddy_warp.embedding.graph_for_clip`` with the transfer job's defaults (shipped with the
package, else from the user cache, else built and cached; ``--rebuild`` builds anew). ``ship``
writes the graphs of the built-in scenes (seed 0) into the package (``buddy_warp/assets/graphs``),
after ``python -m train.mvae --ship``. ``evaluate`` trains E0, E1, E4, E8, EF and ER with the
same budget (``--seeds`` models each, default 3), rolls each out for 120 frames from 500 random
starts, scores the world joint MSE (mean over the seeds), and writes ``DIR/ablation.json``,
``DIR/ablation.png`` and ``DIR/region_heatmap.png`` (``--workers`` trains the models in that many
processes, with the same numbers). The decoder is the library MVAE (shipped, or
trained on the scene library and cached) unless ``--mvae`` names a checkpoint of ``python -m train.mvae``.
``report`` summarises the built-in scenes' default graphs (those ``graph_for_clip`` gives the
transfer job): the edges picked and how often, the contact coverage, and the heat map by body region
(``--figure``); it prints the markdown tables of ``docs/embedding.md``.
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
from scenes.demo import add_demo_arguments, demo_from_args, demo_report

# The model code (torch, Warp) is imported once the options and the clip are known to be good, so
# a bad option or an unknown scene answers with one line and nothing else.


def _common(p: argparse.ArgumentParser, out_default: str) -> None:
    source = p.add_mutually_exclusive_group()
    source.add_argument("--scene", default="handshake", help="scene name (python -m scenes list); default handshake")
    source.add_argument("--clip", type=Path, default=None, help="a clip .npz to use as it is instead of --scene")
    add_demo_arguments(p, source)
    p.add_argument("--scene-seed", type=int, default=0, help="variant of the scene (default 0)")
    p.add_argument("--out", type=Path, default=Path(out_default), help=f"output folder (default {out_default})")
    p.add_argument("--mvae", type=Path, default=None, help="MVAE checkpoint (default: the library's, cached)")
    p.add_argument("--quick", action="store_true", help="small models and short training")
    p.add_argument("--iterations", type=int, default=None, help="embedding training iterations per model")
    p.add_argument("--seed", type=int, default=0, help="training seed")
    p.add_argument("--device", default="cpu", help="torch device (default cpu)")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m train.embed", description=__doc__.splitlines()[0],
                                epilog="python -m train.embed ship --help: the shipped graphs; "
                                "python -m train.embed evaluate --help: the ablation; "
                                "python -m train.embed report --help: what the shipped graphs hold")
    _common(p, "runs/embed")
    p.add_argument("--edges", type=int, default=None,
                   help="edges of the graph, the root edge included (default: the transfer job's, "
                   "buddy_warp.embedding.DEFAULT_EDGES)")
    p.add_argument("--rebuild", action="store_true", help="build the graph anew even if shipped or cached")
    return p


def build_ship_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m train.embed ship",
                                description="Build the built-in scenes' graphs (seed 0, the default settings) "
                                "with the shipped MVAE and write them into buddy_warp/assets/graphs.")
    p.add_argument("--rebuild", action="store_true", help="build every graph anew even if shipped or cached")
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
                   "is their mean (default 3: one model's score varies with the seed)")
    p.add_argument("--workers", type=int, default=1,
                   help="processes training the models side by side, one torch thread each (default 1); "
                   "the numbers do not depend on it")
    p.add_argument("--fixed-edges", default=None, metavar="OWN-PARTNER,...",
                   help="instead of the paper's variants, the forced-edge probe: the root edge alone and the root "
                   "edge plus each listed edge (joint of one's own - joint of the partner, the same for both "
                   "characters), e.g. pelvis-r_wrist,r_wrist-r_wrist")
    return p


def build_report_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m train.embed report",
                                description="The built-in scenes' default graphs: edges picked, contact coverage, "
                                "and the heat map by body region.")
    p.add_argument("--figure", type=Path, default=Path("docs/embedding_heatmap.png"),
                   help="heat map file (default docs/embedding_heatmap.png)")
    p.add_argument("--json", type=Path, default=None, help="also write the summaries here")
    return p


def _clip(args: argparse.Namespace) -> InteractionClip:
    demo = demo_from_args(args)
    if demo is not None:
        print("\n".join(demo_report(demo)), file=sys.stderr)
        return demo
    if args.clip is not None:
        return load_clip(args.clip)
    import scenes

    return scenes.generate(args.scene, args.scene_seed)


def _library_clips() -> list[InteractionClip]:
    """Every clip of the scene library: the library MVAE's training set."""
    import scenes

    return [scenes.generate(scene, seed) for scene, seed in scenes.library()]


def _mvae(args: argparse.Namespace):
    """The checkpoint of ``--mvae``, else the library MVAE of the run's size (shipped, cached or trained)."""
    from buddy_warp.embedding.mvae import library_mvae, load_mvae

    if args.mvae is not None:
        return load_mvae(args.mvae, args.device)
    return library_mvae(_library_clips(), quick=args.quick, device=args.device)


def _check_counts(args: argparse.Namespace, names: tuple[str, ...]) -> None:
    for name in names:
        value = getattr(args, name)
        if value is not None and value < 1:
            raise BuddyError(f"--{name} must be at least 1, got {value}")


def fit(args: argparse.Namespace) -> None:
    if args.edges is not None and args.edges < 1:
        raise BuddyError(f"--edges must be at least 1 (edge 0 is the root edge), got {args.edges}")
    _check_counts(args, ("iterations",))
    clip = _clip(args)
    from buddy_warp.embedding import DEFAULT_EDGES, EmbedConfig, graph_for_clip
    from buddy_warp.embedding.plots import plot_selected_edges

    config = EmbedConfig.quick() if args.quick else EmbedConfig()
    if args.iterations is not None:
        config.iterations = args.iterations
    edges = DEFAULT_EDGES if args.edges is None else args.edges
    eig, source = graph_for_clip(clip, edges=edges, seed=args.seed, rebuild=args.rebuild, mvae=_mvae(args),
                                 config=config, device=args.device)
    eig.save(args.out / "eig.npz")
    plot_selected_edges(eig, args.out / "selected_edges.png")
    print(f"wrote {args.out / 'eig.npz'} ({eig.num_frames} frames, {eig.num_edges} edges; {source}) "
          "and selected_edges.png")


def ship(args: argparse.Namespace) -> None:
    import scenes

    from buddy_warp.embedding import ship_graphs

    clips = [scenes.generate(scene, 0) for scene in scenes.SCENE_NAMES]
    for path, source in ship_graphs(clips, _library_clips(), rebuild=args.rebuild):
        print(f"{path} ({source}, {path.stat().st_size / 1e3:.0f} kB)")


def report(args: argparse.Namespace) -> None:
    import scenes

    from buddy_warp.embedding import graph_for_clip
    from buddy_warp.embedding.ablation import BODY_REGIONS
    from buddy_warp.embedding.plots import plot_region_heatmap
    from buddy_warp.embedding.report import graph_report, report_markdown

    library = _library_clips()
    reports = [graph_report(graph_for_clip(scenes.generate(scene, 0), training_clips=library)[0])
               for scene in scenes.SCENE_NAMES]
    regions = {r["scene"]: r["regions"] for r in reports}
    regions["all scenes"] = [[sum(r["regions"][a][b] for r in reports) for b in range(len(BODY_REGIONS))]
                             for a in range(len(BODY_REGIONS))]
    plot_region_heatmap(regions, list(BODY_REGIONS), args.figure, columns=3,
                        own="character 1's region", partner="character 2's region")
    if args.json is not None:
        write_text_atomic(args.json, json.dumps(reports, indent=1))
    print(report_markdown(reports), end="")
    print(f"wrote {args.figure}")


def evaluate(args: argparse.Namespace) -> None:
    _check_counts(args, ("iterations", "starts", "frames", "seeds", "workers"))
    start = time.perf_counter()
    clip = _clip(args)
    from buddy_warp.embedding.ablation import AblationConfig, run_ablation
    from buddy_warp.embedding.embed import EmbedConfig
    from buddy_warp.embedding.plots import plot_ablation, plot_region_heatmap
    from buddy_warp.embedding.selector import ABLATION_VARIANTS, forced_edge_variants

    variants = ABLATION_VARIANTS if args.fixed_edges is None else forced_edge_variants(args.fixed_edges.split(","))
    mvae = _mvae(args)
    embed_config = EmbedConfig.quick() if args.quick else EmbedConfig()
    embed_config.seed = args.seed
    if args.iterations is not None:
        embed_config.iterations = args.iterations
    config = AblationConfig(starts=args.starts, frames=args.frames, seed=args.seed, seeds=args.seeds)
    result = run_ablation(clip, mvae, embed_config, config, variants, device=args.device, workers=args.workers)
    names = [v.name for v in variants]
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
        evaluate(build_evaluate_parser().parse_args(argv[1:]))
    elif argv[:1] == ["report"]:
        report(build_report_parser().parse_args(argv[1:]))
    elif argv[:1] == ["ship"]:
        ship(build_ship_parser().parse_args(argv[1:]))
    else:
        fit(build_parser().parse_args(argv))


if __name__ == "__main__":
    main()
