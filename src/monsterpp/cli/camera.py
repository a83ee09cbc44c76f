"""``monsterpp predict --camera ...``: a live stereo camera (:class:`monsterpp.stream.live.CameraFrames`) into a
colour video and, with ``--save-frames``, every frame's files; stops at ``--frames``, ``--seconds`` or Ctrl-C."""

from __future__ import annotations

import argparse
import contextlib
import os
import signal
import sys
from typing import Any, Iterator

from monsterpp.core.errors import InputError

from .argtypes import positive_float, positive_int
from .adapt import online_adapter
from .common import Context, extra_options
from .runtime_options import anytime_options, predictor_from_args

__all__ = ["add_camera_arguments", "run_camera"]


def add_camera_arguments(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("live camera", "a stereo camera through OpenCV's capture API; docs: live camera")
    g.add_argument("--camera", metavar="DEV",
                   help="one side-by-side device (0, a video file or URL; left view in the left half) or two "
                        "devices 0,1 (left, right) paired by capture time within --sync-tolerance (default 0.02 s)")
    g.add_argument("--frames", type=positive_int, metavar="N", help="stop after N frame pairs")
    g.add_argument("--seconds", type=positive_float, metavar="S", help="stop after S seconds")
    g.add_argument("--preview", action="store_true",
                   help="show the left view and the disparity in a window (needs a display; q stops)")


@contextlib.contextmanager
def _stop_on_sigint(source: Any) -> Iterator[None]:
    """Ctrl-C ends the stream after the frame in progress, so what was written is kept; a second one
    interrupts at once."""
    def handler(signum: int, frame: Any) -> None:
        source.stop()
        signal.signal(signal.SIGINT, previous)

    previous = signal.getsignal(signal.SIGINT)
    try:
        signal.signal(signal.SIGINT, handler)
    except ValueError:  # not the main thread: Ctrl-C keeps its default
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


def run_camera(args: argparse.Namespace, ctx: Context) -> int:
    """``predict`` with ``--camera``; returns the exit status."""
    from monsterpp.jobs.video import DEFAULT_FPS
    from monsterpp.stream import FileSink, Stream, VideoSink, resolve_geometry
    from monsterpp.stream.live import CameraFrames, PreviewSink, display_available, parse_devices

    if args.left or args.right or args.video or args.bag:
        raise InputError("give one input: --camera, --left/--right, --video or --bag")
    if args.side_by_side or args.disp_range or args.skip_existing or args.save_mono:
        raise InputError("--side-by-side, --disp-range, --skip-existing and --save-mono apply to files, videos "
                         "and bags; one --camera device is side by side, two are left and right")
    from .bags import _BAG_ONLY

    given = [n for n in _BAG_ONLY if n != "sync_tolerance" and getattr(args, n, None) not in (None, False)]
    if given:
        raise InputError(f"{', '.join('--' + n.replace('_', '-') for n in given)}: bag options; --camera takes "
                         "--sync-tolerance for two devices")
    if args.preview and not display_available():
        raise InputError("--preview needs a display (DISPLAY or WAYLAND_DISPLAY is unset); without it the camera "
                         "runs headless, writing the video")
    options = extra_options(args)
    geometry = resolve_geometry(options)  # a camera carries none of its own
    devices = parse_devices(args.camera)
    adapter = online_adapter(args)
    predictor = predictor_from_args(args, ctx)
    anytime = anytime_options(args, predictor.model)
    source = CameraFrames(devices, tolerance=args.sync_tolerance or 0.02, frames=args.frames, seconds=args.seconds)
    video = os.path.join(args.out, source.name + "_disp.mp4")
    frames_dir = os.path.join(args.out, source.name + "_frames") if args.save_frames else None
    sinks = [VideoSink(video, args.fps or DEFAULT_FPS)]
    if frames_dir is not None:
        sinks.append(FileSink(frames_dir, options, geometry, color=not args.no_color, save_npy=args.save_npy,
                              color_scale="first"))
    if args.preview:
        sinks.append(PreviewSink(on_quit=source.stop))
    stream = Stream(source, predictor, sinks, options=options, geometry=geometry, max_memory=args.max_memory,
                    warm_start=args.warm_start, adapt=adapter, **anytime)
    print(f"monsterpp: {source.name}: streaming; Ctrl-C stops", file=sys.stderr)
    with source, _stop_on_sigint(source):
        report = stream.run()
    if adapter is not None:
        print(f"monsterpp: {adapter.describe()}", file=sys.stderr)
    extra = f" and every frame's files to {frames_dir}" if frames_dir else ""
    print(f"monsterpp: wrote {report.done} frames to {video}{extra}; dropped {source.dropped} (a newer frame was "
          f"there first)" + (f", {source.unpaired} left frames without a right one within "
                             f"{source.tolerance:g} s" if len(devices) == 2 else ""))
    return 0
