"""What the node and the replayer share: an rclpy node in a context of its own (:func:`ros_node`) and
SIGINT / SIGTERM as a request to stop (:func:`stop_on_signals`)."""

from __future__ import annotations

import contextlib
import signal
import threading
from typing import Any, Callable, Iterator, List, Sequence, Tuple

from monsterpp.core.errors import InputError
from monsterpp.ros2 import rclpy_module, use_dds_profile

__all__ = ["ros_node", "stop_on_signals"]


@contextlib.contextmanager
def ros_node(name: str, ros_args: Sequence[str] = (), **node_kw: Any) -> Iterator[Tuple[Any, Any]]:
    """``(node, context)``: an rclpy context initialised with ``ros_args`` (what follows ``--ros-args``:
    remapping, parameters, log level) and a node ``name`` in it (``node_kw`` go to ``rclpy.node.Node``);
    both are shut down after the block. rclpy installs no signal handlers (:func:`stop_on_signals` does)."""
    rclpy = rclpy_module()
    use_dds_profile()
    from rclpy.node import Node

    from monsterpp.ros2.shm import reclaim_stale_segments

    reclaimed = reclaim_stale_segments() if _fast_dds() else (0, 0)
    from rclpy.signals import SignalHandlerOptions

    context = rclpy.Context()
    args = ["monsterpp", "--ros-args", *ros_args] if ros_args else ["monsterpp"]
    try:
        rclpy.init(args=args, context=context, signal_handler_options=SignalHandlerOptions.NO)
    except Exception as e:  # rcl's argument parser: an RCLError with the reason
        raise InputError(f"--ros-args {' '.join(ros_args)}: {' '.join(str(e).split())}") from None
    node = None
    try:
        node = Node(name, context=context, **node_kw)
        if reclaimed[0]:
            node.get_logger().info(f"removed {reclaimed[0]} stale Fast DDS shared-memory segment"
                                   f"{'s' if reclaimed[0] > 1 else ''} ({reclaimed[1] / 1e6:.0f} MB of RAM) that "
                                   "processes left behind when they ended without closing them")
        yield node, context
    finally:
        if node is not None:
            node.destroy_node()
        context.try_shutdown()


def _fast_dds() -> bool:
    import os

    return os.environ.get("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp") in ("rmw_fastrtps_cpp", "rmw_fastrtps_dynamic_cpp")


@contextlib.contextmanager
def stop_on_signals(stop: Callable[[], None], log: Callable[[str], None]) -> Iterator[None]:
    """SIGINT and SIGTERM call ``stop`` (the caller ends after the work in progress); a second signal raises
    KeyboardInterrupt. Outside the main thread the signals keep their handlers."""
    got: List[int] = []

    def handler(signum: int, frame: Any) -> None:
        if got:
            raise KeyboardInterrupt
        got.append(signum)
        log(f"{signal.Signals(signum).name}: stopping")
        stop()

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for s, h in previous.items():
            signal.signal(s, h)
