"""``monsterpp predict --video ...``: the video mode of ``predict`` (:func:`monsterpp.jobs.video.predict_video`)."""

from __future__ import annotations

import argparse
import os
import sys

from monsterpp.core.errors import InputError

from .adapt import online_adapter
from .common import Context
from .runtime_options import anytime_options, predictor_from_args

__all__ = ["run_video"]


def run_video(args: argparse.Namespace, ctx: Context) -> int:
    """``predict`` with ``--video``; returns the exit status."""
    from tqdm import tqdm

    from monsterpp.io.video import open_stereo_source
    from monsterpp.jobs.video import predict_video

    if len(args.video) > 2:
        raise InputError(f"--video takes one side-by-side video or two (left, right), got {len(args.video)} paths")
    if args.strip_rows is not None:
        raise InputError("--strip-rows applies to image pairs; for a video give --max-memory (strips chosen per frame)")
    if args.save_npy or args.no_color:
        raise InputError("--save-npy and --no-color apply to image pairs; a video run writes a colour video "
                         "(and PFM frames with --save-frames)")
    source = open_stereo_source(args.video[0], args.video[1] if len(args.video) > 1 else None,
                                side_by_side=args.side_by_side)
    out_video = os.path.join(args.out, source.name + "_disp.mp4")
    if os.path.abspath(out_video) in {os.path.abspath(p) for p in args.video}:
        raise InputError(f"writing {out_video} would overwrite an input video; choose another --out")
    frames_dir = os.path.join(args.out, source.name + "_frames") if args.save_frames else None
    mono_video = os.path.join(args.out, source.name + "_mono.mp4") if args.save_mono else None
    adapter = online_adapter(args)
    predictor = predictor_from_args(args, ctx)
    anytime = anytime_options(args, predictor.model)
    with tqdm(total=len(source), unit="frame", file=sys.stderr, disable=None) as bar:
        result = predict_video(predictor, source, out_video, warm_start=args.warm_start, disp_range=args.disp_range,
                               frames_dir=frames_dir, fps=args.fps, progress=lambda n: bar.update(1),
                               max_memory=args.max_memory, mono_path=mono_video, adapt=adapter, **anytime)
    lo, hi = result.disp_range
    extra = f" and {result.frames} PFM frames to {frames_dir}" if frames_dir else ""
    extra += f", the monocular branch's to {mono_video}" if mono_video else ""
    if adapter is not None:
        print(f"monsterpp: {adapter.describe()}", file=sys.stderr)
    print(f"monsterpp: wrote {result.frames} frames ({result.fps:g} fps, colour range {lo:.2f}..{hi:.2f} px, "
          f"reuse it with --disp-range {lo:.2f} {hi:.2f}) to {result.path}{extra}")
    return 0
