"""``monsterpp app``: serve the browser app (Gradio, :mod:`monsterpp.app`) on this machine."""

from __future__ import annotations

import argparse
import os
from typing import Any

from monsterpp.core.errors import MonsterError

from .common import WEIGHTS_ENV, Context
from .argtypes import memory_budget
from .runtime_options import add_runtime_arguments, runtime_options

__all__ = ["add_parser", "run"]


def run(args: argparse.Namespace, ctx: Context) -> int:
    """Execute ``app``: serve until interrupted; returns the exit status."""
    # No usage statistics or update checks: the app must start (and be tested) without internet.
    os.environ.setdefault("GRADIO_ANALYTICS_ENABLED", "False")
    try:
        import gradio  # noqa: F401
    except ImportError:
        raise MonsterError("monsterpp app needs Gradio, which is not installed: pip install 'monsterpp[app]'") from None
    from monsterpp.app import ModelCache, build_app
    from monsterpp.inference.build import open_runtime

    if args.dynamic_shape:
        raise ValueError("--dynamic-shape is not offered by the app (one graph per padded size)")
    _, device = open_runtime(runtime_options(args))
    cache = ModelCache(device)
    if args.weights:
        # A file or a registered name; one that does not fit is reported now, not on the first click.
        cache.get(args.weights)
    demo = build_app(args.weights, device=device, cache=cache, runtime=args.runtime, threads=args.threads,
                     max_memory=None if args.max_memory == "none" else args.max_memory)
    demo.queue(default_concurrency_limit=1)  # one forward pass at a time: they share the model and the CPU
    _, url, _ = demo.launch(server_name=args.host, server_port=args.port, prevent_thread_lock=True,
                            ssr_mode=False, quiet=True, show_error=True)
    print(f"monsterpp app: serving on {url.rstrip('/')} (Ctrl+C stops)", flush=True)
    try:
        demo.block_thread()
    except KeyboardInterrupt:
        pass
    finally:
        demo.close()
    return 0


def add_parser(subparsers: Any) -> None:
    """Register ``app`` (``func=run``)."""
    p = subparsers.add_parser(
        "app", help="serve a browser app: upload a pair, see disparity and a 3-D point cloud",
        description="Start the Gradio web app on HOST:PORT (default 127.0.0.1:7860, this machine only).")
    p.add_argument("--weights", metavar="W", help=f"checkpoint file or registered name (default, Mix_all_large, ...) "
                                                  f"filled in at start (default: ${WEIGHTS_ENV})")
    p.add_argument("--host", default="127.0.0.1", help="address to listen on (0.0.0.0: every interface)")
    p.add_argument("--port", type=int, default=7860, help="port (default 7860)")
    p.add_argument("--device", default="auto", help="auto (default: cuda if available), cpu, cuda, cuda:N")
    p.add_argument("--max-memory", default="auto", type=memory_budget, metavar="SIZE",
                   help="peak memory budget of a pair (e.g. 8G; default auto: this machine's memory; none: no "
                        "budget): a larger pair runs in row strips that fit it, or is refused in one line")
    add_runtime_arguments(p)
    p.set_defaults(func=run)
