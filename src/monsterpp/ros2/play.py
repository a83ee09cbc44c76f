"""A bag's image and ``camera_info`` topics published at the recorded rate (``monsterpp ros2-play``), so a
recording drives the node with pip alone (no ``ros2 bag play``).

:func:`play_bag` reads any bag :mod:`monsterpp.io.ros.bags` reads (ROS 1, ROS 2 sqlite3 or MCAP; ROS 1
messages are converted to their ROS 2 types) and publishes each message when its log time is due (``rate``
times the recorded speed). :func:`stereo_topics` names the outputs as the node expects them:
``NS/left/image_rect`` (``/compressed`` for a ``CompressedImage`` topic), ``NS/left/camera_info``, and the
same for the right camera. Header stamps are kept, or shifted (``restamp``: the first message is stamped
now; ``loop``: each later pass by the bag's length, so stamps keep increasing).
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass
from typing import Any, Callable, Dict, Optional, Sequence

from monsterpp.core.errors import InputError
from monsterpp.core.types import PathLike
from monsterpp.io.ros.bags import CAMERA_INFO, COMPRESSED, IMAGE
from monsterpp.io.ros.messages import header_stamp

__all__ = ["play_bag", "run_play", "stereo_topics", "playable", "PlayReport", "PLAYABLE"]

#: Seconds between seeing a subscriber and the first message.
_SETTLE = 1.0
#: The message types the replayer publishes.
PLAYABLE = (IMAGE, COMPRESSED, CAMERA_INFO)


@dataclass
class PlayReport:
    """What :func:`play_bag` did: ``messages`` published, ``passes`` over the bag, ``seconds`` from the first
    message to the last, and whether it was ``stopped`` early."""

    messages: int = 0
    passes: int = 0
    seconds: float = 0.0
    stopped: bool = False


def stereo_topics(topics: Dict[str, str], left: str, right: str, *, left_info: Optional[str] = None,
                  right_info: Optional[str] = None, namespace: str = "/stereo", image: str = "image_rect"
                  ) -> Dict[str, str]:
    """``{bag topic: published topic}`` for a stereo pair of a bag whose topics (name -> message type) are
    ``topics`` (module docstring); the camera_info topics default to ``NS/camera_info`` beside each image."""
    from monsterpp.io.ros.messages import default_info_topic

    ns = "/" + namespace.strip("/") if namespace.strip("/") else ""
    out: Dict[str, str] = {}
    for side, img, info in (("left", left, left_info), ("right", right, right_info)):
        if topics.get(img) not in (IMAGE, COMPRESSED):
            raise InputError(f"the bag has no image topic {img}; its topics: "
                             f"{', '.join(f'{t} ({m.rsplit(chr(47), 1)[-1]})' for t, m in topics.items()) or 'none'}")
        out[img] = f"{ns}/{side}/{image}" + ("/compressed" if topics[img] == COMPRESSED else "")
        info = info or default_info_topic(img)
        if topics.get(info) == CAMERA_INFO:
            out[info] = f"{ns}/{side}/camera_info"
        elif info is not None and (left_info or right_info):
            raise InputError(f"the bag has no camera_info topic {info}")
    return out


def _wait_for_subscribers(publishers: Dict[str, Any], stop: threading.Event, timeout: Optional[float],
                          log: Callable[[str], None]) -> None:
    images = {t: p for t, p in publishers.items() if not t.endswith("camera_info")}
    if all(p.get_subscription_count() for p in images.values()):
        return
    log(f"waiting for a subscriber on {', '.join(images)} (--no-wait starts at once)")
    deadline = None if timeout is None else time.monotonic() + timeout
    while not stop.is_set() and not all(p.get_subscription_count() for p in images.values()):
        if deadline is not None and time.monotonic() > deadline:
            raise InputError(f"no subscriber on {', '.join(images)} within {timeout:g} s")
        stop.wait(0.05)
    # Seeing the subscription does not mean it sees us yet (discovery runs both ways): a message sent now
    # could be lost, so give the other side a moment.
    stop.wait(_SETTLE)


def _shift(msg: Any, offset: int, ts: Any) -> Any:
    if offset:
        ns = header_stamp(msg) + offset
        msg.header.stamp = ts.types["builtin_interfaces/msg/Time"](sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)
    return msg


def play_bag(path: PathLike, node: Any, topics: Dict[str, str], *, rate: float = 1.0, loop: bool = False,
             restamp: bool = False, wait: bool = True, wait_timeout: Optional[float] = None, qos: Any = 10,
             stop: Optional[threading.Event] = None, log: Callable[[str], None] = print) -> PlayReport:
    """Publish the messages of ``topics`` (``{bag topic: published topic}``) of the bag at ``path`` on the rclpy
    ``node`` (module docstring). ``wait``: first wait until each image topic has a subscriber (at most
    ``wait_timeout`` s); ``stop``: an event that ends the replay (a signal handler sets it)."""
    from monsterpp.io.ros.bags import bag_topics, ros2_messages, typestore
    from monsterpp.ros2.publish import message_class

    if not (rate > 0):
        raise InputError(f"`rate` must be positive, got {rate}")
    known = bag_topics(path)
    for topic in topics:
        if known.get(topic) not in PLAYABLE:
            raise InputError(f"{path}: {topic} is {'not in the bag' if topic not in known else known[topic]}; the "
                             f"replayer publishes {', '.join(t.rsplit('/', 1)[-1] for t in PLAYABLE)} topics")
    stop = stop or threading.Event()
    publishers = {out: node.create_publisher(message_class(known[t]), out, qos) for t, out in topics.items()}
    if wait:
        _wait_for_subscribers(publishers, stop, wait_timeout, log)
    ts = typestore()
    report = PlayReport()
    offset, start = 0, time.monotonic()
    while not stop.is_set():
        first = last = None
        count = 0
        base = time.monotonic()
        for topic, msgtype, t, msg in ros2_messages(path, list(topics)):
            if first is None:
                first = t
                if restamp and report.passes == 0:
                    offset = time.time_ns() - header_stamp(msg)
            if stop.wait(max(0.0, base + (t - first) / 1e9 / rate - time.monotonic())):
                break
            publishers[topics[topic]].publish(ts.serialize_cdr(_shift(msg, offset, ts), msgtype).tobytes())
            report.messages += 1
            count += 1
            last = t
        report.passes += 1
        if not loop or first is None or last is None or stop.is_set():
            break
        span = last - first
        offset += span + max(1, span // max(1, count - 1))  # the next pass follows one mean interval later
    report.seconds, report.stopped = time.monotonic() - start, stop.is_set()
    return report


def playable(path: PathLike, topics: Sequence[str] = ()) -> Dict[str, str]:
    """``{topic: topic}`` for ``topics`` of the bag (default: every Image, CompressedImage and CameraInfo topic)."""
    from monsterpp.io.ros.bags import bag_topics

    known = bag_topics(path)
    chosen = list(topics) or [t for t, m in known.items() if m in PLAYABLE]
    if not chosen:
        raise InputError(f"{path} has no Image, CompressedImage or CameraInfo topic to publish")
    return {t: t for t in chosen}


def run_play(path: PathLike, topics: Dict[str, str], *, rate: float = 1.0, loop: bool = False,
             restamp: bool = False, wait: bool = True, wait_timeout: Optional[float] = None, qos: str = "reliable",
             ros_args: Sequence[str] = (), log: Callable[[str], None] = print) -> PlayReport:
    """:func:`play_bag` on a node of its own (``monsterpp_play``, renamed by ``ros_args``), until the bag ends
    or SIGINT / SIGTERM. ``qos``: ``reliable`` (keep the last 10; what ``ros2 bag play`` offers) or
    ``sensor_data`` (best effort, keep the last 5)."""
    from monsterpp.ros2.context import ros_node, stop_on_signals

    if qos not in ("reliable", "sensor_data"):
        raise InputError(f"`qos` is reliable or sensor_data, got {qos!r}")
    with ros_node("monsterpp_play", ros_args) as (node, _):
        from rclpy.qos import QoSProfile, ReliabilityPolicy

        profile = QoSProfile(depth=10) if qos == "reliable" else \
            QoSProfile(depth=5, reliability=ReliabilityPolicy.BEST_EFFORT)
        stop = threading.Event()
        with stop_on_signals(stop.set, log):
            return play_bag(path, node, topics, rate=rate, loop=loop, restamp=restamp, wait=wait,
                            wait_timeout=wait_timeout, qos=profile, stop=stop, log=log)
