"""Real DDS in the tests: a domain of its own per test, the node as a subprocess, and a peer in the test
process that publishes stereo pairs (the bags' own messages, serialised by rosbags) and collects the node's
outputs.

Every process of a test gets ``ROS_DOMAIN_ID`` (unique in the run), ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``
(no traffic off this machine), the package's Fast DDS profile and a log folder in the test's own folder.
"""

from __future__ import annotations

import itertools
import os
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any, Callable, Dict, List, Optional, Sequence, Tuple

import numpy as np

from monsterpp.io.ros.messages import header_stamp as stamp_of  # noqa: F401  (the tests' name for it)
from monsterpp.testing.bags import camera_info_message, image_message

_COUNTER = itertools.count()
FX, B, DOFFS = 60.0, 0.12, 0.0


def domain_id() -> int:
    """A ROS domain id (1..100) no other test of this run uses: the xdist worker's range of 40, then a counter,
    from an offset that depends on the run (the parent process of the workers), so that runs side by side on
    one machine are unlikely to meet."""
    worker = os.environ.get("PYTEST_XDIST_WORKER", "gw0")
    index = int(worker[2:]) if worker[2:].isdigit() else 0
    run = os.getppid() if "PYTEST_XDIST_WORKER" in os.environ else os.getpid()
    return 1 + (run * 7 + index * 40 + next(_COUNTER)) % 100


def ros_env(domain: int, folder: Path) -> Dict[str, str]:
    """The environment of a test's ROS processes (module docstring)."""
    from monsterpp.ros2 import DDS_PROFILE

    env = dict(os.environ)
    for k in ("ROS_LOCALHOST_ONLY", "RMW_IMPLEMENTATION", "ROS_STATIC_PEERS"):
        env.pop(k, None)
    log = folder / "ros-log"
    log.mkdir(parents=True, exist_ok=True)
    env.update(ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", ROS_LOG_DIR=str(log),
               FASTDDS_DEFAULT_PROFILES_FILE=DDS_PROFILE, PYTHONUNBUFFERED="1")
    return env


#: Every process started, so that a fixture kills what a failing test left running (:func:`kill_all`).
RUNNING: List["NodeProcess"] = []


class NodeProcess:
    """``monsterpp ARGS`` as a subprocess (stderr and stdout into a file of the test's folder)."""

    def __init__(self, args: Sequence[str], env: Dict[str, str], folder: Path, name: str = "node") -> None:
        self.log_path = folder / f"{name}.log"
        self._log = open(self.log_path, "wb")
        self.proc = subprocess.Popen([sys.executable, "-m", "monsterpp", *args], env=env, stdout=self._log,
                                     stderr=subprocess.STDOUT)
        RUNNING.append(self)

    @property
    def log(self) -> str:
        return self.log_path.read_text(errors="replace")

    def wait_log(self, text: str, timeout: float = 60.0) -> str:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            log = self.log
            if text in log:
                return log
            if self.proc.poll() is not None:
                raise AssertionError(f"the process ended ({self.proc.returncode}) before {text!r}:\n{log}")
            time.sleep(0.05)
        raise AssertionError(f"no {text!r} within {timeout} s:\n{self.log}")

    def stop(self, sig: int, timeout: float = 30.0) -> int:
        self.proc.send_signal(sig)
        try:
            return self.proc.wait(timeout)
        finally:
            self.close()

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(10)
        self._log.close()
        if self in RUNNING:
            RUNNING.remove(self)


def kill_all() -> None:
    """Close every process a test started and left running."""
    for p in list(RUNNING):
        p.close()


class Peer:
    """The test's side of the DDS link: publishers of the node's inputs under ``ns`` and subscribers of its
    outputs, in a context of its own with an executor thread. ``outputs[topic]`` lists the received messages."""

    def __init__(self, domain: int, folder: Path, ns: str = "/stereo", *, image: str = "image_rect",
                 compressed: bool = False, outputs: Sequence[str] = ("disparity", "depth", "depth/camera_info"),
                 qos: str = "reliable") -> None:
        # Fast DDS and rcl read these when the context starts; restored by close().
        wanted = {k: v for k, v in ros_env(domain, folder).items() if k.startswith(("ROS_", "FASTDDS_"))}
        self._saved = {k: os.environ.get(k) for k in wanted}
        os.environ.update(wanted)
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import QoSProfile, ReliabilityPolicy

        from monsterpp.ros2.publish import message_class

        self.rclpy, self.ns = rclpy, ns
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain)
        self.node = rclpy.create_node("peer", context=self.context)
        pub_qos = QoSProfile(depth=10) if qos == "reliable" else QoSProfile(depth=5,
                                                                            reliability=ReliabilityPolicy.BEST_EFFORT)
        kind = "sensor_msgs/msg/CompressedImage" if compressed else "sensor_msgs/msg/Image"
        suffix = "/compressed" if compressed else ""
        self.pubs = {
            "left": self.node.create_publisher(message_class(kind), f"{ns}/left/{image}{suffix}", pub_qos),
            "right": self.node.create_publisher(message_class(kind), f"{ns}/right/{image}{suffix}", pub_qos),
            "left_info": self.node.create_publisher(message_class("sensor_msgs/msg/CameraInfo"),
                                                    f"{ns}/left/camera_info", pub_qos),
            "right_info": self.node.create_publisher(message_class("sensor_msgs/msg/CameraInfo"),
                                                     f"{ns}/right/camera_info", pub_qos)}
        self.outputs: Dict[str, List[Any]] = {t: [] for t in outputs}
        self.arrivals: Dict[str, List[float]] = {}  # when each output came (monotonic s)
        self.cond = threading.Condition()
        types = {"disparity": "stereo_msgs/msg/DisparityImage", "depth": "sensor_msgs/msg/Image",
                 "depth/camera_info": "sensor_msgs/msg/CameraInfo", "confidence": "sensor_msgs/msg/Image",
                 "points2": "sensor_msgs/msg/PointCloud2", "/diagnostics": "diagnostic_msgs/msg/DiagnosticArray"}
        self.subs = {}
        for t in outputs:
            name = t if t.startswith("/") else f"{ns}/{t}"
            self.subs[t] = self.node.create_subscription(message_class(types[t]), name,
                                                         lambda m, t=t: self._got(t, m), QoSProfile(depth=50))
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _spin(self) -> None:
        try:
            self.executor.spin()
        except Exception:
            pass

    def _got(self, topic: str, msg: Any) -> None:
        with self.cond:
            self.outputs[topic].append(msg)
            self.arrivals.setdefault(topic, []).append(time.monotonic())
            self.cond.notify_all()

    def wait_subscribed(self, timeout: float = 60.0, keys: Sequence[str] = ("left", "right")) -> None:
        """Until the node subscribed to the image topics (and, discovery being symmetric, we see its outputs)."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if all(self.pubs[k].get_subscription_count() for k in keys):
                self.wait_matched(max(1.0, deadline - time.monotonic()))
                return
            time.sleep(0.02)
        raise AssertionError(f"the node did not subscribe to {self.ns}'s images within {timeout} s")

    def wait_matched(self, timeout: float = 60.0) -> None:
        """Until the node publishes every output topic to us (then a moment more: discovery runs both ways)."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if all(sub.get_publisher_count() for sub in self.subs.values()):
                time.sleep(0.3)
                return
            time.sleep(0.02)
        missing = [t for t, sub in self.subs.items() if not sub.get_publisher_count()]
        raise AssertionError(f"no publisher of {', '.join(missing)} within {timeout} s")

    def publish_until(self, publish: Callable[[], None], topic: str, count: int, timeout: float = 120.0,
                      every: float = 2.0, where: Optional[Callable[[], str]] = None) -> None:
        """``publish()`` again every ``every`` s until ``topic`` has ``count`` messages: the first message after
        discovery may be lost (the node's side may not know this publisher yet); a copy with the same stamp is
        dropped by the node once the pair was made."""
        deadline = time.monotonic() + timeout
        while True:
            publish()
            try:
                self.wait_for(topic, count, timeout=min(every, max(0.1, deadline - time.monotonic())))
                return
            except AssertionError:
                if time.monotonic() >= deadline:
                    raise AssertionError(f"no {topic} after {timeout} s of publishing"
                                         + (f"\n{where()}" if where else "")) from None

    def wait_for(self, topic: str, count: int, timeout: float = 60.0,
                 where: Optional[Callable[[], str]] = None,
                 until: Optional[Callable[[List[Any]], bool]] = None) -> None:
        """Wait for ``count`` messages on ``topic`` and, with ``until``, for ``until(messages)`` to hold too
        (a count alone cannot tell which messages came: the first may be lost, or be the one that came)."""
        deadline = time.monotonic() + timeout
        with self.cond:
            while len(self.outputs[topic]) < count or (until is not None and not until(self.outputs[topic])):
                left = deadline - time.monotonic()
                if left <= 0:
                    raise AssertionError(f"{len(self.outputs[topic])} of {count} {topic} messages within {timeout} s"
                                         + (f"\n{where()}" if where else ""))
                self.cond.wait(min(left, 0.5))

    def publish(self, key: str, msgtype: str, msg: Any) -> None:
        """A rosbags message (the bag tests' builders), serialised as CDR."""
        from monsterpp.testing.bags import typestore

        self.pubs[key].publish(typestore("ros2").serialize_cdr(msg, msgtype).tobytes())

    def pair_messages(self, left: np.ndarray, right: np.ndarray, stamp: int, *, encoding: str = "rgb8",
                      right_stamp: Optional[int] = None, info: bool = True, tx: Optional[float] = None,
                      right_encoding: Optional[str] = None) -> List[Tuple[str, str, Any]]:
        """``[(publisher, msgtype, rosbags message)]`` of a stereo pair at ``stamp`` (the right at
        ``right_stamp``), with both camera_info unless ``info`` is false; ``tx``: the right P's Tx (default
        -FX B)."""
        h, w = left.shape[:2]
        out = []
        if info:
            for key, t in (("left_info", 0.0), ("right_info", -FX * B if tx is None else tx)):
                out.append((key, *camera_info_message("ros2", stamp, "cam", w, h, fx=FX, cx=(w - 1) / 2,
                                                       cy=(h - 1) / 2, tx=t)))
        out.append(("left", *image_message("ros2", stamp, "cam", left, encoding)))
        out.append(("right", *image_message("ros2", stamp if right_stamp is None else right_stamp, "cam", right,
                                            right_encoding or encoding)))
        return out

    def publish_pair(self, left: np.ndarray, right: np.ndarray, stamp: int, **kw: Any) -> None:
        """:meth:`pair_messages`, published."""
        for key, msgtype, msg in self.pair_messages(left, right, stamp, **kw):
            self.publish(key, msgtype, msg)

    def serialized_pair(self, left: np.ndarray, right: np.ndarray) -> List[Tuple[str, bytearray]]:
        """A pair's four messages serialised once, for :meth:`publish_serialized` (a fast camera)."""
        from monsterpp.testing.bags import typestore

        ts = typestore("ros2")
        return [(key, bytearray(ts.serialize_cdr(msg, msgtype).tobytes()))
                for key, msgtype, msg in self.pair_messages(left, right, 0)]

    def publish_serialized(self, msgs: List[Tuple[str, bytearray]], stamp: int) -> None:
        """:meth:`serialized_pair`'s messages stamped ``stamp`` (CDR: the 8 bytes after the 4-byte header)."""
        import struct

        for key, data in msgs:
            struct.pack_into("<iI", data, 4, stamp // 1_000_000_000, stamp % 1_000_000_000)
            self.pubs[key].publish(bytes(data))

    def close(self) -> None:
        self.executor.shutdown(timeout_sec=5)
        self.node.destroy_node()
        self.context.try_shutdown()
        for k, v in self._saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def image32(msg: Any) -> np.ndarray:
    assert msg.encoding == "32FC1" and msg.step == 4 * msg.width
    return np.frombuffer(bytes(msg.data), dtype="<f4").reshape(msg.height, msg.width)


def frames_bag(path: Path, frames: Sequence[Tuple[np.ndarray, np.ndarray]], start: int, period: int) -> Path:
    """A ROS 2 bag of ``frames`` stamped ``start``, ``start + period``, ... with the geometry the peer's
    camera_info gives (``/stereo/left/image_raw``, ...), for ``predict --bag`` on the same frames."""
    from monsterpp.testing.bags import stereo_sequence_bag

    h, w = frames[0][0].shape[:2]
    stereo_sequence_bag(str(path), "ros2-sqlite3", frames=frames, fx=FX, baseline=B, cx=(w - 1) / 2, cy=(h - 1) / 2,
                        doffs=0.0, start_ns=start, period_ns=period, prefix="/stereo")
    return path
