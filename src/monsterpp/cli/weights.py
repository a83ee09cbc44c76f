"""``monsterpp weights``: list the weights known by name, download them, print where they are
(:mod:`monsterpp.weights`, :data:`monsterpp.weights.catalogue.WEIGHTS`)."""

from __future__ import annotations

import argparse
from typing import Any, List

from .common import Context

__all__ = ["add_parser", "run_list", "run_download", "run_path"]


def _entry(name: str) -> Any:
    from monsterpp.core.errors import WeightsError
    from monsterpp.weights.catalogue import find_weights, weights_names

    entry = find_weights(name)
    if entry is None:
        raise WeightsError(f"no registered weights are called {name!r}; known: {', '.join(weights_names())}")
    return entry


def run_list(args: argparse.Namespace, ctx: Context) -> int:
    """Print one row per registered file: name, model, size, licence, local state (no network)."""
    from monsterpp.weights.catalogue import WEIGHTS
    from monsterpp.weights.hub import hub_cache_dir, local_status, size_text, state_dir

    rows: List[List[str]] = [["NAME", "MODEL", "SIZE", "LICENCE", "LOCAL"]]
    # MonSter++ models first (the names --weights takes), then the priors' files (mono_weights).
    order = sorted(WEIGHTS.values(), key=lambda r: (r.kind != "stereo", not r.embedded, r.name.lower()))
    for entry in order:
        state, _ = local_status(entry)
        name = entry.name + (f" ({', '.join(entry.aliases)})" if entry.aliases else "")
        licence = entry.licence.spdx if entry.licence.commercial_use else f"{entry.licence.name} (non-commercial)"
        rows.append([name, entry.describe_model(), size_text(entry) or "unknown", licence, state])
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]) - 1)]
    for r in rows:
        print("  ".join(c.ljust(w) for c, w in zip(r, widths)) + "  " + r[-1])
    sources = sorted({e.url().rsplit("/resolve/", 1)[0] if e.direct_url is None else e.url()
                      for e in WEIGHTS.values() if not e.embedded})
    print(f"\nsources: {', '.join(sources)}; hub files are cached in {hub_cache_dir()} (set by HF_HOME / "
          f"HF_HUB_CACHE), others in {state_dir() / 'downloads'} (MONSTERPP_CACHE); fetch one with: "
          "monsterpp weights download NAME. A prior's file initialises a model's monocular branch for training "
          "(model.mono_weights), it is no model to predict with.")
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
        description="Weights known by name: the embedded default (monsterpp_tiny, alias 'default'), the official "
                    "MonSter++ / RT-MonSter++ releases, which download from Hugging Face (cjd24/MonSter-plusplus) "
                    "into the standard Hugging Face cache, and the official files of the monocular priors (Depth "
                    "Anything V1 / V2, MiDaS v3.1) that initialise a model's monocular branch for training. Every "
                    "--weights option accepts the model names.")
    sub = p.add_subparsers(dest="weights_command", metavar="ACTION", required=True)
    sub.add_parser("list", help="registered names with model, size, licence and whether they are on this machine"
                   ).set_defaults(func=run_list)
    d = sub.add_parser("download", help="download into the Hugging Face cache (verified); prints the path")
    d.add_argument("names", nargs="+", metavar="NAME")
    d.set_defaults(func=run_download)
    q = sub.add_parser("path", help="print the local file of NAME (never downloads)")
    q.add_argument("name", metavar="NAME")
    q.set_defaults(func=run_path)
