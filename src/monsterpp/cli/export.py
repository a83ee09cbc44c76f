"""``monsterpp export``: write a deployable ONNX graph of a checkpoint (:mod:`monsterpp.export.onnx`)."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from .common import Context

__all__ = ["add_parser", "run"]


def run(args: argparse.Namespace, ctx: Context) -> int:
    """Execute ``export``; returns the exit status."""
    from monsterpp.export.onnx import export_onnx, verify_onnx
    from monsterpp.weights import resolve_weights

    weights = resolve_weights(args.weights, kind="stereo")
    model = ctx.load_model(str(weights), device="cpu", max_disp=args.max_disp, iters=args.iters)
    suffix = f".{args.height}x{args.width}{'.dyn' if args.dynamic_shape else ''}.onnx"
    # Next to a file the user named; in the working folder for a registered name (not inside the HF cache).
    given = Path(args.weights)
    out = Path(args.out) if args.out else (given.with_suffix(suffix) if given.is_file() else Path(weights.stem + suffix))
    name = "RT-MonSter++" if model.config.variant == "rt" else "MonSter++"
    print(f"exporting {name} ({model.config.encoder}, iters={model.config.iters}, max_disp={model.config.max_disp}) "
          f"at {args.height}x{args.width}{' with dynamic shape' if args.dynamic_shape else ''} -> {out}")
    export_onnx(model, out, args.height, args.width, dynamic_shape=args.dynamic_shape, opset=args.opset)
    if args.verify:
        r = verify_onnx(out, model, args.height, args.width)
        print(f"onnxruntime vs PyTorch on a fresh input: mean |diff| {r['mean_abs_diff']:.2e} px, "
              f"max {r['max_abs_diff']:.2e} px")
    print(f"wrote {out}")
    return 0


def add_parser(subparsers: Any) -> None:
    """Register ``export`` (``func=run``)."""
    p = subparsers.add_parser(
        "export", help="export a checkpoint for deployment (ONNX)",
        description="Export MonSter++ / RT-MonSter++ to ONNX. Inputs of the graph: left, right float32 "
                    "(B, 3, H, W) RGB in [0, 255], H and W multiples of 32; output: disparity (B, 1, H, W).")
    p.add_argument("--weights", required=True, help="official .pth or monsterpp .safetensors checkpoint, or a "
                                                     "registered name (default, Zero_shot, ...; monsterpp weights list)")
    p.add_argument("--format", choices=["onnx"], default="onnx")
    p.add_argument("--height", type=int, required=True, help="example/fixed input height (multiple of 32)")
    p.add_argument("--width", type=int, required=True, help="example/fixed input width (multiple of 32)")
    p.add_argument("--dynamic-shape", action="store_true", help="symbolic batch-free H and W (multiples of 32)")
    p.add_argument("--iters", type=int, default=None, help="GRU iterations baked into the graph")
    p.add_argument("--max-disp", type=int, default=None, help="disparity range baked into the graph")
    p.add_argument("--opset", type=int, default=18)
    p.add_argument("--out", default=None, help="output .onnx path (default: next to the weights)")
    p.add_argument("--no-verify", dest="verify", action="store_false",
                   help="skip the onnxruntime-vs-PyTorch check on a fresh input")
    p.set_defaults(func=run)
