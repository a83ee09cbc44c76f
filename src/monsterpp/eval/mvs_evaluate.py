"""``monsterpp evaluate --dataset ddad|kitti_eigen``: multi-view depth with AFNet's protocol.

Protocol (``../shared/reference/mvs.md`` 4; AFNet ``hybrid_evaluate_depth.py``, ``eval_ddad.py``,
``eval_kitti.py``): metric depth from the reference and its two sources with ground-truth poses, no
median scaling, no clamping of predictions; GT pixels with ``min < gt < max`` count (DDAD 1-80,
KITTI 1-60); per image AbsRel, SqRel, RMSE, RMSElog (natural log) and delta < 1.25^k, then the
arithmetic mean over images (not pooled over pixels) - :class:`monsterpp.eval.metrics.DepthAccumulator`.
KITTI skips images with 5 or fewer valid GT pixels (``eval_kitti.py``); DDAD only empty ones.

Methods come from :mod:`monsterpp.mvs.predictors` (the MVS model through its forward contract,
``planesweep``, or ``package.module:callable``). The predictor sees the sample's views with the
world re-centred on the reference camera (relative poses unchanged, as in ``monsterpp mvs``).
Pixels where a prediction is not a positive finite number are excluded by the metrics; how many
GT pixels that affected is reported (``n_invalid_pred``) so a method with holes is not flattered
silently.
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import dataclass
from typing import Any, Callable, Dict, List, Optional

import numpy as np

from monsterpp.eval.metrics import DepthAccumulator

__all__ = ["MVS_BENCHMARKS", "MVSBenchmark", "evaluate_mvs", "add_mvs_arguments", "run_mvs", "TABLE"]

TABLE = ["abs_rel", "sq_rel", "rmse", "rmse_log", "a1", "a2", "a3", "n_images", "n_skipped", "n_invalid_pred"]


@dataclass
class MVSBenchmark:
    dataset: Callable[[str, argparse.Namespace], Any]
    min_depth: float
    max_depth: float
    min_valid: int
    default_split: str


def _ddad(root: str, a: argparse.Namespace) -> Any:
    from monsterpp.data.datasets.ddad import DDAD

    return DDAD(root, split=a.split or "val", split_file=a.split_file, cameras=a.cameras,
                crop=a.crop or "center", focal_norm=a.focal_norm)


def _kitti(root: str, a: argparse.Namespace) -> Any:
    from monsterpp.data.datasets.kitti_eigen import KITTIEigen

    if a.crop not in (None, "kb"):
        raise ValueError(f"kitti_eigen is evaluated on the KITTI-benchmark crop; --crop {a.crop} does not apply")
    if a.focal_norm is not None or a.cameras:
        raise ValueError("--focal-norm and --cameras are DDAD options")
    return KITTIEigen(root, split=a.split or "test", split_file=a.split_file)


MVS_BENCHMARKS: Dict[str, MVSBenchmark] = {
    "ddad": MVSBenchmark(_ddad, 1.0, 80.0, 0, "val"),
    "kitti_eigen": MVSBenchmark(_kitti, 1.0, 60.0, 5, "test"),
}


def evaluate_mvs(predictor: Callable[..., Any], dataset: Any, bench: MVSBenchmark, *, name: str = "",
                 max_samples: Optional[int] = None, progress: bool = False) -> Dict[str, Any]:
    """Run ``predictor`` over ``dataset`` and score it; returns the result dict ``format_table`` prints."""
    from tqdm import tqdm

    from monsterpp.mvs.pipeline import MVSInput, predict_depth

    acc = DepthAccumulator(bench.min_depth, bench.max_depth, clamp=False, min_valid=bench.min_valid)
    n = len(dataset) if max_samples is None else min(len(dataset), max_samples)
    multiple = int(getattr(predictor, "multiple", 1))
    per_image: List[Dict[str, Any]] = []
    invalid = 0
    for i in tqdm(range(n), desc=name, unit="view", disable=not progress, file=sys.stderr):
        s = dataset[i]
        h, w = s["depth"].shape
        if h % multiple or w % multiple:
            raise ValueError(f"{s['meta']['name']}: {w}x{h} views are not multiples of {multiple}, which this method "
                             "needs (for DDAD use --crop center or full)")
        inp = MVSInput(s["images"], s["intrinsics"].astype(np.float64), s["poses"].astype(np.float64),
                       tuple(float(x) for x in s["depth_range"]), [], [], [])
        t0 = time.perf_counter()
        pred, _ = predict_depth(predictor, inp)
        dt = time.perf_counter() - t0
        gt = s["depth"]
        m = s["valid"] & (gt > bench.min_depth) & (gt < bench.max_depth)
        bad = m & ~(np.isfinite(pred) & (pred > 0))
        if m.sum() > bench.min_valid and bad.sum() == m.sum():
            raise ValueError(f"{s['meta']['name']}: the method gave no positive finite depth on any of its "
                             f"{int(m.sum())} ground-truth pixels; a depth method must estimate them")
        invalid += int(bad.sum())
        before = len(acc.images)
        acc.update(pred, gt, s["valid"])
        entry: Dict[str, Any] = {"name": s["meta"]["name"], "runtime_s": dt}
        if len(acc.images) > before:
            entry.update(acc.images[-1])
        per_image.append(entry)
    metrics: Dict[str, Any] = acc.result()
    metrics["n_invalid_pred"] = invalid
    return {"benchmark": name, "protocol": "afnet", "metrics": metrics, "n_samples": n, "table": TABLE,
            "runtime_s": float(np.mean([p["runtime_s"] for p in per_image])) if per_image else float("nan"),
            "per_image": per_image, "depth_caps": [bench.min_depth, bench.max_depth]}


def add_mvs_arguments(p: argparse.ArgumentParser) -> None:
    """Options of the multi-view benchmarks (on the ``evaluate`` parser)."""
    g = p.add_argument_group("multi-view depth (--dataset ddad | kitti_eigen)")
    g.add_argument("--split-file", metavar="FILE", help="ddad: AFNet's DDAD_video.json (default <root>/DDAD_video.json, "
                   "else neighbours from the files); kitti_eigen: kitti_eigen_test.txt (default <root>/data_split/)")
    g.add_argument("--crop", choices=("center", "full", "kb"), help="ddad: center 448x768 (default, AFNet's "
                   "evaluation) or full 1216x1920; kitti_eigen: kb 352x1216 (the only one)")
    g.add_argument("--focal-norm", type=float, metavar="F", help="ddad: AFNet's focal normalisation to fx = F "
                   "(AFNet: 1060); metrics are then in normalised units, as AFNet's code. Default off: metres")
    g.add_argument("--cameras", nargs="+", metavar="CAM", help="ddad: ring cameras (default all six)")
    g.add_argument("--num-depths", type=int, metavar="D", help="--method planesweep: depth hypotheses")


def run_mvs(args: argparse.Namespace) -> int:
    """``evaluate`` for a multi-view benchmark; returns the exit status."""
    from monsterpp.eval.evaluate import format_table, write_json
    from monsterpp.mvs.predictors import load_method

    bench = MVS_BENCHMARKS[args.dataset]
    if args.submission:
        raise ValueError(f"{args.dataset} has no submission format (--submission is for the stereo benchmarks)")
    if args.protocol != "official":
        raise ValueError(f"{args.dataset} has one protocol (AFNet's); --protocol {args.protocol} does not apply")
    if args.dataset == "ddad" and args.crop == "kb":
        raise ValueError("--crop kb is KITTI's; DDAD takes center or full")
    dataset = bench.dataset(args.root, args)
    predictor = load_method(args.method, {"weights": args.weights, "device": args.device, "iters": args.iters,
                                          "num_depths": args.num_depths})
    result = evaluate_mvs(predictor, dataset, bench, name=args.dataset, max_samples=args.max_samples,
                          progress=not args.no_progress)
    result.update(method=args.method, split=args.split or bench.default_split, root=dataset.root)
    print(format_table(result))
    if result["metrics"].get("n_invalid_pred"):
        print(f"monsterpp: note: {result['metrics']['n_invalid_pred']} ground-truth pixels had no valid prediction "
              "(non-positive or non-finite) and were left out of the metrics", file=sys.stderr)
    if args.out:
        write_json(args.out, result)
        print(f"monsterpp: wrote {args.out}", file=sys.stderr)
    return 0
