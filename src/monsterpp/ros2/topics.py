"""The node's source: stereo pairs of two image topics and their ``camera_info``, as messages arrive
(:class:`TopicFrames`, a live source of :mod:`monsterpp.stream`).

* **Pairing.** Each image is paired with the image of the other camera whose header stamp is equal, or
  nearest within ``tolerance`` seconds, among those received and not yet paired. Images older than the
  newest pair can no longer be used and are dropped.
* **The latest pair wins.** One pair waits for the network; a newer pair replaces it, and the one replaced
  counts as skipped. So the node never builds a backlog: its outputs are as fresh as the network allows.
* **Geometry.** From the latest ``camera_info`` of each camera (computed again only when they change):
  the rectified geometry of ``P`` (``image_rect`` topics), or the raw cameras to rectify (``raw``,
  ``image_raw``), unless the options give one (``calib``, ``focal`` and ``baseline``). Until both have come
  the source waits and says so once.
* **Bad input** (an unknown encoding, a size that disagrees, a ``camera_info`` without a baseline, a right
  image that never matches): a warning naming the topic and the problem (rate limited by the caller's
  ``warn``), the pair is rejected, and the source goes on.

The callbacks :meth:`TopicFrames.image` and :meth:`TopicFrames.camera_info` only store and pair messages
(the executor's thread); decoding happens in the consumer, on the pair it takes. Nothing here imports rclpy.
"""

from __future__ import annotations

import collections
import threading
import time
from dataclasses import dataclass
from typing import Any, Callable, Deque, Iterator, List, Optional, Tuple

import numpy as np

from monsterpp.core.errors import InputError
from monsterpp.io.formats import FormatError
from monsterpp.io.ros.bags import stamp_text
from monsterpp.ros2.delivery import DeliveryWatch, Publisher
from monsterpp.io.ros.messages import CameraInfo, calibration_from_camera_info, decode_image, header_stamp
from monsterpp.stream.frames import StereoFrame
from monsterpp.stream.options import ExtraOptions, Geometry, SourceGeometry, resolve_geometry

__all__ = ["TopicNames", "TopicFrames", "PendingPair"]

#: Stamps this far (ns) behind the newest pair are a restart of the stream, not late images.
_JUMP_BACK = 1_000_000_000


@dataclass(frozen=True)
class TopicNames:
    """The four input topics (relative to the node's namespace unless absolute)."""

    left_image: str = "left/image_rect"
    right_image: str = "right/image_rect"
    left_info: str = "left/camera_info"
    right_info: str = "right/camera_info"

    @classmethod
    def of(cls, *, rectify: bool = False, compressed: bool = False) -> "TopicNames":
        """``stereo_image_proc``'s names: ``left/image_rect`` (``image_raw`` with ``rectify``), with
        ``/compressed`` for ``CompressedImage``; ``left/camera_info`` and ``right/camera_info``."""
        image = ("image_raw" if rectify else "image_rect") + ("/compressed" if compressed else "")
        return cls(f"left/{image}", f"right/{image}")

    def image(self, side: int) -> str:
        return self.right_image if side else self.left_image

    def info(self, side: int) -> str:
        return self.right_info if side else self.left_info


@dataclass
class PendingPair:
    """A matched pair's messages, the left ``stamp`` (ns), and when (monotonic s) it was complete
    (``arrival``) and taken by the consumer (``taken``): a frame's ``item``."""

    left: Any
    right: Any
    stamp: int
    arrival: float
    taken: float = 0.0


def _info_key(info: CameraInfo) -> Tuple[Any, ...]:
    return (info.width, info.height, info.distortion_model, info.D.tobytes(), info.K.tobytes(), info.R.tobytes(),
            info.P.tobytes())


class TopicFrames:
    """Pairs of the topics ``names`` as a live source (module docstring).

    ``options``: the stream's (:class:`~monsterpp.stream.options.ExtraOptions`; a geometry given there
    replaces ``camera_info``); ``raw``: the images are unrectified (rectify with the ``camera_info``'s raw
    cameras); ``tolerance``: seconds between the stamps of a pair (0: equal). ``warn(key, message)``: a
    problem with the input (``key`` names the topic and the kind, for rate limiting); ``say(message)``: what
    the source waits for, said once; ``on_size(height, width)``: called, in the consumer, when the image size
    is first known (from ``camera_info`` or a pair) and when it changes, before a pair of that size is
    yielded: the node prepares its predictor there. ``status``: a :class:`~monsterpp.ros2.status.NodeStatus`
    to count in. ``keep``: unpaired images kept per camera; ``quiet``: seconds without a pair before a warning
    says why. ``publishers(topic)``: the topic's publishers as the ROS graph lists them
    (:class:`~monsterpp.ros2.delivery.Publisher`; ``None``: unknown), from which the warnings tell a topic
    without a publisher (a name to remap) from one whose images are lost on the way
    (:class:`~monsterpp.ros2.delivery.DeliveryWatch`)."""

    live = True
    geometry = None  # each frame carries its own (frame.geometry), from the camera_info of its time

    def __init__(self, names: TopicNames = TopicNames(), *, options: ExtraOptions = ExtraOptions(), raw: bool = False,
                 tolerance: float = 0.0, warn: Optional[Callable[[str, str], Any]] = None,
                 say: Optional[Callable[[str], Any]] = None, on_size: Optional[Callable[[int, int], Any]] = None,
                 status: Any = None, keep: int = 8, quiet: float = 5.0,
                 publishers: Optional[Callable[[str], Optional[List[Publisher]]]] = None,
                 clock: Callable[[], float] = time.monotonic) -> None:
        if not (np.isfinite(tolerance) and tolerance >= 0):
            raise InputError(f"`sync_tolerance` must be a number of seconds >= 0, got {tolerance}")
        self.names, self.options, self.raw, self.tolerance = names, options, bool(raw), float(tolerance)
        self._tol = int(round(self.tolerance * 1e9))
        self.warn = warn or (lambda key, message: None)
        self.say = say or (lambda message: None)
        self.on_size, self.status, self.quiet, self.clock = on_size, status, float(quiet), clock
        self.explicit: Optional[Geometry] = (resolve_geometry(options, None, needed=True)
                                             if options.explicit_geometry else None)
        self._cond = threading.Condition()
        self._stop = threading.Event()
        self._recent: List[Deque[Tuple[int, Any, float]]] = [collections.deque(), collections.deque()]
        self._keep = max(1, int(keep))
        self._infos: List[Optional[CameraInfo]] = [None, None]
        self._pending: Optional[PendingPair] = None
        self._paired_stamp = -1
        self._last_pair: Optional[float] = None  # when the last pair was made (monotonic s)
        self._first_image: Optional[float] = None
        self._seen: List[Optional[Tuple[int, float]]] = [None, None]  # (stamp, arrival) of each camera's last image
        self._geometry_key: Any = None
        self._geometry: Optional[Geometry] = None
        self._geometry_error: Optional[str] = None
        self._said: set = set()
        self._size: Optional[Tuple[int, int]] = None  # (width, height) prepared for
        self.publishers = publishers
        self.delivery = DeliveryWatch((names.left_image, names.right_image), max(self.quiet, 2.0), publishers)
        self._checked = clock()  # when the delivery was last looked at
        self.received = [0, 0]
        self.unmatched = [0, 0]
        self.paired = self.skipped = self.rejected = self.delivered = 0

    # ------------------------------------------------------------------------------ callbacks
    def image(self, side: int, msg: Any) -> None:
        """An image of camera ``side`` (0 left, 1 right) arrived (the executor's callback: nothing a message holds
        may raise out of it, or the executor would stop)."""
        try:
            self._image(side, msg)
        except Exception as e:
            self.rejected += 1
            self._count("rejected")
            self.warn(f"{self.names.image(side)}:message:{type(e).__name__}", f"{self.names.image(side)}: an image "
                      f"that cannot be read: {type(e).__name__}: {' '.join(str(e).split())}")

    def _image(self, side: int, msg: Any) -> None:
        stamp, now = header_stamp(msg), self.clock()
        went_back = 0
        if self.status is not None and self._first_image is None:
            self.status.image_in()
        data = getattr(msg, "data", None)
        self.delivery.image(side, None if data is None else len(data), now)
        with self._cond:
            self.received[side] += 1
            self._seen[side] = (stamp, now)
            if self._first_image is None:
                self._first_image = now
            if stamp <= self._paired_stamp - _JUMP_BACK:  # a camera restarted, a recording replayed again
                went_back = self._paired_stamp - stamp
                self._paired_stamp = -1
                for q in self._recent:
                    q.clear()
            elif stamp <= self._paired_stamp:  # older than the newest pair
                self.unmatched[side] += 1
                return
            self._pair(side, stamp, msg, now)
        if went_back:
            self.say(f"{self.names.image(side)}: the stamps went back by {went_back / 1e9:.3f} s (a camera "
                     "restarted, or a recording replayed again); pairing starts over")

    def _pair(self, side: int, stamp: int, msg: Any, now: float) -> None:
        """Pair the image with the other camera's, or keep it (module docstring); called under the lock."""
        others = self._recent[1 - side]
        best = None
        for k, (s, _, _) in enumerate(others):
            d = abs(s - stamp)
            if d <= self._tol and (best is None or d < best[0]):
                best = (d, k)
        if best is None:
            own = self._recent[side]
            if len(own) >= self._keep:
                own.popleft()
                self.unmatched[side] += 1
            own.append((stamp, msg, now))
            return
        other_stamp, other_msg, _ = others[best[1]]
        for _ in range(best[1] + 1):  # the partner, and the older images of its camera
            others.popleft()
        self.unmatched[1 - side] += best[1]
        own = self._recent[side]
        newest = max(stamp, other_stamp)
        while own and own[0][0] <= newest:
            own.popleft()
            self.unmatched[side] += 1
        left, right = (msg, other_msg) if side == 0 else (other_msg, msg)
        self._paired_stamp = newest
        self._last_pair = now
        self.paired += 1
        if self._pending is not None:
            self.skipped += 1
            self._count("skipped")
        self._pending = PendingPair(left, right, header_stamp(left), now)
        if self.status is not None:
            self.status.pair_in()
        self._cond.notify_all()

    def camera_info(self, side: int, msg: Any) -> None:
        """A ``camera_info`` of camera ``side`` arrived (the executor's callback)."""
        topic = self.names.info(side)
        try:
            info = CameraInfo.from_message(msg, topic)
        except Exception as e:  # FormatError, or a message whose fields cannot even be read
            self.warn(f"{topic}:message:{str(e)[:120]}", str(e))
            return
        with self._cond:
            self._infos[side] = info
            self._cond.notify_all()

    def stop(self) -> None:
        """End the iteration after the pair in progress (safe from a signal handler)."""
        self._stop.set()
        with self._cond:
            self._cond.notify_all()

    # ------------------------------------------------------------------------------ the consumer
    def __iter__(self) -> Iterator[StereoFrame]:
        while not self._stop.is_set():
            with self._cond:
                if self._pending is None:
                    self._cond.wait(0.5)
                pair, self._pending = self._pending, None
                infos = tuple(self._infos)
            if self._stop.is_set():
                return
            try:
                self._check_delivery()
                if pair is None:
                    self._idle(infos)
                    continue
                pair.taken = self.clock()
                frame = self._frame(pair, infos)
            except Exception as e:  # no message may end the source: a bug in its handling is a rejected pair
                frame = self._reject(f"source:{type(e).__name__}", f"a pair could not be taken: "
                                     f"{type(e).__name__}: {' '.join(str(e).split())}")
            if frame is not None:
                self.delivered += 1
                yield frame

    def _count(self, what: str) -> None:
        if self.status is not None:
            self.status.count(what)

    def _say_once(self, key: str, message: str) -> None:
        if key not in self._said:
            self._said.add(key)
            self.say(message)

    def set_size(self, width: int, height: int, why: str) -> None:
        """The images are ``width`` x ``height`` from now on (``why``, for the log): ``on_size`` prepares for it."""
        if self._size == (width, height):
            return
        if self._size is not None:
            self.say(f"{self.names.left_image}: the image size changed from {self._size[0]}x{self._size[1]} to "
                     f"{width}x{height} ({why}); preparing the network for it")
        self._size = (width, height)
        if self.on_size is not None:
            self.on_size(height, width)

    def _check_delivery(self) -> None:
        """Every second or so, whether images are lost on the way (:class:`DeliveryWatch`): said, and on the
        node's status until it stops."""
        now = self.clock()
        if now - self._checked < 1.0:
            return
        self._checked = now
        found = self.delivery.diagnose(now)
        if found is not None:
            self.warn(*found)
            if self.status is not None:
                self.status.note(found[1])

    def _idle(self, infos: Tuple[Optional[CameraInfo], ...]) -> None:
        """No pair came: prepare for the camera_info's size, and say why nothing pairs."""
        left = infos[0]
        if self._size is None and left is not None and left.width and left.height and self.explicit is None:
            self.set_size(left.width, left.height, "camera_info")
        now = self.clock()
        since = self._last_pair if self._last_pair is not None else self._first_image
        if since is None:
            self._say_once("images", f"waiting for images on {self.names.left_image} and {self.names.right_image}")
            return
        if now - since < self.quiet:
            return
        seen = [s is not None and now - s[1] < self.quiet for s in self._seen]
        l_topic, r_topic = self.names.left_image, self.names.right_image
        lost = self.delivery.diagnose(now)
        if lost is not None:  # images lost on the way, said by _check_delivery: not a name or a clock to fix
            return
        if seen[0] != seen[1]:
            have, lack = (l_topic, r_topic) if seen[0] else (r_topic, l_topic)
            pubs = None if self.publishers is None else self.publishers(lack)
            got = self.received[0 if seen[0] else 1]
            if pubs:
                qos = ", ".join(sorted({"best effort" if p.best_effort else "reliable" for p in pubs}))
                self.warn(f"{lack}:silent", f"{lack}: no images (in the last {self.quiet:g} s) while {have} has {got}, "
                                            f"though {len(pubs)} publisher{'s' if len(pubs) > 1 else ''} ({qos}) "
                                            "are on it: is the camera driver sending, and does this node's qos "
                                            "parameter match its QoS (a reliable subscription hears no best-effort "
                                            "publisher)?")
            else:
                self.warn(f"{lack}:none", f"{lack}: no images (in the last {self.quiet:g} s) while {have} has "
                                          f"{got}; is the topic's name right (remap it with --ros-args -r)?")
        elif seen[0] and seen[1]:
            gap = abs(self._seen[0][0] - self._seen[1][0]) / 1e9  # type: ignore[index]
            self.warn(f"{r_topic}:match", f"{r_topic}: no image matches the stamps of {l_topic} (the latest are "
                                          f"{gap:.3f} s apart; sync_tolerance is {self.tolerance:g} s): are the "
                                          "cameras synchronised? Set sync_tolerance to pair the nearest stamps")

    def _geometry_of(self, infos: Tuple[Optional[CameraInfo], ...]) -> Optional[Geometry]:
        """The geometry of the latest camera_info (module docstring), or ``None`` (said or warned)."""
        if self.explicit is not None:
            return self.explicit
        left, right = infos
        if left is None or right is None:
            missing = " and ".join(self.names.info(k) for k in (0, 1) if infos[k] is None)
            if self.status is not None:
                self.status.set_waiting(f"waiting for camera_info on {missing}")
            self._say_once("info", f"waiting for camera_info on {missing} (images are arriving; or give the "
                                   "focal and baseline parameters, or calib)")
            return None
        key = (_info_key(left), _info_key(right))
        if key != self._geometry_key:
            self._geometry_key = key
            try:
                calib = calibration_from_camera_info(left, right, raw=self.raw)
                source = SourceGeometry(calib, owner="the", what=f"{left.topic} + {right.topic}")
                self._geometry, self._geometry_error = resolve_geometry(self.options, source, needed=True), None
            except (FormatError, InputError, ValueError, ArithmeticError) as e:  # numpy's LinAlgError is a ValueError
                self._geometry, self._geometry_error = None, str(e)
        if self._geometry is None:
            if self.status is not None:
                self.status.set_waiting(f"no usable camera_info: {self._geometry_error}")
            self.warn(f"{self.names.right_info}:calibration:{str(self._geometry_error)[:120]}",
                      f"{self._geometry_error}; waiting for a camera_info that has it (or set the focal and baseline "
                      "parameters)")
        return self._geometry

    def _frame(self, pair: PendingPair, infos: Tuple[Optional[CameraInfo], ...]) -> Optional[StereoFrame]:
        """The frame of ``pair``: decoded and checked, or ``None`` (rejected, warned)."""
        geometry = self._geometry_of(infos)
        if geometry is None:
            self.rejected += 1
            self._count("rejected")
            return None
        views = []
        for side, msg in ((0, pair.left), (1, pair.right)):
            topic = self.names.image(side)
            where = f"{topic} (stamp {stamp_text(header_stamp(msg))}, frame_id {msg.header.frame_id or '-'})"
            try:
                views.append(decode_image(msg, where))
            except (FormatError, MemoryError) as e:
                cause = str(e) or type(e).__name__
                cause = cause[len(where) + 2:] if cause.startswith(where + ": ") else cause
                # The key carries the cause (an encoding, a size), so that two problems of one topic are two lines.
                return self._reject(f"{topic}:decode:{cause[:120]}", f"{where}: {cause}")
        left, right = views
        size = (left.shape[1], left.shape[0])
        if right.shape != left.shape:
            r_topic = self.names.right_image
            return self._reject(f"{r_topic}:size:{right.shape[1]}x{right.shape[0]}/{size[0]}x{size[1]}",
                                f"{r_topic} is {right.shape[1]}x{right.shape[0]}, "
                                f"{self.names.left_image} {size[0]}x{size[1]}: a stereo pair has views of one size")
        info = infos[0]
        if self.explicit is None and info is not None and info.width and info.height and \
                (info.width, info.height) != size:
            return self._reject(f"{self.names.left_image}:info-size:{size[0]}x{size[1]}/{info.width}x{info.height}",
                                f"{self.names.left_image} is {size[0]}x{size[1]}, its camera_info on {info.topic} says "
                                f"{info.width}x{info.height}: are they of one camera and one resolution?")
        self.set_size(*size, why="an image of the new size")
        stamp = pair.stamp
        where = f"the pair at stamp {stamp_text(stamp)}"
        return StereoFrame(self.delivered, str(stamp), left, right, stamp=stamp,
                           frame_id=str(pair.left.header.frame_id), where=where, label=where, geometry=geometry,
                           item=pair)

    def _reject(self, key: str, message: str) -> None:
        """Count a rejected pair and warn (rate limited by ``key``: the topic and the cause)."""
        self.rejected += 1
        self._count("rejected")
        self.warn(key, message)
        return None
