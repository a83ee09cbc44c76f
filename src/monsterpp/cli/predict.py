"""``monsterpp predict``: disparity for rectified pairs (files, folders, globs) or a stereo video.

Image pairs run as a :class:`monsterpp.jobs.pairs.PairsJob`, with the confidence, depth, point-cloud and raw-camera
outputs of :class:`monsterpp.stream.ExtraOptions`; ``--video`` runs :mod:`monsterpp.cli.video`, ``--bag``
:mod:`monsterpp.cli.bags`.
"""

from __future__ import annotations

import argparse
from typing import Any

from monsterpp.core.errors import InputError

from .adapt import add_online_arguments
from .argtypes import finite_float, memory_size, positive_float, positive_int, unit_float
from .bags import add_bag_arguments
from .camera import add_camera_arguments
from .common import (Context, add_device_argument, add_precision_argument, add_weights_argument, extra_options,
                     progress_counter)
from .runtime_options import add_runtime_arguments, anytime_options, predictor_from_args
from .shards import finish, job_options

__all__ = ["add_parser", "run"]


def run(args: argparse.Namespace, ctx: Context) -> int:
    """Execute ``predict``; returns the exit status."""
    from .bags import run_bag, takes_bag

    if args.camera:
        from .camera import run_camera

        return run_camera(args, ctx)
    if args.frames or args.seconds or args.preview:
        raise InputError("--frames, --seconds and --preview apply to --camera")
    if takes_bag(args):
        return run_bag(args, ctx)
    if args.video:
        if args.left or args.right:
            raise InputError("give either --video or --left/--right, not both")
        from .video import run_video

        return run_video(args, ctx)
    if not (args.left and args.right):
        raise InputError("predict needs --left and --right (images, folders or globs), or --video")
    if args.adapt:
        raise InputError("--adapt applies to --video, --bag and --camera; for image pairs run monsterpp adapt "
                         "--left ... --right ... --out DIR, then predict with --weights DIR/model.safetensors")
    if args.side_by_side or args.warm_start or args.disp_range or args.save_frames or args.fps:
        raise InputError("--side-by-side, --warm-start, --disp-range, --save-frames and --fps apply to --video "
                         "(--warm-start, --save-frames and --fps also to --camera)")
    from monsterpp.jobs.pairs import PairsJob

    # torchrun: this rank's block of the pairs; --skip-existing: less the complete ones
    job = PairsJob(args.left, args.right, args.out, options=extra_options(args), color=not args.no_color,
                   save_npy=args.save_npy, job=job_options(args))
    predictor = predictor_from_args(args, ctx, job.job.env)
    anytime = anytime_options(args, predictor.model)
    with progress_counter("pair", len(job.todo)) as tick:
        result = job.run(predictor, progress=tick, max_memory=args.max_memory, **anytime)
    n = result.report.done
    return finish(job.job, "pair", f"monsterpp: wrote {n} disparity map{'s' if n != 1 else ''} to {args.out}",
                  result.summary)


def _add_extra_outputs(p: argparse.ArgumentParser) -> None:
    """The confidence / depth / raw-camera options (the fields of ``ExtraOptions``)."""
    g = p.add_argument_group("confidence, metric depth and point clouds")
    g.add_argument("--confidence", action="store_true",
                   help="also write NAME_conf.png (16-bit, 0..65535) and NAME_conf.pfm (float, 0..1)")
    g.add_argument("--lr-check", action="store_true",
                   help="multiply the confidence by a left-right consistency check (a second forward pass)")
    g.add_argument("--calib", metavar="FILE",
                   help="calibration of the rectified pair: Middlebury calib.txt, KITTI calib_cam_to_cam.txt "
                        "(P_rect_02/03) or calib.txt (P2/P3), OpenCV stereo YAML/XML/JSON (P1 P2 or Q); "
                        "writes NAME_depth.pfm (m), NAME_depth.png (mm) and NAME.ply")
    g.add_argument("--calib-unit", choices=("m", "cm", "mm"),
                   help="length unit of the calibration file's baseline/T (default: mm for Middlebury, else m)")
    g.add_argument("--focal", type=positive_float, metavar="PX", help="focal length in pixels (instead of --calib)")
    g.add_argument("--baseline", type=positive_float, metavar="M", help="baseline in metres (with --focal)")
    g.add_argument("--doffs", type=finite_float, metavar="PX", default=None,
                   help="cx_right - cx_left in pixels (with --focal; default 0): depth = f B / (d + doffs)")
    g.add_argument("--max-depth", type=positive_float, metavar="M", help="drop depth and points beyond M metres")
    g.add_argument("--min-confidence", type=unit_float, metavar="C",
                   help="drop depth and points whose confidence is below C (computes the confidence)")
    g.add_argument("--no-ply", action="store_true", help="do not write the point cloud NAME.ply")
    g.add_argument("--save-mono", action="store_true",
                   help="also write the monocular branch's maps: NAME_mono.pfm (relative inverse depth), "
                        "NAME_mono_disp.pfm (aligned to the disparity, px) and NAME_mono_color.png; with --video, "
                        "NAME_mono.mp4 (and per-frame PFMs with --save-frames)")
    r = p.add_argument_group("raw (unrectified) cameras")
    r.add_argument("--rectify", metavar="CALIB",
                   help="OpenCV stereo calibration of the raw cameras (K1 D1 K2 D2 R T, YAML/XML/JSON): rectify "
                        "each pair first, write results in the rectified frame and mapped onto the original "
                        "left image (NAME_orig.*); implies --preflight and the depth outputs")
    r.add_argument("--rectify-alpha", type=unit_float, default=None, metavar="A",
                   help="cv2.stereoRectify free scaling: 0 (default) crops to valid pixels, 1 keeps all")
    r.add_argument("--preflight", action="store_true",
                   help="check each pair before the forward pass (swapped views, vertical misalignment, "
                        "disparity range, exposure) and stop with the problems found")
    r.add_argument("--no-preflight", action="store_true", help="skip the check that --rectify turns on")


def _add_video(p: argparse.ArgumentParser) -> None:
    v = p.add_argument_group("video", "stereo video or image sequences (needs PyAV: pip install av)")
    v.add_argument("--video", nargs="+", metavar="V",
                   help="left and right videos, or two image folders/globs (a sequence), or one video with "
                   "--side-by-side")
    v.add_argument("--side-by-side", action="store_true", help="one video with the left view in its left half")
    v.add_argument("--warm-start", action="store_true",
                   help="start each frame from the previous frame's disparity (faster convergence, less flicker)")
    v.add_argument("--disp-range", nargs=2, type=finite_float, metavar=("MIN", "MAX"),
                   help="colour scale in pixels, the same for every frame (default: from the first frame)")
    v.add_argument("--save-frames", action="store_true",
                   help="also write every frame's disparity as PFM (--camera: every frame's files, named by stamp)")
    v.add_argument("--fps", type=positive_float,
                   help="output frame rate (default: the input's; 10 for images and --camera)")


def add_parser(subparsers: Any) -> None:
    """Register ``predict`` (``func=run``)."""
    p = subparsers.add_parser(
        "predict",
        help="estimate disparity for rectified stereo pairs",
        description="Estimate left-view disparity. For each pair, writes NAME.pfm (float disparity), "
        "NAME.png (16-bit, disparity*256, KITTI convention) and NAME_color.png under --out. With --video, "
        "writes NAME_disp.mp4 (colour, one fixed scale) and with --save-frames NAME_frames/000000.pfm, ...",
    )
    add_weights_argument(p)
    p.add_argument("--left", metavar="L", help="left image, folder of images, or glob")
    p.add_argument("--right", metavar="R", help="right image, folder of images, or glob")
    p.add_argument("--out", default="out", metavar="DIR", help="output folder (default: out)")
    p.add_argument("--iters", type=positive_int, metavar="N", help="refinement iterations (default: the model's)")
    p.add_argument("--max-disp", type=positive_int, metavar="D", help="maximum disparity (default: the model's)")
    p.add_argument("--until", type=positive_float, metavar="PX",
                   help="MonSter++: stop the stereo-only iterations once the mean update falls below PX pixels "
                        "(at 1/4 resolution); the mutual iterations still run (--iters: the most)")
    p.add_argument("--time-budget", type=positive_float, metavar="MS",
                   help="MonSter++: as many stereo-only iterations as fit in MS milliseconds per pair, from "
                        "the step times measured as it runs; the mutual iterations still run")
    add_device_argument(p)
    add_precision_argument(p)
    add_runtime_arguments(p)
    p.add_argument("--max-memory", type=memory_size, metavar="SIZE",
                   help="peak memory budget (runtime + weights + working memory, e.g. 8G or 512M): larger "
                        "pairs run as overlapping full-width row strips that fit it (results close to, not "
                        "identical with, one whole-image pass; docs: performance, 'High resolution')")
    p.add_argument("--strip-rows", type=positive_int, metavar="N",
                   help="run in row strips of N rows (a multiple of 32, at least 64), 64 rows shared by "
                        "neighbours; overrides --max-memory")
    p.add_argument("--no-color", action="store_true", help="do not write NAME_color.png")
    p.add_argument("--save-npy", action="store_true", help="also write NAME.npy (float32 disparity)")
    _add_video(p)
    _add_extra_outputs(p)
    add_bag_arguments(p)
    add_camera_arguments(p)
    add_online_arguments(p)
    p.set_defaults(func=run)
