"""``monsterpp train`` and ``python -m monsterpp.train`` (the entry point for ``torchrun``).

::

    monsterpp train --config synthetic_rt --run-dir runs/smoke train.max_steps=20
    torchrun --nproc_per_node 4 -m monsterpp.train --config rt_sceneflow data.root=/data/StereoData
    monsterpp train --run-dir runs/smoke --resume            # continue (config from the checkpoint)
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

from .config import DEFAULTS, ConfigError, apply_overrides, flatten, from_json, merge, to_json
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
    p.add_argument("--resume", nargs="?", const="auto", default=None, metavar="CKPT",
                   help="continue the run in --run-dir from its newest checkpoint (if any), or from CKPT")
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


def _resolve(args: argparse.Namespace) -> Dict[str, Any]:
    overrides = list(args.overrides or [])
    saved = None
    if args.resume is not None and not args.config:
        if args.resume != "auto":
            from .trainer import load_checkpoint
            saved = load_checkpoint(args.resume)["config"]
        elif args.run_dir and os.path.isfile(os.path.join(args.run_dir, "config.json")):
            with open(os.path.join(args.run_dir, "config.json")) as f:
                saved = json.load(f)
        else:
            raise ConfigError("--resume without --config needs a --run-dir holding a run (config.json)")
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
    run_dir = args.run_dir or os.path.join("runs", cfg.get("recipe") or "custom")
    from .trainer import Trainer
    resume: Any = False
    if args.resume is not None:
        resume = True if args.resume == "auto" else args.resume
    result = Trainer(cfg, run_dir, resume=resume).fit()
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
