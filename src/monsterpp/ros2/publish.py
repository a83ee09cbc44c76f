"""The node's sink: each result published as ``disparity``, ``depth`` with ``depth/camera_info``,
``confidence`` and ``points2`` (:class:`TopicSink`), built by the same code as ``predict --out-bag``'s
messages (:func:`monsterpp.io.ros.messages.result_messages`) with rclpy's message classes
(:func:`rclpy_messages`)."""

from __future__ import annotations

import array
import importlib
import time
from typing import Any, Callable, Dict, Optional

from monsterpp.io.ros.messages import result_messages
from monsterpp.stream.frames import FrameResult
from monsterpp.stream.sinks import Sink

__all__ = ["TopicSink", "rclpy_messages", "message_class"]


def message_class(typename: str) -> Any:
    """rclpy's class of ``typename`` (``"sensor_msgs/msg/Image"``)."""
    package, kind, name = typename.split("/")
    return getattr(importlib.import_module(f"{package}.{kind}"), name)


def _make(typename: str, **fields: Any) -> Any:
    return message_class(typename)(**fields)


def rclpy_messages() -> Any:
    """An :class:`~monsterpp.io.ros.messages.OutputMessages` that builds rclpy messages (byte arrays as
    ``array.array('B')``, which rclpy takes without a copy per element)."""
    from monsterpp.io.ros.messages import OutputMessages

    return OutputMessages(_make, buffer=lambda data: array.array("B", data))


class TopicSink(Sink):
    """Publishes each result on ``publishers`` (topic of :data:`~monsterpp.io.ros.messages.OUTPUT_TOPICS` ->
    an rclpy publisher): ``disparity`` always, ``depth`` and ``depth/camera_info`` with ``depth``,
    ``confidence`` and ``points2`` as asked; ``max_disp``: the range searched (``DisparityImage.max_disparity``).
    ``on_publish(result, times)`` hears after each frame, ``times`` in seconds: ``latency`` from the left
    image's stamp to publishing (by the wall clock the stamps are in), ``processing`` from the pair's arrival
    and ``network`` from when the stream took it (``None`` where the frame's ``item`` is not a
    :class:`~monsterpp.ros2.topics.PendingPair`)."""

    def __init__(self, publishers: Dict[str, Any], *, depth: bool = True, confidence: bool = False,
                 points: bool = False, max_disp: Optional[float] = None,
                 on_publish: Optional[Callable[[FrameResult, Dict[str, Optional[float]]], None]] = None) -> None:
        self.publishers, self.depth, self.confidence, self.points = publishers, depth, confidence, points
        self.max_disp, self.on_publish = max_disp, on_publish
        self.out = rclpy_messages()

    def write(self, result: FrameResult) -> None:
        msgs = result_messages(result, self.out, depth=self.depth, camera_info=self.depth,
                               confidence=self.confidence, points=self.points, max_disp=self.max_disp)
        for topic, _, msg in msgs:
            self.publishers[topic].publish(msg)
        if self.on_publish is not None:
            now, item = time.monotonic(), result.frame.item
            arrival, taken = getattr(item, "arrival", None), getattr(item, "taken", None)
            self.on_publish(result, {"latency": (time.time_ns() - int(result.frame.stamp or 0)) / 1e9,
                                     "processing": None if arrival is None else now - arrival,
                                     "network": None if taken is None else now - taken})
