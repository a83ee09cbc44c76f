"""``monsterpp demo``: run a model on the shipped sample pair and show what it does.

With no arguments it runs the embedded default model (no network) on ``assets/sample/`` and writes into
``out/demo/``: ``disparity.pfm`` (float32), ``disparity.png`` (16-bit, KITTI convention),
``disparity_color.png``, ``side_by_side.png`` (left image, prediction, ground truth and error, labelled) and
``metrics.json``, and prints EPE and bad-1/2/3 against the sample's ground truth. ``--weights`` takes any
file or registered name; ``--left/--right/--gt`` run it on another pair.
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
from typing import Any, Dict, Optional

import numpy as np

__all__ = ["add_parser", "run", "sample_dir", "disparity_metrics"]

ERROR_RANGE_PX = 4.0  # the error panel's colour scale: 0 px blue to 4 px and more red


def sample_dir() -> Path:
    """``assets/sample`` of the source tree this package runs from (a wheel does not carry it)."""
    return Path(__file__).resolve().parents[2] / "assets" / "sample"


def disparity_metrics(pred: np.ndarray, gt: np.ndarray) -> Dict[str, float]:
    """EPE (px) and bad-1/2/3 (% of pixels off by more than 1/2/3 px) over pixels with a finite positive GT."""
    from monsterpp.eval.metrics import bad_pixel_rate, end_point_error

    valid = np.isfinite(gt) & (gt > 0) & np.isfinite(pred)
    out = {"epe": end_point_error(pred, gt, valid)}
    for t in (1, 2, 3):
        out[f"bad{t}"] = bad_pixel_rate(pred, gt, valid, float(t))
    out["valid_fraction"] = float(valid.mean())
    return out


def _inputs(args: argparse.Namespace) -> Dict[str, Optional[str]]:
    given = [args.left, args.right]
    if any(given) and not all(given):
        raise ValueError("--left and --right go together (with --gt optionally)")
    if args.left:
        return {"left": args.left, "right": args.right, "gt": args.gt}
    if args.gt:
        raise ValueError("--gt needs --left and --right as well")
    root = sample_dir()
    files = {k: str(root / f) for k, f in (("left", "left.png"), ("right", "right.png"), ("gt", "disp_gt.pfm"))}
    missing = [f for f in files.values() if not os.path.isfile(f)]
    if missing:
        raise FileNotFoundError(f"the sample pair is not here ({missing[0]} is missing; it ships with the source "
                                "repository, assets/sample/); pass --left L --right R [--gt GT.pfm] instead")
    return files


def run(args: argparse.Namespace) -> int:
    from monsterpp.cli import _resolve_device, load_cli_model
    from monsterpp.data.formats import atomic_write, read_image, read_pfm, write_image, write_kitti_disparity, write_pfm
    from monsterpp.errors import InputError
    from monsterpp.inference import predict
    from monsterpp.viz import colorize_disparity, labelled_grid, turbo

    files = _inputs(args)
    device = _resolve_device(args.device)
    left, right = read_image(files["left"]), read_image(files["right"])
    gt = read_pfm(files["gt"]) if files["gt"] else None
    if gt is not None and gt.shape != left.shape[:2]:
        raise InputError(f"--gt {files['gt']} is {gt.shape[1]}x{gt.shape[0]} but the left image is "
                         f"{left.shape[1]}x{left.shape[0]}")
    model = load_cli_model(args.weights, device=device, max_disp=args.max_disp)
    disp = predict(model, left, right, iters=args.iters, max_disp=args.max_disp, device=device,
                   precision=args.precision)

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    write_pfm(out / "disparity.pfm", disp)
    write_kitti_disparity(out / "disparity.png", disp)
    cfg = getattr(model, "config", None)
    what = args.weights or os.environ.get("MONSTERPP_WEIGHTS") or "default"
    short = os.path.basename(what) or what  # labels have room for a file name, not a path
    panels = [("left image", left)]
    if gt is not None:
        valid = np.isfinite(gt) & (gt > 0)
        # Prediction and ground truth share one colour scale (the GT's range) so that colours compare.
        lo, hi = float(gt[valid].min()), float(gt[valid].max())
        color = colorize_disparity(disp, min_disp=lo, max_disp=hi)
        metrics = disparity_metrics(disp, gt)
        err = np.where(valid, np.abs(disp - gt) / ERROR_RANGE_PX, np.nan)
        err_rgb = turbo(np.nan_to_num(err))
        err_rgb[~valid] = 0
        panels += [(f"prediction ({short}): EPE {metrics['epe']:.2f} px", color),
                   (f"ground truth ({lo:.0f} to {hi:.0f} px)", colorize_disparity(gt, valid=valid, min_disp=lo, max_disp=hi)),
                   (f"|error|: bad-3 {metrics['bad3']:.1f}%, blue 0 to red {ERROR_RANGE_PX:.0f}+ px", err_rgb)]
    else:
        color = colorize_disparity(disp)
        metrics = None
        panels.append((f"prediction ({short})", color))
    write_image(out / "disparity_color.png", color)
    write_image(out / "side_by_side.png", labelled_grid(panels, columns=2))
    written = ["disparity.pfm", "disparity.png", "disparity_color.png", "side_by_side.png"]
    if metrics is not None:
        record: Dict[str, Any] = {"weights": what, "left": files["left"], "right": files["right"], "gt": files["gt"],
                                  "iters": args.iters or (cfg.iters if cfg is not None else None),
                                  "model": cfg.to_dict() if hasattr(cfg, "to_dict") else None, **metrics}
        with atomic_write(out / "metrics.json") as f:
            f.write((json.dumps(record, indent=1) + "\n").encode())
        written.append("metrics.json")
        print(f"monsterpp demo: {what} on {files['left']} ({left.shape[1]}x{left.shape[0]}): "
              f"EPE {metrics['epe']:.2f} px, bad-1 {metrics['bad1']:.1f}%, bad-2 {metrics['bad2']:.1f}%, "
              f"bad-3 {metrics['bad3']:.1f}%")
    print(f"monsterpp demo: wrote {', '.join(written)} to {out}")
    return 0


def add_parser(subparsers: Any) -> None:
    from monsterpp.cli import WEIGHTS_ENV, WEIGHTS_HELP, _positive_int, add_precision_argument

    p = subparsers.add_parser(
        "demo", help="run the default model (or --weights) on the shipped sample pair",
        description="Estimate disparity for the sample pair in assets/sample/ (or --left/--right), write the "
                    "disparity (PFM, 16-bit PNG), its colour image and a labelled side-by-side picture into --out, "
                    "and print EPE and bad-1/2/3 against the ground truth. Needs no network with the default model.")
    p.add_argument("--weights", metavar="W",
                   help=f"{WEIGHTS_HELP}; default: ${WEIGHTS_ENV}, else the embedded default model")
    p.add_argument("--out", default=os.path.join("out", "demo"), metavar="DIR", help="output folder (default: out/demo)")
    p.add_argument("--left", metavar="L", help="left image (default: the sample's)")
    p.add_argument("--right", metavar="R", help="right image (default: the sample's)")
    p.add_argument("--gt", metavar="GT", help="ground-truth disparity PFM for --left (default: the sample's)")
    p.add_argument("--iters", type=_positive_int, metavar="N", help="refinement iterations (default: the model's)")
    p.add_argument("--max-disp", type=_positive_int, metavar="D", help="maximum disparity (default: the model's)")
    p.add_argument("--device", default="auto", help="auto (default: cuda if available), cpu, cuda, cuda:N")
    add_precision_argument(p)
    p.set_defaults(func=run)
