"""The demo: a model on the shipped sample pair (or another pair), and what it shows.

:func:`run_demo` writes into an output folder ``disparity.pfm`` (float32), ``disparity.png`` (16-bit,
KITTI convention), ``disparity_color.png``, ``side_by_side.png`` (left image, prediction, ground truth
and error, labelled) and, with a ground truth, ``metrics.json`` (EPE and bad-1/2/3). ``monsterpp demo``
(:mod:`monsterpp.cli.demo`) runs it with the embedded default model on ``assets/sample/``.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Dict, List, Optional, Tuple

import numpy as np

from monsterpp.core.errors import InputError
from monsterpp.core.types import PathLike

__all__ = ["sample_dir", "disparity_metrics", "demo_inputs", "load_demo_pair", "run_demo", "DemoResult"]

ERROR_RANGE_PX = 4.0  # the error panel's colour scale: 0 px blue to 4 px and more red


def sample_dir() -> Path:
    """``assets/sample`` of the source tree this package runs from (a wheel does not carry it)."""
    return Path(__file__).resolve().parents[3] / "assets" / "sample"


def disparity_metrics(pred: np.ndarray, gt: np.ndarray) -> Dict[str, float]:
    """EPE (px) and bad-1/2/3 (% of pixels off by more than 1/2/3 px) over pixels with a finite positive GT."""
    from monsterpp.eval.metrics import bad_pixel_rate, end_point_error

    valid = np.isfinite(gt) & (gt > 0) & np.isfinite(pred)
    out = {"epe": end_point_error(pred, gt, valid)}
    for t in (1, 2, 3):
        out[f"bad{t}"] = bad_pixel_rate(pred, gt, valid, float(t))
    out["valid_fraction"] = float(valid.mean())
    return out


def demo_inputs(left: Optional[str] = None, right: Optional[str] = None, gt: Optional[str] = None
                ) -> Dict[str, Optional[str]]:
    """The files of the demo: ``left``/``right`` (and optionally ``gt``) when given, else the sample pair."""
    if (left or right) and not (left and right):
        raise InputError("`left` and `right` go together (with `gt` optionally)")
    if left:
        return {"left": left, "right": right, "gt": gt}
    if gt:
        raise InputError("`gt` needs `left` and `right` as well")
    root = sample_dir()
    files = {k: str(root / f) for k, f in (("left", "left.png"), ("right", "right.png"), ("gt", "disp_gt.pfm"))}
    missing = [f for f in files.values() if not os.path.isfile(f)]
    if missing:
        raise FileNotFoundError(f"the sample pair is not here ({missing[0]} is missing; it ships with the source "
                                "repository, assets/sample/); pass `left` L `right` R [`gt` GT.pfm] instead")
    return files


@dataclass
class DemoResult:
    """What :func:`run_demo` did: the ``disparity`` ``(H, W)``, its ``metrics`` against the ground truth
    (``None`` without one), the image size ``(H, W)``, the files ``written`` (names inside ``out``)."""

    disparity: np.ndarray
    metrics: Optional[Dict[str, float]]
    size: Any
    out: Path
    written: List[str] = field(default_factory=list)


def _panels(left: np.ndarray, disp: np.ndarray, gt: Optional[np.ndarray], label: str):
    """The side-by-side picture's panels, the colour disparity and the metrics (``None`` without GT)."""
    from monsterpp.io.viz import colorize_disparity, turbo

    panels = [("left image", left)]
    if gt is None:
        color = colorize_disparity(disp)
        return panels + [(f"prediction ({label})", color)], color, None
    valid = np.isfinite(gt) & (gt > 0)
    # Prediction and ground truth share one colour scale (the GT's range) so that colours compare.
    lo, hi = float(gt[valid].min()), float(gt[valid].max())
    color = colorize_disparity(disp, min_disp=lo, max_disp=hi)
    metrics = disparity_metrics(disp, gt)
    err = np.where(valid, np.abs(disp - gt) / ERROR_RANGE_PX, np.nan)
    err_rgb = turbo(np.nan_to_num(err))
    err_rgb[~valid] = 0
    panels += [(f"prediction ({label}): EPE {metrics['epe']:.2f} px", color),
               (f"ground truth ({lo:.0f} to {hi:.0f} px)", colorize_disparity(gt, valid=valid, min_disp=lo, max_disp=hi)),
               (f"|error|: bad-3 {metrics['bad3']:.1f}%, blue 0 to red {ERROR_RANGE_PX:.0f}+ px", err_rgb)]
    return panels, color, metrics


def load_demo_pair(files: Dict[str, Optional[str]]) -> Tuple[np.ndarray, np.ndarray, Optional[np.ndarray]]:
    """``(left, right, gt or None)`` of :func:`demo_inputs`' files, read and checked."""
    from monsterpp.io.formats import read_image, read_pfm

    left, right = read_image(files["left"]), read_image(files["right"])
    gt = read_pfm(files["gt"]) if files["gt"] else None
    if gt is not None and gt.shape != left.shape[:2]:
        raise InputError(f"`gt` {files['gt']} is {gt.shape[1]}x{gt.shape[0]} but the left image is "
                         f"{left.shape[1]}x{left.shape[0]}")
    return left, right, gt


def run_demo(model: Any, files: Dict[str, Optional[str]], out: PathLike, *, weights: str = "default",
             iters: Optional[int] = None, max_disp: Optional[int] = None, device: Any = None,
             precision: str = "fp32", pair: Optional[Tuple[np.ndarray, np.ndarray, Optional[np.ndarray]]] = None,
             runtime: Any = "torch") -> DemoResult:
    """Run ``model`` (a model, or a bound :class:`monsterpp.Predictor`) on ``files`` (:func:`demo_inputs`;
    ``pair``: their images if already read with :func:`load_demo_pair`) and write the demo's files into ``out``.

    ``weights`` labels the prediction (its file name) and is recorded in ``metrics.json``; ``iters``,
    ``max_disp``, ``device``, ``precision``, ``runtime``: what binds a model
    (:func:`monsterpp.stream.process.process_pair`)."""
    from monsterpp.io.formats import atomic_write, write_image
    from monsterpp.io.viz import labelled_grid
    from monsterpp.stream.process import process_pair
    from monsterpp.stream.writers import write_disparity

    left, right, gt = pair if pair is not None else load_demo_pair(files)
    result = process_pair(model, left, right, iters=iters, max_disp=max_disp, device=device, precision=precision,
                          runtime=runtime)
    disp = result.disparity
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    write_disparity(str(out / "disparity"), disp, color=False)  # disparity.pfm and .png; the colours follow
    short = os.path.basename(weights) or weights  # labels have room for a file name, not a path
    panels, color, metrics = _panels(left, disp, gt, short)
    write_image(out / "disparity_color.png", color)
    write_image(out / "side_by_side.png", labelled_grid(panels, columns=2))
    written = ["disparity.pfm", "disparity.png", "disparity_color.png", "side_by_side.png"]
    if metrics is not None:
        from monsterpp.inference.predictor import Predictor

        if isinstance(model, Predictor):
            iters, model = iters or model.iters, model.model
        cfg = getattr(model, "config", None)
        record: Dict[str, Any] = {"weights": weights, "left": files["left"], "right": files["right"], "gt": files["gt"],
                                  "iters": iters or (cfg.iters if cfg is not None else None),
                                  "model": cfg.to_dict() if hasattr(cfg, "to_dict") else None, **metrics}
        with atomic_write(out / "metrics.json") as f:
            f.write((json.dumps(record, indent=1) + "\n").encode())
        written.append("metrics.json")
    return DemoResult(disp, metrics, left.shape[:2], out, written)
