"""``monsterpp adapt``: fine-tune a stereo model on a user's own unlabelled recordings
(:func:`monsterpp.train.adapt.adapt`).

::

    monsterpp adapt --left rec/left --right rec/right --out adapted --minutes 30
    monsterpp adapt --video left.mp4 right.mp4 --out adapted --steps 300
    monsterpp adapt --bag run.mcap --left-topic /cam/left/image_rect --right-topic /cam/right/image_rect --out adapted
    monsterpp predict --weights adapted/model.safetensors --left ... --right ...

The inputs are ``predict``'s (pairs, folders and globs, ``--video``, ``--bag`` with its topics); trailing
``KEY=VALUE`` items set the ``adapt`` recipe (``optim.lr=5e-5``).
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

from .argtypes import non_negative_float, positive_float, positive_int, unit_float
from .common import Context, add_weights_argument, weights_label

__all__ = ["add_parser", "run"]


def add_parser(subparsers: Any) -> None:
    """Register ``adapt`` (``func=run``)."""
    p = subparsers.add_parser(
        "adapt", help="adapt a model to your own cameras from unlabelled recordings",
        description="Fine-tune a stereo model (default: the embedded one) on rectified pairs of your own rig, "
                    "without labels: photometric reconstruction, edge-aware smoothness and SGBM pseudo-labels. "
                    "Writes OUT/model.safetensors (use it as --weights) only if it lowers the unsupervised "
                    "objective on a held-back share of your frames, and OUT/summary.json.")
    add_weights_argument(p, help="the model to adapt (a file or registered name; default: $MONSTERPP_WEIGHTS, "
                                 "else the embedded default)")
    p.add_argument("--left", metavar="L", help="left images: a file, folder or glob")
    p.add_argument("--right", metavar="R", help="right images: a file, folder or glob")
    p.add_argument("--video", nargs="+", metavar="V", help="left and right videos or image sequences, or one "
                                                             "video with --side-by-side")
    p.add_argument("--side-by-side", action="store_true", help="one video with the left view in its left half")
    g = p.add_argument_group("ROS bags")
    g.add_argument("--bag", metavar="PATH", help="ROS 1 .bag file or ROS 2 bag folder")
    g.add_argument("--left-topic", metavar="T", help="left image topic")
    g.add_argument("--right-topic", metavar="T", help="right image topic")
    g.add_argument("--sync-tolerance", type=non_negative_float, default=0.0, metavar="SECONDS",
                   help="pair frames at most this far apart in stamp (default 0: equal stamps)")
    g.add_argument("--start", type=int, metavar="N", help="first matched pair (0-based)")
    g.add_argument("--end", type=int, metavar="N", help="stop before this matched pair")
    g.add_argument("--every", type=int, metavar="K", help="every K-th matched pair")
    p.add_argument("--out", required=True, metavar="OUT",
                   help="output folder: model.safetensors, summary.json, frames/, checkpoints/")
    budget = p.add_mutually_exclusive_group()
    budget.add_argument("--steps", type=positive_int, metavar="N", help="optimizer steps (default: the recipe's 500)")
    budget.add_argument("--minutes", type=positive_float, metavar="M", help="train for M minutes instead")
    p.add_argument("--resume", action="store_true", help="continue the run in --out from its newest checkpoint")
    p.add_argument("--train-mono", action="store_true",
                   help="also adapt the monocular branch's encoder and depth head (default: frozen)")
    f = p.add_argument_group("frames")
    f.add_argument("--max-frames", type=positive_int, default=200, metavar="N",
                   help="at most N pairs, spread evenly over the recording (default 200)")
    f.add_argument("--held-share", type=unit_float, default=0.1, metavar="F",
                   help="share of the pairs held back to judge the result (default 0.1)")
    f.add_argument("--scale", type=positive_float, default=1.0, metavar="S",
                   help="resize the views by S first (as predict --scale would run them; default 1)")
    f.add_argument("--min-confidence", type=unit_float, default=0.5, metavar="C",
                   help="keep SGBM pseudo-labels whose left-right confidence is at least C (default 0.5)")
    p.add_argument("overrides", nargs="*", metavar="KEY=VALUE", help="settings of the adapt recipe, e.g. optim.lr=2e-5")
    p.set_defaults(func=run)


def run(args: argparse.Namespace, ctx: Context) -> int:
    """Execute ``adapt``; returns the exit status (0 also when the result is not written: it says why)."""
    from monsterpp.stream.sources import open_recording
    from monsterpp.train.adapt import adapt
    from monsterpp.train.frames import FrameSettings

    from . import log_to_stderr

    weights = weights_label(args.weights)
    source, description = open_recording(
        left=args.left, right=args.right, video=args.video or (), side_by_side=args.side_by_side, bag=args.bag,
        left_topic=args.left_topic, right_topic=args.right_topic, sync_tolerance=args.sync_tolerance,
        start=args.start, end=args.end, every=args.every)
    settings = FrameSettings(max_frames=args.max_frames, held_share=args.held_share, scale=args.scale,
                             min_confidence=args.min_confidence)
    say = lambda line: print(f"monsterpp adapt: {line}", file=sys.stderr)  # noqa: E731
    say(description)
    with log_to_stderr("monsterpp.train", "monsterpp adapt: "):
        result = adapt(source, args.out, weights=weights, steps=args.steps, minutes=args.minutes,
                       resume=args.resume, train_mono=args.train_mono, settings=settings,
                       overrides=args.overrides or (), description=description, say=say, progress=True)
    s = result.summary
    rate = f", {s['steps_per_hour']:.0f} steps/h" if s.get("steps_per_hour") else ""
    say(f"{s['steps']} steps in {s['seconds_training'] / 60:.1f} min ({s['precision']} on {s['cpu']}{rate})")
    print(f"monsterpp adapt: {result.message}")
    return 0


def add_online_arguments(p: argparse.ArgumentParser) -> None:
    """``predict``'s adaptation while streaming (``--video``, ``--bag``, ``--camera``)."""
    g = p.add_argument_group("adaptation while streaming", "--video, --bag and --camera: train the model on the "
                                                            "frames as they pass (eager runtime; docs: adapting)")
    g.add_argument("--adapt", action="store_true",
                   help="adapt the model to the frames without labels as they stream; the weights are saved to "
                        "--adapt-out when the run ends (also on Ctrl-C)")
    g.add_argument("--adapt-out", metavar="FILE",
                   help="where the adapted weights go (default: OUT/adapted.safetensors); load them with --weights")
    g.add_argument("--adapt-every", type=positive_int, metavar="N",
                   help="one adaptation step every N frames (default: by --adapt-share)")
    g.add_argument("--adapt-share", type=unit_float, default=0.4, metavar="F",
                   help="adapt while the time spent adapting is below F of the stream's time, so the output rate "
                        "stays near 1 - F of the rate without adaptation (default 0.4)")


def online_adapter(args: argparse.Namespace) -> Any:
    """The :class:`~monsterpp.train.online.OnlineAdapter` of ``predict``'s flags, or ``None`` without ``--adapt``;
    called before the model loads, so that what cannot adapt is refused first."""
    import os

    from monsterpp.core.errors import InputError

    if not args.adapt:
        if args.adapt_out or args.adapt_every:
            raise InputError("--adapt-out and --adapt-every go with --adapt")
        return None
    from monsterpp.core.distributed import ShardEnv

    if ShardEnv.from_environ().distributed:
        raise InputError("--adapt runs in one process (each rank would adapt its own copy); run it without torchrun")
    from monsterpp.train.online import OnlineAdapter, OnlineOptions

    OnlineAdapter.check_runtime(args.runtime)
    path = args.adapt_out or os.path.join(args.out, "adapted.safetensors")
    options = OnlineOptions(save_to=path, every=args.adapt_every or 0, share=args.adapt_share)
    return OnlineAdapter(options, say=lambda line: print(f"monsterpp: {line}", file=sys.stderr))
