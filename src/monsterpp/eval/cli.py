"""``monsterpp evaluate``: score a method on a benchmark split (registered by ``monsterpp.cli``)."""

from __future__ import annotations

import argparse
import os
import sys
from typing import Any

__all__ = ["add_parser", "run"]


def _benchmark(name: str) -> str:
    from monsterpp.eval.evaluate import resolve_benchmark
    from monsterpp.eval.mvs_evaluate import MVS_BENCHMARKS

    if name.lower() in MVS_BENCHMARKS:
        return name.lower()
    try:
        return resolve_benchmark(name)
    except ValueError as e:
        raise argparse.ArgumentTypeError(f"{e}; multi-view depth: {', '.join(sorted(MVS_BENCHMARKS))}") from None


def add_parser(subparsers: Any) -> None:
    """Register the ``evaluate`` subcommand (``func=run``) on an argparse subparsers object."""
    from monsterpp.eval.evaluate import BENCHMARKS
    from monsterpp.eval.mvs_evaluate import MVS_BENCHMARKS, add_mvs_arguments

    p = subparsers.add_parser(
        "evaluate", help="score a model (or SGBM) on a benchmark split",
        description="Run a method over a benchmark split with the benchmark's protocol, print a table and "
                    "optionally write JSON. --method sgbm needs no weights (OpenCV StereoSGBM).")
    p.add_argument("--dataset", type=_benchmark, metavar="NAME",
                   help=f"benchmark (or use --suite): {', '.join(sorted(BENCHMARKS) + sorted(MVS_BENCHMARKS))}; "
                        "short names such as kitti15, kitti12, mb (MiddEval3), mb2014, eth3d, sf work too")
    p.add_argument("--root", metavar="DIR", help="dataset root in its original layout")
    p.add_argument("--suite", choices=("zero-shot", "drivingstereo"),
                   help="a paper table instead of one benchmark: zero-shot (KITTI 2012/2015, ETH3D, Middlebury) "
                        "or drivingstereo (four weathers); needs --roots")
    p.add_argument("--roots", metavar="FILE", help="YAML or JSON mapping benchmark names (kitti2012, kitti2015, eth3d, "
                                                  "middlebury, drivingstereo) to their folders, for --suite")
    p.add_argument("--regions", metavar="KINDS", help="also score regions: comma-separated edges, occlusion, distance")
    p.add_argument("--distance-split", type=float, default=20.0, metavar="PX",
                   help="GT disparity separating far from near for --regions distance (default 20)")
    p.add_argument("--weights", metavar="W", help="checkpoint file or registered name, e.g. default or "
                                                   "Mix_all_large (for --method model)")
    p.add_argument("--method", default="model", help="model (default), sgbm (stereo), planesweep (ddad, "
                                                       "kitti_eigen), or package.module:callable")
    p.add_argument("--split", help="sceneflow: TEST|raft400; kitti: training|testing; middlebury: "
                                   "trainingF|trainingH|trainingQ|testF|testH|testQ; eth3d: training|test; "
                                   "drivingstereo: train|test|sunny|cloudy|foggy|rainy; ddad: val|train; "
                                   "kitti_eigen: test (kitti_eigen_<split>.txt)")
    p.add_argument("--protocol", default="official", choices=("official", "monster"),
                   help="official devkit rules (default) or the MonSter++ repo validators")
    p.add_argument("--iters", type=int, metavar="N", help="refinement iterations (model default if omitted)")
    p.add_argument("--max-disp", type=int, metavar="D",
                   help="model max disparity / SGBM search range (SGBM default: the calibration ndisp, else 192)")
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
        if args.suite or args.regions:
            raise ValueError("--suite and --regions are for the stereo benchmarks, not " + args.dataset)
        if not args.root:
            raise ValueError(f"--dataset {args.dataset} needs --root DIR")
        return run_mvs(args)
    from monsterpp.eval.regions import parse_regions

    regions = parse_regions(args.regions)
    if args.suite:
        if not args.roots:
            raise ValueError("--suite needs --roots FILE (YAML or JSON: benchmark name -> folder)")
        if args.dataset or args.root or args.submission or args.split or regions:
            raise ValueError("--suite runs its own benchmarks: drop --dataset/--root/--split/--submission/--regions")
    elif not (args.dataset and args.root):
        raise ValueError("give --dataset and --root (one benchmark) or --suite and --roots (a paper table)")
    predictor = load_method(args.method, {"weights": args.weights, "device": args.device,
                                          "iters": args.iters, "max_disp": args.max_disp})
    if args.suite:
        from monsterpp.eval.suite import format_suite, read_roots, run_suite

        result = run_suite(predictor, args.suite, read_roots(args.roots), max_samples=args.max_samples,
                           progress=not args.no_progress)
        result["method"] = args.method
        print(format_suite(result, method=args.method if args.method != "model" else os.path.basename(args.weights)))
        if args.out:
            write_json(args.out, result)
            print(f"monsterpp: wrote {args.out}", file=sys.stderr)
        return 0
    result = evaluate(predictor, args.dataset, args.root, split=args.split, protocol=args.protocol,
                      max_samples=args.max_samples, progress=not args.no_progress,
                      submission_dir=args.submission, regions=regions, distance_split=args.distance_split)
    result["method"] = args.method
    print(format_table(result))
    if args.out:
        write_json(args.out, result)
        print(f"monsterpp: wrote {args.out}", file=sys.stderr)
    return 0
