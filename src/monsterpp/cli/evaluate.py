"""``monsterpp evaluate``: score a method on a benchmark split (stereo: :mod:`monsterpp.eval.evaluate`;
multi-view depth: :mod:`monsterpp.eval.mvs_evaluate`) or a paper table (:mod:`monsterpp.eval.suite`)."""

from __future__ import annotations

import argparse
import os
import sys
from typing import Any, Dict

from .common import Context, add_precision_argument
from .runtime_options import add_runtime_arguments, runtime_from_args
from .shards import add_evaluate_shard_arguments, check_evaluate_sharding, job_from_args

__all__ = ["add_parser", "run"]


def _benchmark(name: str) -> str:
    from monsterpp.eval.evaluate import resolve_benchmark
    from monsterpp.eval.mvs_evaluate import MVS_BENCHMARKS

    if name in MVS_BENCHMARKS:
        return MVS_BENCHMARKS.key(name)
    try:
        return resolve_benchmark(name)
    except ValueError as e:
        raise argparse.ArgumentTypeError(f"{e}; multi-view depth: {', '.join(MVS_BENCHMARKS.names())}") from None


def _method_options(args: argparse.Namespace, ctx: Context) -> Dict[str, Any]:
    from monsterpp.runtimes import RUNTIMES

    device = RUNTIMES.get(args.runtime).device_for(args.device)  # the CPU for a graph runtime
    options = {"weights": args.weights, "device": device, "iters": args.iters, "max_disp": args.max_disp,
               "num_depths": args.num_depths, "loader": ctx.load_model}
    if args.runtime != "torch" or args.precision != "fp32" or args.threads:  # --method model only
        from monsterpp.eval.mvs_evaluate import MVS_BENCHMARKS

        if args.method != "model" or args.dataset in MVS_BENCHMARKS:
            raise ValueError("--runtime, --threads and --precision apply to --method model on a stereo benchmark")
        options.update(precision=args.precision, runtime=runtime_from_args(args) if args.weights else args.runtime)
    return options


def _add_mvs_arguments(p: argparse.ArgumentParser) -> None:
    """Options of the multi-view benchmarks (the fields of ``MVSDatasetOptions``, and ``--num-depths``)."""
    g = p.add_argument_group("multi-view depth (--dataset ddad | kitti_eigen)")
    g.add_argument("--split-file", metavar="FILE", help="ddad: AFNet's DDAD_video.json (default <root>/DDAD_video.json, "
                   "else neighbours from the files); kitti_eigen: kitti_eigen_test.txt (default <root>/data_split/)")
    g.add_argument("--crop", choices=("center", "full", "kb"), help="ddad: center 448x768 (default, AFNet's "
                   "evaluation) or full 1216x1920; kitti_eigen: kb 352x1216 (the only one)")
    g.add_argument("--focal-norm", type=float, metavar="F", help="ddad: AFNet's focal normalisation to fx = F "
                   "(AFNet: 1060); metrics are then in normalised units, as AFNet's code. Default off: metres")
    g.add_argument("--cameras", nargs="+", metavar="CAM", help="ddad: ring cameras (default all six)")
    g.add_argument("--num-depths", type=int, metavar="D", help="--method planesweep: depth hypotheses")


def add_parser(subparsers: Any) -> None:
    """Register ``evaluate`` (``func=run``)."""
    from monsterpp.eval.evaluate import BENCHMARKS
    from monsterpp.eval.mvs_evaluate import MVS_BENCHMARKS

    p = subparsers.add_parser(
        "evaluate", help="score a model (or SGBM) on a benchmark split",
        description="Run a method over a benchmark split with the benchmark's protocol, print a table and "
                    "optionally write JSON. --method sgbm needs no weights (OpenCV StereoSGBM).")
    p.add_argument("--dataset", type=_benchmark, metavar="NAME",
                   help=f"benchmark (or use --suite): {', '.join(BENCHMARKS.names() + MVS_BENCHMARKS.names())}; "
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
    add_precision_argument(p)
    add_runtime_arguments(p)
    add_evaluate_shard_arguments(p)
    _add_mvs_arguments(p)
    p.set_defaults(func=run)


def _write(args: argparse.Namespace, result: Dict[str, Any]) -> None:
    from monsterpp.eval.evaluate import write_json

    if args.out:
        write_json(args.out, result)
        print(f"monsterpp: wrote {args.out}", file=sys.stderr)


def run(args: argparse.Namespace, ctx: Context) -> int:
    """Execute ``evaluate``; returns the exit status."""
    from monsterpp.eval.mvs_evaluate import MVS_BENCHMARKS

    if args.iters is not None and args.iters < 1:
        raise ValueError(f"--iters must be at least 1, got {args.iters}")
    if args.max_samples is not None and args.max_samples < 1:
        raise ValueError(f"--max-samples must be at least 1, got {args.max_samples}")
    check_evaluate_sharding(args, stereo=not (args.dataset in MVS_BENCHMARKS or args.suite))
    if args.dataset in MVS_BENCHMARKS:
        if args.suite or args.regions:
            raise ValueError("--suite and --regions are for the stereo benchmarks, not " + args.dataset)
        if not args.root:
            raise ValueError(f"--dataset {args.dataset} needs --root DIR")
        return _run_mvs(args, ctx)
    if args.suite:
        return _run_suite(args, ctx)
    return _run_stereo(args, ctx)


def _run_stereo(args: argparse.Namespace, ctx: Context) -> int:
    from monsterpp.eval.evaluate import format_table
    from monsterpp.eval.regions import parse_regions
    from monsterpp.jobs.evaluate import evaluate_job
    from monsterpp.methods import load_method

    regions = parse_regions(args.regions)
    if not (args.dataset and args.root):
        raise ValueError("give --dataset and --root (one benchmark) or --suite and --roots (a paper table)")
    job = job_from_args(args)  # torchrun: this rank's block, scored on rank 0 (monsterpp.jobs.evaluate)
    args.device = job.device_name(args.device)
    predictor = load_method(args.method, _method_options(args, ctx), task="stereo")
    sharded = job.reports or bool(args.work_dir)
    result, total, kept = evaluate_job(
        predictor, args.dataset, args.root, job=job, work_dir=args.work_dir, out=args.out, split=args.split,
        protocol=args.protocol, max_samples=args.max_samples, progress=not args.no_progress,
        submission_dir=args.submission, regions=regions, distance_split=args.distance_split)
    if result is None:
        return 0
    if sharded:
        print(f"monsterpp: {total.line('image')}" + (f" by {job.env.world_size} ranks" if job.env.distributed else "")
              + ("" if kept is None else f"; per-image predictions in {kept}"), file=sys.stderr)
    result["method"] = args.method
    print(format_table(result))
    _write(args, result)
    return 0


def _run_suite(args: argparse.Namespace, ctx: Context) -> int:
    from monsterpp.eval.regions import parse_regions
    from monsterpp.eval.suite import format_suite, read_roots, run_suite
    from monsterpp.methods import load_method

    regions = parse_regions(args.regions)
    if not args.roots:
        raise ValueError("--suite needs --roots FILE (YAML or JSON: benchmark name -> folder)")
    if args.dataset or args.root or args.submission or args.split or regions:
        raise ValueError("--suite runs its own benchmarks: drop --dataset/--root/--split/--submission/--regions")
    predictor = load_method(args.method, _method_options(args, ctx), task="stereo")
    result = run_suite(predictor, args.suite, read_roots(args.roots), max_samples=args.max_samples,
                       progress=not args.no_progress)
    result["method"] = args.method
    print(format_suite(result, method=args.method if args.method != "model" else os.path.basename(args.weights)))
    _write(args, result)
    return 0


def _run_mvs(args: argparse.Namespace, ctx: Context) -> int:
    from monsterpp.eval.evaluate import format_table
    from monsterpp.eval.mvs_evaluate import MVSDatasetOptions, evaluate_mvs, open_mvs_benchmark
    from monsterpp.methods import load_method

    if args.submission:
        raise ValueError(f"{args.dataset} has no submission format (--submission is for the stereo benchmarks)")
    if args.protocol != "official":
        raise ValueError(f"{args.dataset} has one protocol (AFNet's); --protocol {args.protocol} does not apply")
    options = MVSDatasetOptions(split=args.split, split_file=args.split_file, crop=args.crop,
                                focal_norm=args.focal_norm, cameras=args.cameras)
    bench, dataset = open_mvs_benchmark(args.dataset, args.root, options)
    predictor = load_method(args.method, _method_options(args, ctx), task="mvs")
    result = evaluate_mvs(predictor, dataset, bench, name=args.dataset, max_samples=args.max_samples,
                          progress=not args.no_progress)
    result.update(method=args.method, split=args.split or bench.default_split, root=dataset.root)
    print(format_table(result))
    if result["metrics"].get("n_invalid_pred"):
        print(f"monsterpp: note: {result['metrics']['n_invalid_pred']} ground-truth pixels had no valid prediction "
              "(non-positive or non-finite) and were left out of the metrics", file=sys.stderr)
    _write(args, result)
    return 0
