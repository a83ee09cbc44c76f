"""``monsterpp evaluate``: score a method on a benchmark split (registered by ``monsterpp.cli``)."""

from __future__ import annotations

import argparse
import sys
from typing import Any

__all__ = ["add_parser", "run"]


def add_parser(subparsers: Any) -> None:
    """Register the ``evaluate`` subcommand (``func=run``) on an argparse subparsers object."""
    from monsterpp.eval.evaluate import BENCHMARKS
    from monsterpp.eval.mvs_evaluate import MVS_BENCHMARKS, add_mvs_arguments

    p = subparsers.add_parser(
        "evaluate", help="score a model (or SGBM) on a benchmark split",
        description="Run a method over a benchmark split with the benchmark's protocol, print a table and "
                    "optionally write JSON. --method sgbm needs no weights (OpenCV StereoSGBM).")
    p.add_argument("--dataset", required=True, choices=sorted(BENCHMARKS) + sorted(MVS_BENCHMARKS), help="benchmark")
    p.add_argument("--root", required=True, metavar="DIR", help="dataset root in its original layout")
    p.add_argument("--weights", metavar="W", help="checkpoint (for --method model)")
    p.add_argument("--method", default="model", help="model (default), sgbm (stereo), planesweep (ddad, "
                                                       "kitti_eigen), or package.module:callable")
    p.add_argument("--split", help="sceneflow: TEST|raft400; kitti: training|testing; middlebury: "
                                   "trainingF|trainingH|trainingQ|testF|testH|testQ; eth3d: training|test; "
                                   "ddad: val|train; kitti_eigen: test (kitti_eigen_<split>.txt)")
    p.add_argument("--protocol", default="official", choices=("official", "monster"),
                   help="official devkit rules (default) or the MonSter++ repo validators")
    p.add_argument("--iters", type=int, metavar="N", help="refinement iterations (model default if omitted)")
    p.add_argument("--max-disp", type=int, metavar="D", help="model max disparity / SGBM search range")
    p.add_argument("--max-samples", type=int, metavar="K", help="only the first K pairs")
    p.add_argument("--out", metavar="JSON", help="write results here (atomically)")
    p.add_argument("--submission", metavar="DIR", help="also write benchmark submission files here")
    p.add_argument("--device", default="cpu", help="cpu (default), cuda, cuda:N")
    p.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    add_mvs_arguments(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Execute ``evaluate``; returns the exit status."""
    from monsterpp.eval.evaluate import evaluate, format_table, load_method, write_json

    if args.iters is not None and args.iters < 1:
        raise ValueError(f"--iters must be at least 1, got {args.iters}")
    if args.max_samples is not None and args.max_samples < 1:
        raise ValueError(f"--max-samples must be at least 1, got {args.max_samples}")
    from monsterpp.eval.mvs_evaluate import MVS_BENCHMARKS, run_mvs

    if args.dataset in MVS_BENCHMARKS:
        return run_mvs(args)
    predictor = load_method(args.method, {"weights": args.weights, "device": args.device,
                                          "iters": args.iters, "max_disp": args.max_disp})
    result = evaluate(predictor, args.dataset, args.root, split=args.split, protocol=args.protocol,
                      max_samples=args.max_samples, progress=not args.no_progress,
                      submission_dir=args.submission)
    result["method"] = args.method
    print(format_table(result))
    if args.out:
        write_json(args.out, result)
        print(f"monsterpp: wrote {args.out}", file=sys.stderr)
    return 0
