"""``monsterpp predict --bag ...``: the ROS bag mode of ``predict`` (:class:`monsterpp.jobs.bags.BagJob`), sharded by
pair range under torchrun, with every runtime."""

from __future__ import annotations

import argparse

from monsterpp.core.errors import InputError

from .argtypes import non_negative_float
from .adapt import online_adapter
from .common import Context, extra_options, progress_counter
from .runtime_options import anytime_options, predictor_from_args
from .shards import finish, job_options, say

__all__ = ["add_bag_arguments", "takes_bag", "run_bag"]

_BAG_ONLY = ("left_topic", "right_topic", "left_info_topic", "right_info_topic", "sync_tolerance", "start", "end",
             "every", "out_bag", "out_points")


def add_bag_arguments(p: argparse.ArgumentParser) -> None:
    """The ROS bag options of ``predict`` (and ``--skip-existing``)."""
    from .shards import add_skip_existing_argument

    g = p.add_argument_group("ROS bags", "stereo streams of a ROS 1 or ROS 2 bag (needs rosbags: pip install "
                                         "'monsterpp[ros]'); docs: ROS bags")
    g.add_argument("--bag", metavar="PATH", help="ROS 1 .bag file, or ROS 2 bag folder (sqlite3 or MCAP), "
                                                  "instead of --left/--right/--video")
    g.add_argument("--left-topic", metavar="T", help="left sensor_msgs/Image or CompressedImage topic")
    g.add_argument("--right-topic", metavar="T", help="right image topic")
    g.add_argument("--left-info-topic", metavar="T",
                   help="left camera_info topic (default: NS/camera_info beside NS/image...)")
    g.add_argument("--right-info-topic", metavar="T", help="right camera_info topic (default: as for the left)")
    g.add_argument("--sync-tolerance", type=non_negative_float, default=0.0, metavar="SECONDS",
                   help="pair each left frame with the nearest right frame at most this far apart in header "
                        "stamp (default 0: equal stamps); with two --camera devices, in capture time (default 0.02)")
    g.add_argument("--start", type=int, metavar="N", help="first matched pair (0-based)")
    g.add_argument("--end", type=int, metavar="N", help="stop before this matched pair")
    g.add_argument("--every", type=int, metavar="K", help="every K-th matched pair")
    g.add_argument("--out-bag", metavar="PATH",
                   help="write a bag of the input's kind (NAME.bag for ROS 1, a folder for ROS 2) with "
                        "PREFIX/disparity (stereo_msgs/DisparityImage) and PREFIX/depth (32FC1 m) per pair, "
                        "PREFIX/confidence with --confidence; instead of files in --out")
    g.add_argument("--out-prefix", default="/monsterpp", metavar="PREFIX",
                   help="topic prefix in --out-bag (default /monsterpp)")
    g.add_argument("--out-points", action="store_true",
                   help="also write PREFIX/points2 (sensor_msgs/PointCloud2, xyz + rgb) into --out-bag")
    add_skip_existing_argument(p, "pairs")


def takes_bag(args: argparse.Namespace) -> bool:
    """Whether ``predict`` runs the bag mode; refuses what sharding cannot do (one video in several ranks)."""
    if getattr(args, "bag", None):
        return True
    given = [n for n in _BAG_ONLY if getattr(args, n, None) not in (None, False, 0.0)]
    if given:
        flags = ", ".join("--" + n.replace("_", "-") for n in given)
        raise InputError(f"{flags} appl{'ies' if len(given) == 1 else 'y'} to --bag only")
    if getattr(args, "video", None):
        from monsterpp.core.distributed import ShardEnv

        if getattr(args, "skip_existing", False):
            raise InputError("--skip-existing applies to image pairs and bags, not --video")
        if ShardEnv.from_environ().distributed:
            raise InputError("--video runs in one process (a warm start goes from frame to frame); under "
                             "torchrun give image pairs or a --bag")
    return False


def run_bag(args: argparse.Namespace, ctx: Context) -> int:
    """``predict`` with ``--bag``: a :class:`monsterpp.jobs.bags.BagJob`; returns the exit status."""
    from monsterpp.jobs.bags import BagJob

    if args.left or args.right or args.video:
        raise InputError("give one input: --bag, --left/--right, or --video")
    if not (args.left_topic and args.right_topic):
        raise InputError("--bag needs --left-topic and --right-topic (its image topics)")
    if args.side_by_side or args.save_frames or args.fps:
        raise InputError("--side-by-side, --save-frames and --fps apply to --video only")
    job = BagJob(args.bag, args.left_topic, args.right_topic, out=args.out, out_bag=args.out_bag,
                 out_prefix=args.out_prefix, out_points=args.out_points, options=extra_options(args),
                 left_info_topic=args.left_info_topic, right_info_topic=args.right_info_topic,
                 sync_tolerance=args.sync_tolerance, start=args.start, end=args.end, every=args.every,
                 color=not args.no_color, save_npy=args.save_npy, warm_start=args.warm_start,
                 disp_range=tuple(args.disp_range) if args.disp_range else None, job=job_options(args))
    say(job.job, f"monsterpp: {job.describe()}")
    if job.prepare().finished:
        job.job.close()
        say(job.job, f"monsterpp: {args.out_bag} is complete; nothing to do (--skip-existing)")
        return 0
    adapter = online_adapter(args)
    predictor = predictor_from_args(args, ctx, job.job.env)
    anytime = anytime_options(args, predictor.model)
    with progress_counter("pair", len(job.mine)) as tick:
        result = job.run(predictor, progress=tick, max_memory=args.max_memory, adapt=adapter, **anytime)
    if adapter is not None:
        say(job.job, f"monsterpp: {adapter.describe()}")
    total, env = result.summary, job.job.env
    if args.out_bag and not total.failed:
        plain = (f"monsterpp: wrote {result.messages} messages of {len(job.selected)} pairs to {args.out_bag}"
                 if env.is_main else "")
    else:
        where = args.out_bag or args.out
        plain = f"monsterpp: wrote {total.done} disparity map{'s' if total.done != 1 else ''} to {where}"
    if result.disp_range is not None and not args.out_bag and not args.disp_range and not env.distributed:
        lo, hi = result.disp_range
        plain += f" (colour range {lo:.2f}..{hi:.2f} px, reuse it with --disp-range {lo:.2f} {hi:.2f})"
    if not env.is_main and not total.failed:
        return 0
    return finish(job.job, "pair", plain, total)
