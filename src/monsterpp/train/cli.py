"""``monsterpp train`` and ``python -m monsterpp.train`` (the entry point for ``torchrun``).

::

    monsterpp train --config synthetic_rt --run-dir runs/smoke train.max_steps=20
    torchrun --nproc_per_node 4 -m monsterpp.train --config rt_sceneflow data.root=/data/StereoData
    monsterpp train --run-dir runs/smoke --resume            # continue (config from the run dir)
    monsterpp train --list                                   # recipes

Overrides are ``key=value`` with dotted keys (``optim.lr=1e-4``, ``augment.crop_size=320,736``);
a key that is unique as a last component may be given short (``max_steps=2`` = ``train.max_steps``).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from typing import Any, Dict, List, Optional, Sequence

from .config import DEFAULTS, ConfigError, apply_overrides, flatten, merge, to_json
from .recipes import RECIPES, recipe, recipe_names

__all__ = ["add_parser", "main", "build_config", "expand_short_keys"]


def expand_short_keys(items: Sequence[str]) -> List[str]:
    """``max_steps=2`` -> ``train.max_steps=2`` where the last component names exactly one key."""
    keys = list(flatten(DEFAULTS).keys())
    out = []
    for item in items:
        k, sep, v = item.partition("=")
        if sep and "." not in k and k not in DEFAULTS:
            hits = [full for full in keys if full.rsplit(".", 1)[-1] == k]
            if len(hits) == 1:
                item = f"{hits[0]}={v}"
            elif len(hits) > 1:
                raise ConfigError(f"override key {k!r} is ambiguous: {', '.join(hits)}")
        out.append(item)
    return out


def build_config(name: Optional[str], overrides: Sequence[str] = (), base: Optional[Dict[str, Any]] = None) -> Dict[str, Any]:
    """Recipe ``name`` (or ``base``, e.g. a saved config) with ``key=value`` overrides applied."""
    if base is not None:
        cfg = merge(DEFAULTS, base)
    elif name:
        cfg = recipe(name)
    else:
        raise ConfigError("--config NAME is required (see monsterpp train --list)")
    return apply_overrides(cfg, expand_short_keys(overrides))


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
    p = subparsers.add_parser(
        "train", help="train a model (a recipe of the paper, or procedural scenes)",
        description="Train MonSter++ / RT-MonSter++ with a recipe; single process or under torchrun "
                    "(torchrun --nproc_per_node N -m monsterpp.train ...). Overrides: KEY=VALUE.")
    _add_arguments(p)
    p.set_defaults(func=run)


def _run_dir(args: argparse.Namespace) -> str:
    return args.run_dir or os.path.join("runs", args.config or "custom")


def _resolve(args: argparse.Namespace) -> Dict[str, Any]:
    """The run's config. Resuming starts from the *saved* config (the run dir's ``config.json`` or the
    checkpoint's) and applies this command line's overrides on top, so repeating the original command
    with ``--resume`` (a preemptible job) continues the same run."""
    overrides = list(args.overrides or [])
    saved = None
    if args.resume_from:
        from .trainer import load_checkpoint
        saved = load_checkpoint(args.resume_from)["config"]
    elif args.resume and os.path.isfile(os.path.join(_run_dir(args), "config.json")):
        with open(os.path.join(_run_dir(args), "config.json")) as f:
            saved = json.load(f)
    if saved is not None and args.config and saved.get("recipe") not in (args.config, "", None):
        raise ConfigError(f"the run to resume used recipe {saved.get('recipe')!r}, not {args.config!r}")
    if saved is None and args.resume and not args.config:
        raise ConfigError(f"--resume without --config needs a run dir holding a run ({_run_dir(args)}/config.json)")
    return build_config(args.config, overrides, base=saved)


def run(args: argparse.Namespace) -> int:
    if args.list:
        for name in recipe_names():
            print(f"{name:20s} {RECIPES[name].get('description', '')}")
        return 0
    cfg = _resolve(args)
    if args.print_config:
        print(to_json(cfg))
        return 0
    from .trainer import Trainer
    resume: Any = args.resume_from or bool(args.resume)
    if args.stop_at is not None and args.stop_at < 1:
        raise ConfigError(f"--stop-at must be a positive step, got {args.stop_at}")
    result = Trainer(cfg, _run_dir(args), resume=resume, stop_at=args.stop_at).fit()
    return 0 if result is not None else 1


def main(argv: Optional[Sequence[str]] = None) -> int:
    """``python -m monsterpp.train``: same options as ``monsterpp train`` (options and overrides may mix)."""
    p = argparse.ArgumentParser(prog="python -m monsterpp.train", description="Train MonSter++ / RT-MonSter++.")
    _add_arguments(p)
    args = p.parse_intermixed_args(argv)
    try:
        return run(args)
    except (ConfigError, OSError, ValueError) as e:
        print(f"monsterpp train: error: {' '.join(str(e).split())}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
