"""``monsterpp mvs``: depth maps (and a fused point cloud) from posed, unrectified images.

Registered by ``monsterpp.cli`` through :data:`monsterpp.cli.SUBCOMMAND_MODULES`.
"""

from __future__ import annotations

import argparse
import os
import sys
from typing import Any, Dict, List
from monsterpp.argtypes import positive_int as _positive_int

__all__ = ["add_parser", "run", "DEFAULT_NUM_VIEWS"]

#: views per prediction, the reference included (MVSNet's test default)
DEFAULT_NUM_VIEWS = 5


def add_parser(subparsers: Any) -> None:
    """Register ``mvs`` (``func=run``)."""
    from monsterpp.mvs.fusion import FusionOptions

    fo = FusionOptions()
    p = subparsers.add_parser(
        "mvs", help="depth maps and a fused point cloud from posed images (COLMAP or MVSNet cameras)",
        description="Multi-view stereo on posed, unrectified images. Per reference view writes NAME.pfm (depth), "
                    "NAME.png (16-bit, depth*png-scale), NAME_color.png, NAME_conf.pfm/.png (confidence), NAME.ply "
                    "and cams/NAME_cam.txt under --out; --fuse also writes fused.ply.")
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--colmap", metavar="DIR", help="COLMAP sparse model folder (cameras/images[.bin|.txt])")
    src.add_argument("--cams", metavar="DIR", help="MVSNet cams/ folder of NNNNNNNN_cam.txt")
    p.add_argument("--images", required=True, metavar="DIR", help="the images the cameras refer to")
    p.add_argument("--pair", metavar="FILE", help="MVSNet pair.txt (default: pair.txt beside or inside --cams)")
    refs = p.add_mutually_exclusive_group()
    refs.add_argument("--ref", action="append", metavar="NAME", help="reference image (repeatable; default: --all)")
    refs.add_argument("--all", action="store_true", help="every image is a reference view (the default)")
    p.add_argument("--num-views", type=_positive_int, default=DEFAULT_NUM_VIEWS, metavar="N",
                   help=f"views per prediction, reference included (default {DEFAULT_NUM_VIEWS}); sources are chosen "
                        "automatically (pair.txt, shared COLMAP points, or the poses)")
    p.add_argument("--depth-range", nargs=2, type=float, metavar=("MIN", "MAX"),
                   help="depth range in the units of the poses (default: from cam.txt or the COLMAP points)")
    p.add_argument("--weights", metavar="W", help="MVS checkpoint (default: $MONSTERPP_WEIGHTS)")
    p.add_argument("--method", help="model (default with weights), planesweep, or package.module:callable")
    p.add_argument("--num-depths", type=_positive_int, metavar="D", help="plane-sweep hypotheses (planesweep)")
    p.add_argument("--iters", type=_positive_int, metavar="N", help="refinement iterations (model default)")
    p.add_argument("--max-dim", type=_positive_int, metavar="PX", help="downscale so the longer side is <= PX")
    p.add_argument("--device", default="auto", help="auto (default), cpu, cuda, cuda:N")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder")
    p.add_argument("--png-scale", type=float, default=1000.0, metavar="S",
                   help="16-bit PNG holds round(depth * S) (default 1000: mm for metres)")
    p.add_argument("--no-color", action="store_true", help="do not write NAME_color.png")
    p.add_argument("--no-ply", action="store_true", help="do not write per-view NAME.ply")
    p.add_argument("--fuse", action="store_true", help="fuse the reference views into fused.ply")
    p.add_argument("--fuse-reproj-px", type=float, default=fo.reproj_px, metavar="PX",
                   help=f"fusion: max reprojection error in pixels (default {fo.reproj_px:g}, MVSNet's)")
    p.add_argument("--fuse-rel-depth", type=float, default=fo.rel_depth, metavar="R",
                   help=f"fusion: max relative depth difference (default {fo.rel_depth:g}, MVSNet's and COLMAP's)")
    p.add_argument("--fuse-min-views", type=_positive_int, default=fo.min_views, metavar="K",
                   help=f"fusion: consistent neighbours needed (default {fo.min_views}, MVSNet's; capped at the "
                        "neighbours a view has)")
    p.add_argument("--min-confidence", type=float, default=fo.min_confidence, metavar="C",
                   help="ignore pixels below this confidence in PLYs and fusion (default 0: off)")
    p.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    p.set_defaults(func=run)


def _method(args: argparse.Namespace) -> Any:
    from monsterpp.mvs.predictors import load_method

    method = args.method
    weights = args.weights or os.environ.get("MONSTERPP_WEIGHTS")
    if method is None:
        if not weights:
            raise ValueError("no method: pass --weights PATH (an MVS checkpoint; or set MONSTERPP_WEIGHTS) "
                             "or --method planesweep (the classical baseline, no weights)")
        method = "model"
    return load_method(method, {"weights": weights, "device": args.device, "iters": args.iters,
                                "num_depths": args.num_depths})


def _stems(names: List[str]) -> List[str]:
    from monsterpp.errors import InputError

    stems = [os.path.splitext(n)[0] for n in names]
    seen: Dict[str, str] = {}
    for s, n in zip(stems, names):
        if s in seen:
            raise InputError(f"{seen[s]} and {n} would both be written as '{s}.*'; rename one of them")
        seen[s] = n
    return stems


def run(args: argparse.Namespace) -> int:
    """Execute ``mvs``; returns the exit status."""
    import numpy as np
    from tqdm import tqdm

    from monsterpp.data.cameras import select_source_views
    from monsterpp.errors import InputError
    from monsterpp.inference import write_ply
    from monsterpp.mvs.fusion import DepthView, FusionOptions, fuse_depth_maps
    from monsterpp.mvs.outputs import OUTPUT_SUFFIXES, write_view_outputs
    from monsterpp.mvs.pipeline import predict_depth, prepare_input
    from monsterpp.mvs.scene import check_depth_range, load_colmap_scene, load_mvsnet_scene

    if args.png_scale <= 0:
        raise InputError(f"--png-scale must be positive, got {args.png_scale:g}")
    if args.depth_range is not None:
        check_depth_range(args.depth_range, "--depth-range")
    if args.num_views < 2:
        raise InputError("--num-views must be at least 2 (the reference and one source)")
    scene = (load_colmap_scene(args.colmap, args.images) if args.colmap
             else load_mvsnet_scene(args.cams, args.images, args.pair))
    if len(scene.views) < 2:
        raise InputError(f"{scene.where} has {len(scene.views)} image; multi-view stereo needs at least 2")
    refs = [scene.index(r) for r in args.ref] if args.ref else list(range(len(scene.views)))
    refs = list(dict.fromkeys(refs))
    if args.fuse and len(refs) < 2:
        raise InputError("--fuse merges several reference views; give --all or at least two --ref")
    stems = _stems([v.name for v in scene.views])
    inputs = {os.path.abspath(p) for p in scene.image_paths}
    for i in refs:
        for suf in OUTPUT_SUFFIXES:
            if os.path.abspath(os.path.join(args.out, stems[i] + suf)) in inputs:
                raise InputError(f"writing {stems[i] + suf} into {args.out} would overwrite an input image; "
                                 "choose another --out")
    predictor = _method(args)
    multiple = int(getattr(predictor, "multiple", 32))
    os.makedirs(args.out, exist_ok=True)

    done: Dict[int, Any] = {}
    bar = tqdm(refs, unit="view", file=sys.stderr, disable=args.no_progress or len(refs) == 1)
    for i in bar:
        v = scene.views[i]
        rng = scene.depth_range(i, args.depth_range)
        chosen = scene.sources(i, args.num_views - 1, rng)
        if not chosen:
            raise InputError(f"{v.name}: no other view shares any part of its view (no common 3-D points, no "
                             "overlap of the frusta); check the poses or pass views that overlap")
        inp = prepare_input(scene.image_paths, scene.views, i, [j for j, _ in chosen], rng, multiple, args.max_dim)
        depth, conf = predict_depth(predictor, inp)
        npts = write_view_outputs(args.out, stems[i], depth, conf, inp.images[0], inp.intrinsics[0], inp.poses[0], rng,
                                  num_depths=args.num_depths or 128, png_scale=args.png_scale,
                                  color=not args.no_color, ply=not args.no_ply, min_confidence=args.min_confidence)
        names = ", ".join(f"{scene.views[j].name} ({vis:.0%} visible)" for j, vis in zip(inp.sources, inp.visibility))
        drop = "".join(f"; dropped {scene.views[j].name}: sees none of it" for j, _ in inp.dropped)
        print(f"monsterpp: {v.name}: {depth.shape[1]}x{depth.shape[0]}, depth {rng[0]:.4g}..{rng[1]:.4g}, "
              f"sources {names}{drop}" + (f", {npts} points" if npts is not None else ""), file=sys.stderr)
        if args.fuse:
            done[i] = DepthView(depth, inp.intrinsics[0], inp.poses[0], inp.images[0], conf)
    print(f"monsterpp: wrote {len(refs)} depth map{'s' if len(refs) != 1 else ''} to {args.out}")
    if args.fuse:
        opts = FusionOptions(args.fuse_reproj_px, args.fuse_rel_depth, args.fuse_min_views, args.min_confidence)
        order = list(done)
        neighbors = []
        for i in order:
            rng = scene.depth_range(i, args.depth_range)
            ranked = select_source_views(scene.views, i, opts.max_neighbors, pairs=scene.pairs, model=scene.model,
                                         depth_range=rng, candidates=order)
            neighbors.append([order.index(j) for j, _ in ranked])
        result = fuse_depth_maps([done[i] for i in order], neighbors, opts)
        short = [scene.views[i].name for k, i in enumerate(order) if len(neighbors[k]) < opts.min_views]
        if short:
            print(f"monsterpp: fusion: {len(short)} view(s) have fewer than {opts.min_views} neighbours "
                  f"(e.g. {short[0]}); they needed consistency in all the neighbours they have", file=sys.stderr)
        path = os.path.join(args.out, "fused.ply")
        write_ply(path, result.points, result.colors)
        kept = float(np.mean([m.mean() for m in result.masks])) if result.masks else 0.0
        print(f"monsterpp: fused {len(result.points)} points ({kept:.0%} of the pixels) into {path}")
    return 0

