"""``monsterpp ros2-play BAG``: a bag's image and camera_info topics published at the recorded rate
(:func:`monsterpp.ros2.play.run_play`), to drive ``monsterpp ros2`` from a recording with pip alone."""

from __future__ import annotations

import argparse
import sys
from typing import Any

from .argtypes import positive_float
from .common import Context

__all__ = ["add_parser", "run"]

_EPILOG = """examples:
  monsterpp ros2-play drive.bag --left-topic /cam/left/image_raw --right-topic /cam/right/image_raw
  monsterpp ros2-play drive.mcap --topics /cam/left/image_rect /cam/left/camera_info --ros-args \\
      -r /cam/left/image_rect:=/stereo/left/image_rect
docs: ROS 2 node"""


def add_parser(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "ros2-play", help="publish a bag's image and camera_info topics at the recorded rate",
        description="Publish the Image, CompressedImage and CameraInfo messages of a ROS 1 or ROS 2 bag at the "
                    "recorded rate. With --left-topic/--right-topic the pair is published as the node expects it: "
                    "NS/left/image_rect, NS/left/camera_info, NS/right/... (NS: --namespace); otherwise --topics "
                    "(default: every such topic) under their own names.",
        epilog=_EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("bag", metavar="BAG", help="ROS 1 .bag file, ROS 2 bag folder, or .mcap / .db3 file")
    p.add_argument("--left-topic", metavar="T", help="the left image topic of the bag")
    p.add_argument("--right-topic", metavar="T", help="the right image topic")
    p.add_argument("--left-info-topic", metavar="T", help="left camera_info (default: NS/camera_info beside the image)")
    p.add_argument("--right-info-topic", metavar="T", help="right camera_info (default: as for the left)")
    p.add_argument("--namespace", default="/stereo", metavar="NS", help="where the pair goes (default /stereo)")
    p.add_argument("--image-name", default="image_rect", metavar="NAME",
                   help="the published image topics' last part (default image_rect; image_raw for unrectified "
                        "images, with the node's --rectify)")
    p.add_argument("--topics", nargs="+", default=[], metavar="T", help="publish these topics under their names")
    p.add_argument("--rate", type=positive_float, default=1.0, help="speed relative to the recording (default 1)")
    p.add_argument("--loop", action="store_true", help="start again at the end (stamps keep increasing)")
    p.add_argument("--restamp", action="store_true",
                   help="shift every header stamp so that the first message is stamped now (latency in the node's "
                        "status is then from capture, as with a camera)")
    p.add_argument("--no-wait", action="store_true", help="start at once, not when the image topics have a subscriber")
    p.add_argument("--qos", choices=("reliable", "sensor_data"), default="reliable",
                   help="QoS of the publishers (default reliable: every subscriber gets the messages)")
    p.add_argument("--ros-args", dest="ros_args", nargs=argparse.REMAINDER, default=[], metavar="ARGS",
                   help="everything after it goes to ROS (remapping: -r FROM:=TO, -r __ns:=NS)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace, ctx: Context) -> int:
    """Execute ``ros2-play``; returns the exit status."""
    from monsterpp.core.errors import InputError
    from monsterpp.io.ros.bags import bag_topics
    from monsterpp.ros2.play import playable, run_play, stereo_topics

    stereo = args.left_topic or args.right_topic
    if stereo and not (args.left_topic and args.right_topic):
        raise InputError("--left-topic and --right-topic go together")
    if stereo and args.topics:
        raise InputError("give --left-topic/--right-topic (the pair, renamed) or --topics (under their names)")
    if (args.left_info_topic or args.right_info_topic) and not stereo:
        raise InputError("--left-info-topic and --right-info-topic go with --left-topic/--right-topic")
    if stereo:
        topics = stereo_topics(bag_topics(args.bag), args.left_topic, args.right_topic, left_info=args.left_info_topic,
                               right_info=args.right_info_topic, namespace=args.namespace, image=args.image_name)
    else:
        topics = playable(args.bag, args.topics)
    say = lambda text: print(f"monsterpp: {text}", file=sys.stderr, flush=True)  # noqa: E731
    say(f"{args.bag}: " + ", ".join(t if t == o else f"{t} -> {o}" for t, o in topics.items()))
    report = run_play(args.bag, topics, rate=args.rate, loop=args.loop, restamp=args.restamp, wait=not args.no_wait,
                      qos=args.qos, ros_args=args.ros_args, log=say)
    say(f"published {report.messages} messages in {report.seconds:.1f} s ({report.passes} "
        f"pass{'es' if report.passes != 1 else ''}){'; stopped' if report.stopped else ''}")
    return 0
