"""``monsterpp mvs``: depth maps (and a fused point cloud) from posed, unrectified images
(:func:`monsterpp.mvs.reconstruct.reconstruct`)."""

from __future__ import annotations

import argparse
import os
import sys
from typing import Any

from .argtypes import positive_int
from .common import WEIGHTS_ENV, Context, progress_bar
from .shards import add_skip_existing_argument, finish, job_from_args

__all__ = ["add_parser", "run"]


def add_parser(subparsers: Any) -> None:
    """Register ``mvs`` (``func=run``)."""
    from monsterpp.mvs.fusion import FusionOptions
    from monsterpp.mvs.reconstruct import DEFAULT_NUM_VIEWS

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
    p.add_argument("--num-views", type=positive_int, default=DEFAULT_NUM_VIEWS, metavar="N",
                   help=f"views per prediction, reference included (default {DEFAULT_NUM_VIEWS}); sources are chosen "
                        "automatically (pair.txt, shared COLMAP points, or the poses)")
    p.add_argument("--depth-range", nargs=2, type=float, metavar=("MIN", "MAX"),
                   help="depth range in the units of the poses (default: from cam.txt or the COLMAP points)")
    p.add_argument("--weights", metavar="W", help=f"MVS checkpoint (default: ${WEIGHTS_ENV})")
    p.add_argument("--method", help="model (default with weights), planesweep, or package.module:callable")
    p.add_argument("--num-depths", type=positive_int, metavar="D", help="plane-sweep hypotheses (planesweep)")
    p.add_argument("--iters", type=positive_int, metavar="N", help="refinement iterations (model default)")
    p.add_argument("--max-dim", type=positive_int, metavar="PX", help="downscale so the longer side is <= PX")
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
    p.add_argument("--fuse-min-views", type=positive_int, default=fo.min_views, metavar="K",
                   help=f"fusion: consistent neighbours needed (default {fo.min_views}, MVSNet's; capped at the "
                        "neighbours a view has)")
    p.add_argument("--min-confidence", type=float, default=fo.min_confidence, metavar="C",
                   help="ignore pixels below this confidence in PLYs and fusion (default 0: off)")
    p.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    add_skip_existing_argument(p, "views")
    p.set_defaults(func=run)


def _method(args: argparse.Namespace, ctx: Context) -> Any:
    from monsterpp.methods import load_method

    method = args.method
    weights = args.weights or os.environ.get(WEIGHTS_ENV)
    if method is None:
        if not weights:
            raise ValueError("no method: pass --weights PATH (an MVS checkpoint; or set MONSTERPP_WEIGHTS) "
                             "or --method planesweep (the classical baseline, no weights)")
        method = "model"
    return load_method(method, {"weights": weights, "device": args.device, "iters": args.iters,
                                "max_disp": None, "num_depths": args.num_depths, "loader": ctx.load_model}, task="mvs")


def _say_view(v: Any) -> None:
    names = ", ".join(f"{name} ({vis:.0%} visible)" for name, vis in v.sources)
    drop = "".join(f"; dropped {name}: sees none of it" for name in v.dropped)
    print(f"monsterpp: {v.name}: {v.size[0]}x{v.size[1]}, depth {v.depth_range[0]:.4g}..{v.depth_range[1]:.4g}, "
          f"sources {names}{drop}" + (f", {v.points} points" if v.points is not None else ""), file=sys.stderr)


def run(args: argparse.Namespace, ctx: Context) -> int:
    """Execute ``mvs``; returns the exit status."""
    from monsterpp.mvs.fusion import FusionOptions
    from monsterpp.mvs.reconstruct import MVSOptions, check_no_overwrite, check_options, reconstruct, reference_views
    from monsterpp.mvs.scene import load_colmap_scene, load_mvsnet_scene

    options = MVSOptions(num_views=args.num_views, depth_range=tuple(args.depth_range) if args.depth_range else None,
                         max_dim=args.max_dim, png_scale=args.png_scale, color=not args.no_color, ply=not args.no_ply,
                         min_confidence=args.min_confidence, num_depths=args.num_depths)
    check_options(options)
    scene = (load_colmap_scene(args.colmap, args.images) if args.colmap
             else load_mvsnet_scene(args.cams, args.images, args.pair))
    refs = reference_views(scene, args.ref, fuse=args.fuse)
    check_no_overwrite(scene, refs, args.out)
    job = job_from_args(args)  # torchrun: this rank's block of the reference views, fused on rank 0
    args.device = job.device_name(args.device)
    predictor = _method(args, ctx)
    fusion = (FusionOptions(args.fuse_reproj_px, args.fuse_rel_depth, args.fuse_min_views, args.min_confidence)
              if args.fuse else None)
    bar = progress_bar("view", disable=args.no_progress or len(refs) == 1)
    if job.reports:
        from monsterpp.jobs.reconstruct import reconstruct_job

        total, fused = reconstruct_job(scene, refs, predictor, args.out, job=job, options=options, fusion=fusion,
                                       on_view=_say_view, progress=bar)
        rc = finish(job, "view", f"monsterpp: wrote {total.done} depth maps to {args.out}", total)
        if rc or fused is None:
            return rc
    else:
        job.close()
        result = reconstruct(scene, predictor, args.out, refs=refs, options=options, fusion=fusion,
                             on_view=_say_view, progress=bar)
        n = len(result.views)
        print(f"monsterpp: wrote {n} depth map{'s' if n != 1 else ''} to {args.out}")
        fused = result.fused
    if fused is not None:
        if fused.short:
            print(f"monsterpp: fusion: {len(fused.short)} view(s) have fewer than {fused.min_views} neighbours "
                  f"(e.g. {fused.short[0]}); they needed consistency in all the neighbours they have", file=sys.stderr)
        print(f"monsterpp: fused {fused.points} points ({fused.kept:.0%} of the pixels) into {fused.path}")
    return 0
