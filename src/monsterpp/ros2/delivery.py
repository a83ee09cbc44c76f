"""Why images do not arrive: what the node sees of each image topic's delivery (arrivals, their sizes, the
topic's publishers and their QoS), and the cause it names (:class:`DeliveryWatch`).

With Fast DDS's defaults, a best-effort image larger than its shared-memory segment (512 KiB) goes over UDP
in fragments, and an image is lost with any one of its fragments: a 640x480 rgb8 camera at 15 Hz reaches a
subscriber at 0 to 3 images a second, while the same images sent reliably, or by a publisher whose process
uses this package's Fast DDS profile, all arrive (docs: ROS 2 node, "QoS and large images"). The publisher's
configuration is what counts, so the fix is on the camera driver's side. Nothing here imports rclpy: the
node hands in what rclpy tells of a topic's publishers.
"""

from __future__ import annotations

import collections
import threading
from dataclasses import dataclass
from typing import Callable, Deque, List, Optional, Sequence, Tuple

__all__ = ["DeliveryWatch", "Publisher", "SEGMENT_BYTES"]

#: Fast DDS's default shared-memory segment: a best-effort sample larger than this is sent in UDP fragments.
SEGMENT_BYTES = 512 * 1024


@dataclass(frozen=True)
class Publisher:
    """One publisher of a topic, as the graph reports it: its ``node`` and whether it sends ``best_effort``."""

    node: str
    best_effort: bool


class DeliveryWatch:
    """The arrivals of the two image topics ``topics`` (left, right) over the last ``window`` seconds and the
    size of the latest image of each; ``publishers(topic)`` lists a topic's publishers (``None``: unknown, as
    without a ROS graph). :meth:`diagnose` names the likely cause of images that arrive irregularly or not at
    all, or says nothing."""

    def __init__(self, topics: Sequence[str], window: float,
                 publishers: Optional[Callable[[str], Optional[List[Publisher]]]] = None) -> None:
        self.topics, self.window, self.publishers = tuple(topics), float(window), publishers
        self._arrivals: List[Deque[float]] = [collections.deque(), collections.deque()]
        self._sizes: List[Optional[int]] = [None, None]
        self._lock = threading.Lock()

    def image(self, side: int, size: Optional[int], now: float) -> None:
        """An image of ``size`` bytes (its data) arrived on side ``side`` at ``now`` (monotonic s)."""
        with self._lock:
            q = self._arrivals[side]
            q.append(now)
            while q and now - q[0] > self.window:
                q.popleft()
            if size is not None:
                self._sizes[side] = int(size)

    def counts(self, now: float) -> Tuple[int, int]:
        """Images per side in the last ``window`` seconds."""
        with self._lock:
            for q in self._arrivals:
                while q and now - q[0] > self.window:
                    q.popleft()
            return len(self._arrivals[0]), len(self._arrivals[1])

    def _irregular(self, side: int) -> bool:
        """Whether the gaps between one side's arrivals are far from even (one lost image in four, or worse)."""
        with self._lock:
            times = list(self._arrivals[side])
        gaps = sorted(b - a for a, b in zip(times, times[1:]))
        return len(gaps) >= 3 and gaps[-1] > 4 * gaps[len(gaps) // 2]

    def diagnose(self, now: float) -> Optional[Tuple[str, str]]:
        """``(key, message)`` when one topic's images arrive far fewer or far less evenly than the other's (or
        both irregularly) and its publisher sends large images best effort; else ``None``. The size is the
        topic's own latest image's, or the other camera's where none of its own came."""
        if self.publishers is None:
            return None
        counts = self.counts(now)
        with self._lock:
            sizes = list(self._sizes)
        for side in (0, 1):
            other = 1 - side
            short = counts[other] >= 3 and counts[side] < counts[other] / 2
            if not (short or self._irregular(side)):
                continue
            size = sizes[side] if sizes[side] is not None else sizes[other]
            pubs = self.publishers(self.topics[side]) or []
            best_effort = [p for p in pubs if p.best_effort]
            if size is None or size <= SEGMENT_BYTES or not best_effort:
                continue
            return f"{self.topics[side]}:dds", self.message(side, counts, size, best_effort)
        return None

    def message(self, side: int, counts: Tuple[int, int], size: int, publishers: Sequence[Publisher]) -> str:
        from monsterpp.ros2 import DDS_PROFILE

        topic, other = self.topics[side], self.topics[1 - side]
        who = ", ".join(sorted({p.node for p in publishers if p.node})) or "its publisher"
        return (f"{topic}: {counts[side]} images in the last {self.window:g} s against {counts[1 - side]} on {other}: "
                f"{who} sends best effort and its images are {size / 1e6:.1f} MB, larger than Fast DDS's default "
                f"{SEGMENT_BYTES // 1024} KiB shared-memory segment, so they go over UDP in fragments and an image "
                f"is lost with any one of them. Give the camera driver's process this package's Fast DDS profile "
                f"(FASTDDS_DEFAULT_PROFILES_FILE={DDS_PROFILE} before its command), or publish reliable and run "
                f"this node with -p qos:=reliable (docs: ROS 2 node, QoS and large images)")
