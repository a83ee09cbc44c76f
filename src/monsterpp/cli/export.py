"""``monsterpp export``: write a deployable ONNX graph of a checkpoint (:mod:`monsterpp.export.onnx`), or its
stage graphs (``--staged DIR``: :mod:`monsterpp.export.staged`)."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any, Dict, Optional

from .common import Context

__all__ = ["add_parser", "run"]


def run(args: argparse.Namespace, ctx: Context) -> int:
    """Execute ``export``; returns the exit status."""
    from monsterpp.export.onnx import export_onnx, verify_onnx
    from monsterpp.weights import resolve_weights

    if args.staged is not None:
        _check_staged(args)  # said before any weights are loaded
    weights = resolve_weights(args.weights, kind="stereo")
    model = ctx.load_model(str(weights), device="cpu", max_disp=args.max_disp, iters=args.iters)
    if args.staged is not None:
        return _run_staged(args, model)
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


def _check_staged(args: argparse.Namespace) -> None:
    from monsterpp.core.errors import InputError
    from monsterpp.export.staged import STAGES_MANIFEST

    if args.dynamic_shape or args.out:
        raise InputError("--staged DIR writes stage graphs of one fixed size into DIR; --dynamic-shape and --out "
                         "apply to the single graph")
    folder = Path(args.staged)
    if folder.exists() and any(folder.iterdir()) and not (folder / STAGES_MANIFEST).is_file():
        raise InputError(f"{folder} already holds files that are not a staged export; choose an empty or new folder")


def _run_staged(args: argparse.Namespace, model: Any) -> int:
    from monsterpp.export.staged import export_stages

    folder = Path(args.staged)
    name = "RT-MonSter++" if model.config.variant == "rt" else "MonSter++"
    print(f"exporting the stages of {name} ({model.config.encoder}, max_disp={model.config.max_disp}) at "
          f"{args.height}x{args.width} -> {args.staged}")
    from monsterpp.runtimes.build import quiet_exporter

    with quiet_exporter():
        manifest = _export_into(folder, lambda tmp: export_stages(model, tmp, args.height, args.width,
                                                                  opset=args.opset))
    print(f"graphs: {', '.join(g['file'] for g in manifest['graphs'].values())}")
    if args.verify:
        r = _verify_stages(folder, model, args.height, args.width)
        print(f"onnxruntime vs PyTorch on a fresh input ({r['iters']} iterations): mean |diff| "
              f"{r['mean_abs_diff']:.2e} px, max {r['max_abs_diff']:.2e} px")
    print(f"wrote {args.staged}")
    return 0


def _export_into(folder: Path, write: Any) -> Any:
    """``write(tmp)`` into a new folder beside ``folder``, renamed into place once complete (an earlier staged
    export there is replaced only then)."""
    import shutil
    import tempfile

    folder.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=folder.parent, prefix=f".{folder.name}.", suffix=".tmp"))
    try:
        result = write(tmp)
        if folder.exists():
            old = Path(tempfile.mkdtemp(dir=folder.parent, prefix=f".{folder.name}.", suffix=".old"))
            folder.rename(old / "previous")
            tmp.rename(folder)
            shutil.rmtree(old, ignore_errors=True)
        else:
            tmp.rename(folder)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return result


def _verify_stages(folder: Path, model: Any, height: int, width: int, *, iters: Optional[int] = None,
                    seed: int = 123) -> Dict[str, float]:
    """Run the stage graphs in ``folder`` with onnxruntime (:class:`monsterpp.runtimes.deployed.DeployedModel`)
    and the PyTorch model on a fresh random pair: ``{"mean_abs_diff", "max_abs_diff", "iters"}`` (pixels)."""
    import numpy as np
    import torch

    from monsterpp.runtimes.deployed import DeployedModel

    rng = np.random.default_rng(seed)
    left = rng.integers(0, 256, (height, width, 3), dtype=np.uint8)
    right = np.roll(left, -6, axis=1)
    deployed = DeployedModel(folder, runtime="onnxruntime")
    steps = None if not getattr(model, "iterations_at_run_time", False) else iters
    out = deployed.predict(left, right, iters=steps)
    to = lambda a: torch.from_numpy(a).permute(2, 0, 1)[None].float()
    with torch.inference_mode():
        ref = model(to(left), to(right), iters=steps, test_mode=True)[0, 0].numpy()
    diff = np.abs(out - ref)
    n = len(deployed.stages.kinds(steps))
    return {"mean_abs_diff": float(diff.mean()), "max_abs_diff": float(diff.max()), "iters": n}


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
    p.add_argument("--staged", metavar="DIR", default=None,
                   help="write the model's stages instead (begin, one graph per step kind, finish, and "
                        "stages.json) into DIR: the iteration count is then chosen at run time "
                        "(monsterpp.runtimes.deployed.DeployedModel; docs: deployment)")
    p.add_argument("--no-verify", dest="verify", action="store_false",
                   help="skip the onnxruntime-vs-PyTorch check on a fresh input")
    p.set_defaults(func=run)
