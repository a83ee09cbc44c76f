"""``monsterpp demo``: the default model (or ``--weights``) on the shipped sample pair (:mod:`monsterpp.app.demo`)."""

from __future__ import annotations

import argparse
import os
from typing import Any

from .argtypes import positive_int
from .common import Context, add_device_argument, add_precision_argument, add_weights_argument, weights_label
from .runtime_options import add_runtime_arguments, predictor_from_args

__all__ = ["add_parser", "run"]


def run(args: argparse.Namespace, ctx: Context) -> int:
    """Execute ``demo``; returns the exit status."""
    from monsterpp.app.demo import demo_inputs, load_demo_pair, run_demo

    files = demo_inputs(args.left, args.right, args.gt)
    pair = load_demo_pair(files)
    predictor = predictor_from_args(args, ctx)
    what = weights_label(args.weights)
    result = run_demo(predictor, files, args.out, weights=what, pair=pair)
    m = result.metrics
    if m is not None:
        h, w = result.size
        print(f"monsterpp demo: {what} on {files['left']} ({w}x{h}): EPE {m['epe']:.2f} px, bad-1 {m['bad1']:.1f}%, "
              f"bad-2 {m['bad2']:.1f}%, bad-3 {m['bad3']:.1f}%")
    print(f"monsterpp demo: wrote {', '.join(result.written)} to {result.out}")
    return 0


def add_parser(subparsers: Any) -> None:
    """Register ``demo`` (``func=run``)."""
    p = subparsers.add_parser(
        "demo", help="run the default model (or --weights) on the shipped sample pair",
        description="Estimate disparity for the sample pair in assets/sample/ (or --left/--right), write the "
                    "disparity (PFM, 16-bit PNG), its colour image and a labelled side-by-side picture into --out, "
                    "and print EPE and bad-1/2/3 against the ground truth. Needs no network with the default model.")
    add_weights_argument(p)
    p.add_argument("--out", default=os.path.join("out", "demo"), metavar="DIR", help="output folder (default: out/demo)")
    p.add_argument("--left", metavar="L", help="left image (default: the sample's)")
    p.add_argument("--right", metavar="R", help="right image (default: the sample's)")
    p.add_argument("--gt", metavar="GT", help="ground-truth disparity PFM for --left (default: the sample's)")
    p.add_argument("--iters", type=positive_int, metavar="N", help="refinement iterations (default: the model's)")
    p.add_argument("--max-disp", type=positive_int, metavar="D", help="maximum disparity (default: the model's)")
    add_device_argument(p)
    add_precision_argument(p)
    add_runtime_arguments(p)
    p.set_defaults(func=run)
