"""Multi-view depth benchmarks (``ddad``, ``kitti_eigen``) with AFNet's protocol.

Protocol (``../shared/reference/mvs.md`` 4; AFNet ``hybrid_evaluate_depth.py``, ``eval_ddad.py``,
``eval_kitti.py``): metric depth from the reference and its two sources with ground-truth poses, no
median scaling, no clamping of predictions; GT pixels with ``min < gt < max`` count (DDAD 1-80,
KITTI 1-60); per image AbsRel, SqRel, RMSE, RMSElog (natural log) and delta < 1.25^k, then the
arithmetic mean over images (not pooled over pixels) - :class:`monsterpp.eval.metrics.DepthAccumulator`.
KITTI skips images with 5 or fewer valid GT pixels (``eval_kitti.py``); DDAD only empty ones.

Methods come from :mod:`monsterpp.methods` (the MVS model through its forward contract,
``planesweep``, or ``package.module:callable``). The predictor sees the sample's views with the
world re-centred on the reference camera (relative poses unchanged, as in ``monsterpp mvs``).
Pixels where a prediction is not a positive finite number are excluded by the metrics; how many
GT pixels that affected is reported (``n_invalid_pred``) so a method with holes is not flattered
silently.
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass
from typing import Any, Callable, Dict, List, Optional, Sequence, Tuple

import numpy as np

from monsterpp.core.registry import Registry
from monsterpp.eval.metrics import DepthAccumulator

__all__ = ["MVS_BENCHMARKS", "MVSBenchmark", "MVSDatasetOptions", "open_mvs_benchmark", "evaluate_mvs", "TABLE"]

TABLE = ["abs_rel", "sq_rel", "rmse", "rmse_log", "a1", "a2", "a3", "n_images", "n_skipped", "n_invalid_pred"]


@dataclass(frozen=True)
class MVSDatasetOptions:
    """How to open a multi-view benchmark: ``split`` (default the benchmark's), ``split_file`` (ddad:
    AFNet's ``DDAD_video.json``; kitti_eigen: ``kitti_eigen_test.txt``), ``crop`` (ddad: ``center`` or
    ``full``; kitti_eigen: ``kb``), ``focal_norm`` and ``cameras`` (ddad only)."""

    split: Optional[str] = None
    split_file: Optional[str] = None
    crop: Optional[str] = None
    focal_norm: Optional[float] = None
    cameras: Optional[Sequence[str]] = None


@dataclass
class MVSBenchmark:
    dataset: Callable[[str, MVSDatasetOptions], Any]
    min_depth: float
    max_depth: float
    min_valid: int
    default_split: str


def _ddad(root: str, a: MVSDatasetOptions) -> Any:
    from monsterpp.data.datasets.ddad import DDAD

    return DDAD(root, split=a.split or "val", split_file=a.split_file, cameras=a.cameras,
                crop=a.crop or "center", focal_norm=a.focal_norm)


def _kitti(root: str, a: MVSDatasetOptions) -> Any:
    from monsterpp.data.datasets.kitti_eigen import KITTIEigen

    if a.crop not in (None, "kb"):
        raise ValueError(f"kitti_eigen is evaluated on the KITTI-benchmark crop; `crop` {a.crop} does not apply")
    if a.focal_norm is not None or a.cameras:
        raise ValueError("`focal_norm` and `cameras` are DDAD options")
    return KITTIEigen(root, split=a.split or "test", split_file=a.split_file)


#: The multi-view benchmarks by name.
MVS_BENCHMARKS: Registry[MVSBenchmark] = Registry("multi-view benchmark", normalize=str.lower)
MVS_BENCHMARKS.register("ddad", MVSBenchmark(_ddad, 1.0, 80.0, 0, "val"))
MVS_BENCHMARKS.register("kitti_eigen", MVSBenchmark(_kitti, 1.0, 60.0, 5, "test"))


def open_mvs_benchmark(name: str, root: str, options: MVSDatasetOptions = MVSDatasetOptions()
                       ) -> Tuple[MVSBenchmark, Any]:
    """The benchmark ``name`` and its dataset over ``root``; options that do not apply are refused."""
    bench = MVS_BENCHMARKS.get(name)
    if MVS_BENCHMARKS.key(name) == "ddad" and options.crop == "kb":
        raise ValueError("`crop` kb is KITTI's; DDAD takes center or full")
    return bench, bench.dataset(root, options)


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
                             "needs (for DDAD use `crop` center or full)")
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
