"""``monsterpp cache list|clear``: the runtimes' export cache (:mod:`monsterpp.runtimes.cache`)."""

from __future__ import annotations

import argparse
import json
from typing import Any

from .common import Context

__all__ = ["add_parser", "run"]


def _size(n: int) -> str:
    for unit in ("B", "KiB", "MiB", "GiB"):
        if n < 1024 or unit == "GiB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1024
    return f"{n} B"  # pragma: no cover


def run(args: argparse.Namespace, ctx: Context) -> int:
    """Execute ``cache``; returns the exit status."""
    from monsterpp.runtimes.cache import cache_root, clear_entries, list_entries

    root = cache_root(args.cache_dir)
    if args.action == "list":
        if args.names:
            raise ValueError("monsterpp cache list takes no names (they are for clear)")
        entries = list_entries(root)
        if args.json:
            print(json.dumps([{"name": e.path.name, "key": e.key.to_dict(), "artefacts": e.artefacts(),
                               "bytes": e.size_bytes()} for e in entries], indent=1))
            return 0
        if not entries:
            print(f"monsterpp cache: no entries in {root}")
            return 0
        print(f"monsterpp cache: {len(entries)} entr{'y' if len(entries) == 1 else 'ies'} in {root}")
        for e in entries:
            print(f"  {e.path.name}  {_size(e.size_bytes()):>10s}  weights {e.key.weights[:12]}  "
                  f"{e.key.describe()}  [{', '.join(e.artefacts()) or 'incomplete'}]")
        return 0
    removed = clear_entries(args.names or None, root)
    print(f"monsterpp cache: removed {len(removed)} entr{'y' if len(removed) == 1 else 'ies'} from {root}"
          + "".join(f"\n  {n}" for n in removed))
    return 0


def add_parser(subparsers: Any) -> None:
    """Register ``cache`` (``func=run``)."""
    p = subparsers.add_parser(
        "cache", help="list or remove the exported graphs of --runtime onnxruntime/openvino",
        description="The exported graphs and compiled models of the runtimes, under $MONSTERPP_CACHE/runtimes "
                    "(default ~/.cache/huggingface/monsterpp/runtimes), one entry per weights, variant, "
                    "iterations, max_disp, opset, padded size and interface.")
    p.add_argument("action", choices=("list", "clear"), help="list: show the entries; clear: remove them")
    p.add_argument("names", nargs="*", metavar="NAME",
                   help="clear: only these entries (names or unique prefixes, as list shows them)")
    p.add_argument("--cache-dir", metavar="DIR", help="the cache folder (default: $MONSTERPP_CACHE/runtimes)")
    p.add_argument("--json", action="store_true", help="list: as JSON")
    p.set_defaults(func=run)
