"""``monsterpp weights``: list the weights known by name, download them, print where they are
(:mod:`monsterpp.weights`, :data:`monsterpp.registry.WEIGHTS`)."""

from __future__ import annotations

import argparse
from typing import Any, List

from .common import Context

__all__ = ["add_parser", "run_list", "run_download", "run_path"]


def _entry(name: str) -> Any:
    from monsterpp.errors import WeightsError
    from monsterpp.registry import find_weights, weights_names

    entry = find_weights(name)
    if entry is None:
        raise WeightsError(f"no registered weights are called {name!r}; known: {', '.join(weights_names())}")
    return entry


def run_list(args: argparse.Namespace, ctx: Context) -> int:
    """Print one row per registered file: name, model, size, licence, local state (no network)."""
    from monsterpp.registry import WEIGHTS
    from monsterpp.weights.hub import hub_cache_dir, local_status, size_text

    rows: List[List[str]] = [["NAME", "MODEL", "SIZE", "LICENCE", "LOCAL"]]
    for entry in sorted(WEIGHTS.values(), key=lambda r: (not r.embedded, r.name.lower())):
        state, _ = local_status(entry)
        name = entry.name + (f" ({', '.join(entry.aliases)})" if entry.aliases else "")
        licence = entry.licence.spdx if entry.licence.commercial_use else f"{entry.licence.name} (non-commercial)"
        rows.append([name, entry.describe_model(), size_text(entry) or "unknown", licence, state])
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]) - 1)]
    for r in rows:
        print("  ".join(c.ljust(w) for c, w in zip(r, widths)) + "  " + r[-1])
    repos = sorted({e.repo_id for e in WEIGHTS.values() if e.repo_id})
    print(f"\nhub files: {', '.join('https://huggingface.co/' + r for r in repos)}; cached in {hub_cache_dir()} "
          "(set by HF_HOME / HF_HUB_CACHE); fetch one with: monsterpp weights download NAME")
    return 0


def run_download(args: argparse.Namespace, ctx: Context) -> int:
    """Download (or find in the cache), verify and print the path of each named file."""
    from monsterpp.weights.hub import download

    for name in args.names:
        print(download(_entry(name)))
    return 0


def run_path(args: argparse.Namespace, ctx: Context) -> int:
    """Print the local file of a name without downloading anything."""
    from monsterpp.weights.hub import resolve_entry

    print(resolve_entry(_entry(args.name), allow_download=False))
    return 0


def add_parser(subparsers: Any) -> None:
    """Register ``weights list|download|path``."""
    p = subparsers.add_parser(
        "weights", help="list, download and locate weights known by name",
        description="Weights known by name: the embedded default (monsterpp_tiny, alias 'default') and the official "
                    "MonSter++ / RT-MonSter++ releases, which download from Hugging Face (cjd24/MonSter-plusplus) "
                    "into the standard Hugging Face cache. Every --weights option accepts these names.")
    sub = p.add_subparsers(dest="weights_command", metavar="ACTION", required=True)
    sub.add_parser("list", help="registered names with model, size, licence and whether they are on this machine"
                   ).set_defaults(func=run_list)
    d = sub.add_parser("download", help="download into the Hugging Face cache (verified); prints the path")
    d.add_argument("names", nargs="+", metavar="NAME")
    d.set_defaults(func=run_download)
    q = sub.add_parser("path", help="print the local file of NAME (never downloads)")
    q.add_argument("name", metavar="NAME")
    q.set_defaults(func=run_path)
