"""``monsterpp train`` and ``python -m monsterpp.train`` (the entry point for ``torchrun``).

::

    monsterpp train --config synthetic_rt --run-dir runs/smoke train.max_steps=20
    torchrun --nproc_per_node 4 -m monsterpp.train --config rt_sceneflow data.root=/data/StereoData
    monsterpp train --run-dir runs/smoke --resume            # continue (config from the run dir)
    monsterpp train --list                                   # recipes

Overrides are ``key=value`` with dotted keys (``optim.lr=1e-4``, ``augment.crop_size=320,736``);
a key that is unique as a last component may be given short (``max_steps=2`` = ``train.max_steps``).
The trainer's progress lines (``monsterpp.train`` logger) are printed as ``monsterpp train: ...``.
"""

from __future__ import annotations

import argparse
import os
import sys
from typing import Any, Optional, Sequence

from .common import Context

__all__ = ["add_parser", "run", "main", "build_parser"]


def _add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", "-c", metavar="NAME", help="recipe name (see --list)")
    p.add_argument("--run-dir", metavar="DIR", help="output folder (default: runs/<recipe>)")
    p.add_argument("--resume", action="store_true",
                   help="continue the run in --run-dir from its newest checkpoint, if it has one (else start it)")
    p.add_argument("--resume-from", metavar="CKPT", help="continue from this training checkpoint")
    p.add_argument("--stop-at", type=int, metavar="STEP",
                   help="stop with a checkpoint at this global step, keeping the schedule of train.max_steps")
    p.add_argument("--list", action="store_true", help="list the recipes and exit")
    p.add_argument("--print-config", action="store_true", help="print the merged config as JSON and exit")
    p.add_argument("overrides", nargs="*", metavar="KEY=VALUE", help="config overrides, e.g. optim.lr=1e-4")


def add_parser(subparsers: Any) -> None:
    """Register ``train`` (``func=run``)."""
    p = subparsers.add_parser(
        "train", help="train a model (a recipe of the paper, or procedural scenes)",
        description="Train MonSter++ / RT-MonSter++ with a recipe; single process or under torchrun "
                    "(torchrun --nproc_per_node N -m monsterpp.train ...). Overrides: KEY=VALUE.")
    _add_arguments(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace, ctx: Optional[Context] = None) -> int:
    """Execute ``train``; returns the exit status."""
    from monsterpp.train.config import ConfigError, to_json
    from monsterpp.train.recipes import RECIPES, recipe_names, run_config

    from . import log_to_stderr

    if args.list:
        names = recipe_names()
        width = max(len(n) for n in names)
        for name in names:
            print(f"{name:{width}s}  {RECIPES[name].get('description', '')}")
        return 0
    run_dir = args.run_dir or os.path.join("runs", args.config or "custom")
    cfg = run_config(args.config, args.overrides or [], run_dir, resume=args.resume, resume_from=args.resume_from)
    if args.print_config:
        print(to_json(cfg))
        return 0
    from monsterpp.train.prior import is_prior_run

    if is_prior_run(cfg):
        return _train_prior(cfg, run_dir, args)
    from monsterpp.train.trainer import Trainer

    resume: Any = args.resume_from or bool(args.resume)
    if args.stop_at is not None and args.stop_at < 1:
        raise ConfigError(f"--stop-at must be a positive step, got {args.stop_at}")
    with log_to_stderr("monsterpp.train", "monsterpp train: ", stream=sys.stdout):
        result = Trainer(cfg, run_dir, resume=resume, stop_at=args.stop_at).fit()
    return 0 if result is not None else 1


def _train_prior(cfg: Any, run_dir: str, args: argparse.Namespace) -> int:
    """A recipe whose model is a monocular prior: train it alone and write ``RUN_DIR/prior.pth``."""
    from monsterpp.train.config import ConfigError, to_json
    from monsterpp.train.prior import PRIOR_FILE, train_prior

    from . import log_to_stderr

    if args.resume or args.resume_from or args.stop_at is not None:
        raise ConfigError("training a monocular prior runs in one go: --resume, --resume-from and --stop-at are for "
                          "MonSter++ runs")
    out = os.path.join(run_dir, PRIOR_FILE)
    os.makedirs(run_dir, exist_ok=True)
    with open(os.path.join(run_dir, "config.json"), "w") as f:
        f.write(to_json(cfg))
    with log_to_stderr("monsterpp.train", "monsterpp train: ", stream=sys.stdout):
        result = train_prior(cfg, out)
    print(f"prior {cfg['model']['name']}: {int(result['steps'])} steps in {result['seconds'] / 60:.1f} min, final ssi "
          f"loss {result['loss']:.4f}; written to {out} (use it as model.mono_weights={out})")
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The parser of ``python -m monsterpp.train`` (the options of ``monsterpp train``)."""
    p = argparse.ArgumentParser(prog="python -m monsterpp.train", description="Train MonSter++ / RT-MonSter++.")
    _add_arguments(p)
    return p


def main(argv: Optional[Sequence[str]] = None) -> int:
    """``python -m monsterpp.train``: same options as ``monsterpp train`` (options and overrides may mix)."""
    from monsterpp.train.config import ConfigError

    from .common import flag_message

    p = build_parser()
    args = p.parse_intermixed_args(argv)
    try:
        return run(args)
    except (ConfigError, OSError, ValueError) as e:
        print(f"monsterpp train: error: {flag_message(' '.join(str(e).split()), p)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
