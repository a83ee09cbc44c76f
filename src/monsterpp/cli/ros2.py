"""``monsterpp ros2``: the live ROS 2 node (:func:`monsterpp.ros2.node.run_node`). Every flag sets the ROS
parameter of its name (:data:`monsterpp.ros2.params.PARAMS`); ``--ros-args`` and what follows go to ROS
(remapping, ``-p``, ``--params-file``); ``--write-params`` writes a params YAML."""

from __future__ import annotations

import argparse
import sys
from typing import Any, Dict

from .common import Context

__all__ = ["add_parser", "run", "add_flags", "flag_values"]

_EPILOG = """examples:
  monsterpp ros2 --ros-args -r __ns:=/stereo
  monsterpp ros2 --runtime openvino --precision int8 --publish-points --ros-args -r __ns:=/stereo
  monsterpp ros2 --ros-args -r __ns:=/stereo -r left/image_rect:=left/image_rect_color \\
      -r right/image_rect:=right/image_rect_color
  monsterpp ros2 --write-params params.yaml; monsterpp ros2 --ros-args --params-file params.yaml
docs: ROS 2 node"""


def add_parser(subparsers: Any) -> None:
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
    from monsterpp.ros2.params import NodeParams, params_yaml

    flags = flag_values(args)
    if args.write_params:
        NodeParams.from_values(flags)
        text = params_yaml(values=flags)
        if args.write_params == "-":
            sys.stdout.write(text)
        else:
            from monsterpp.io.formats import atomic_write

            with atomic_write(args.write_params) as f:
                f.write(text.encode())
            print(f"monsterpp: wrote {args.write_params}")
        return 0
    from monsterpp.ros2.node import run_node

    return run_node(flags, args.ros_args, load_model=ctx.load_model)


def add_flags(parser: argparse.ArgumentParser) -> None:
    """One flag per parameter on an ``argparse`` parser (``--publish-points`` / ``--no-publish-points`` for a
    bool), each defaulting to ``None`` (not given), grouped as :data:`PARAMS`."""
    from monsterpp.ros2.params import PARAMS, yaml_value

    groups: Dict[str, Any] = {}
    for p in PARAMS:
        g = groups.get(p.group) or groups.setdefault(p.group, parser.add_argument_group(p.group))
        flag = "--" + p.name.replace("_", "-")
        help_text = f"{p.help} (parameter {p.name}, default {yaml_value(p.default)})"
        if isinstance(p.default, bool):
            g.add_argument(flag, dest=p.name, action=argparse.BooleanOptionalAction, default=None, help=help_text)
        else:
            g.add_argument(flag, dest=p.name, type=type(p.default), default=None, metavar=p.name.upper(),
                           help=help_text)


def flag_values(args: Any) -> Dict[str, Any]:
    """The parameters the flags of :func:`add_flags` set (those given)."""
    from monsterpp.ros2.params import PARAMS

    return {p.name: getattr(args, p.name) for p in PARAMS if getattr(args, p.name, None) is not None}
