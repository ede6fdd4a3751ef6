"""Pretrain the motion VAE on every person of every clip of the scene library (or of user clips).

    python -m train.mvae --out runs/mvae [--quick] [--data DIR] [--resume]
    python -m train.mvae --ship

Writes ``DIR/mvae.pt`` (checkpoint: model, optimiser, step, history; atomically, every few hundred
steps and at the end) and ``DIR/history.json``. ``--resume`` continues from ``DIR/mvae.pt`` with
its configuration (``--steps`` may extend it). ``--ship`` makes the library MVAE shipped with the
package (``buddy_warp/assets/mvae.pt``: the default configuration on the scene library, trained
through the user cache, so a killed run resumes), the one every scene's graph is built with.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import asdict
from pathlib import Path

from buddy_warp.atomic import write_text_atomic
from buddy_warp.clip import InteractionClip, load_clip
from buddy_warp.errors import BuddyError, report_errors

# The model code (torch, Warp) is imported once the options are known to be good, so a bad option
# answers with one line and nothing else.


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m train.mvae", description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, default=Path("runs/mvae"), help="output folder (default runs/mvae)")
    p.add_argument("--data", type=Path, default=None,
                   help="folder of clip .npz files to train on (default: the scene library)")
    p.add_argument("--quick", action="store_true", help="small model and short training")
    p.add_argument("--steps", type=int, default=None, help="training steps (default: 1000, quick 600)")
    p.add_argument("--resume", action="store_true", help="continue from DIR/mvae.pt")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--device", default="cpu", help="torch device (default cpu)")
    p.add_argument("--ship", action="store_true",
                   help="make the library MVAE shipped with the package (buddy_warp/assets/mvae.pt)")
    return p


def library_clips() -> list[InteractionClip]:
    """Every clip of the scene library: the library MVAE's training set."""
    import scenes

    return [scenes.generate(scene, seed) for scene, seed in scenes.library()]


def _clips(data: Path | None) -> list[InteractionClip]:
    if data is None:
        return library_clips()
    files = sorted(data.glob("*.npz")) if data.is_dir() else []
    if not files:
        raise BuddyError(f"{data}: no clip .npz files in this folder")
    return [load_clip(f) for f in files]


def ship(device: str) -> None:
    from buddy_warp.embedding.mvae import MVAEConfig, library_mvae, model_key, mvae_key, save_model
    from buddy_warp.embedding.store import SHIPPED_MVAE

    clips = library_clips()
    key = mvae_key(MVAEConfig(), clips)
    if SHIPPED_MVAE.is_file() and model_key(SHIPPED_MVAE) == key:
        print(f"{SHIPPED_MVAE} is up to date (key {key})")
        return
    model = library_mvae(clips, device=device, use_shipped=False)
    save_model(SHIPPED_MVAE, model, key)
    print(f"wrote {SHIPPED_MVAE} (key {key}, {SHIPPED_MVAE.stat().st_size / 1e6:.1f} MB)")


@report_errors
def main(argv: list[str] | None = None) -> None:
    args = build_parser().parse_args(argv)
    if args.steps is not None and args.steps < 1:
        raise BuddyError(f"--steps must be at least 1, got {args.steps}")
    if args.ship:
        if args.data is not None or args.quick or args.steps is not None or args.resume or args.seed != 0:
            raise BuddyError("--ship trains the default configuration on the scene library: "
                             "it takes no --data, --quick, --steps, --resume or --seed")
        ship(args.device)
        return
    checkpoint = args.out / "mvae.pt"
    if checkpoint.exists() and not args.resume:
        raise BuddyError(f"{checkpoint} exists: pass --resume to continue it, or choose another --out")
    clips = _clips(args.data)
    from buddy_warp.embedding.mvae import MVAEConfig, checkpoint_config, sequences_from_clips, train_mvae

    if args.resume and checkpoint.exists():
        config = checkpoint_config(checkpoint)
    else:
        config = MVAEConfig.quick() if args.quick else MVAEConfig()
        config.seed = args.seed
    if args.steps is not None:
        config.steps = args.steps
    _, history = train_mvae(sequences_from_clips(clips), config, checkpoint, resume=args.resume, device=args.device)
    summary = {"config": asdict(config), "clips": len(clips), "history": history}
    write_text_atomic(args.out / "history.json", json.dumps(summary))
    last = history[-1] if history else {}
    print(f"wrote {checkpoint} (step {config.steps}, recon {last.get('recon', float('nan')):.4f}, "
          f"kl {last.get('kl', float('nan')):.3f})")


if __name__ == "__main__":
    main()
