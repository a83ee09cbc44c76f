"""``monsterpp ros2``: the live ROS 2 node (:func:`monsterpp.ros2.node.run_node`). Every flag sets the ROS
parameter of its name (:data:`monsterpp.ros2.params.PARAMS`); ``--ros-args`` and what follows go to ROS
(remapping, ``-p``, ``--params-file``); ``--write-params`` writes a params YAML."""

from __future__ import annotations

import argparse
import sys
from typing import Any

from .common import Context

__all__ = ["add_parser", "run"]

_EPILOG = """examples:
  monsterpp ros2 --ros-args -r __ns:=/stereo
  monsterpp ros2 --runtime openvino --precision int8 --publish-points --ros-args -r __ns:=/stereo
  monsterpp ros2 --ros-args -r __ns:=/stereo -r left/image_rect:=left/image_rect_color \\
      -r right/image_rect:=right/image_rect_color
  monsterpp ros2 --write-params params.yaml; monsterpp ros2 --ros-args --params-file params.yaml
docs: ROS 2 node"""


def add_parser(subparsers: Any) -> None:
    from monsterpp.ros2.params import add_flags

    p = subparsers.add_parser(
        "ros2", help="a live ROS 2 node: stereo images in; disparity, depth and point clouds out",
        description="A ROS 2 node named monsterpp: subscribes to left/image_rect, right/image_rect and their "
                    "camera_info, publishes disparity (stereo_msgs/DisparityImage), depth (32FC1, m) with "
                    "depth/camera_info, and optionally points2 and confidence, relative to its namespace; its "
                    "status on /diagnostics. The latest pair wins: the node never builds a backlog. Needs "
                    "rclpy: pip install 'monsterpp[ros2]', or a sourced ROS 2 installation.",
        epilog=_EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_flags(p)
    p.add_argument("--write-params", metavar="FILE",
                   help="write a params YAML of every parameter (the defaults, or the flags given) to FILE "
                        "('-': print it) and exit")
    p.add_argument("--ros-args", dest="ros_args", nargs=argparse.REMAINDER, default=[], metavar="ARGS",
                   help="everything after it goes to ROS: -r __ns:=/stereo, -r __node:=NAME, -r FROM:=TO, "
                        "-p NAME:=VALUE, --params-file FILE, --log-level LEVEL")
    p.set_defaults(func=run)


def run(args: argparse.Namespace, ctx: Context) -> int:
    """Execute ``ros2``; returns the exit status."""
    from monsterpp.ros2.params import NodeParams, flag_values, params_yaml

    flags = flag_values(args)
    if args.write_params:
        NodeParams.from_values(flags)
        text = params_yaml(values=flags)
        if args.write_params == "-":
            sys.stdout.write(text)
        else:
            from monsterpp.data.formats import atomic_write

            with atomic_write(args.write_params) as f:
                f.write(text.encode())
            print(f"monsterpp: wrote {args.write_params}")
        return 0
    from monsterpp.ros2.node import run_node

    return run_node(flags, args.ros_args, load_model=ctx.load_model)
