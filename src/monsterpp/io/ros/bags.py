"""ROS bags in: stereo image streams, their ``camera_info`` and matched left/right pairs.

:class:`StereoBag` opens a ROS 1 ``.bag`` or a ROS 2 bag (a folder with ``metadata.yaml``, sqlite3 or MCAP
storage, compressed chunks and files included; a bare ``.mcap`` or ``.db3`` file too) with ``rosbags``
(pure Python, no ROS install; ``pip install 'monsterpp[ros]'``), imported on first use. Opening reads the
headers of the two image topics once: every problem with the topics and stamps, and a raw image stream
whose size changes, shows up before any inference, and nothing is decoded twice. What the bag declares is
checked against what it holds (a message's size against its data, the stream's against its
``camera_info``); that the two views of a pair agree is the stream's check, once per frame.

* **Images.** ``sensor_msgs/Image`` with encodings rgb8, bgr8, rgba8, bgra8, mono8, mono16 (alpha dropped,
  grey repeated into three channels, mono16 keeps its top byte as :func:`monsterpp.io.formats.read_image`
  does for 16-bit files), and ``sensor_msgs/CompressedImage`` (jpeg, png): uint8 RGB ``(H, W, 3)``.
* **Pairs** (:func:`match_stamps`): by header stamp, exactly or, with ``sync_tolerance`` seconds, each left
  frame with its nearest right frame when each is the other's nearest and they are at most the tolerance
  apart (one right frame never serves two left ones). Frames without a partner are counted.
* **Calibration** (:func:`calibration_from_camera_info`): the first ``camera_info`` of each camera (by
  default ``NS/camera_info`` beside the image topic ``NS/image...``): focal and principal point from the
  left ``P``, baseline from the right camera's ``P`` (``Tx = -fx B``), ``doffs = cx_right - cx_left``.
  Images of unrectified cameras (non-zero ``D`` or ``R`` not the identity) get the raw cameras instead
  (``K1 D1 K2 D2 R T`` of :class:`~monsterpp.io.calib.StereoCalibration`, ``R = R2^T R1``,
  ``T = -R2^T (B, 0, 0)``), which the rectification of :mod:`monsterpp.rig.rectify` takes.

Errors are :class:`~monsterpp.io.formats.FormatError` (one line naming the bag, the topic and the frame);
a missing topic lists the bag's topics. Writing bags is :mod:`monsterpp.io.ros.bag_writer`.
"""

from __future__ import annotations

import bisect
import os
from dataclasses import dataclass, field
from typing import Any, Callable, Dict, Iterator, List, Optional, Sequence, Tuple

import numpy as np

from monsterpp.core.errors import InputError, MonsterError
from monsterpp.core.types import PathLike
from monsterpp.io.calib import StereoCalibration
from monsterpp.io.formats import FormatError
from monsterpp.io.ros.messages import (IMAGE_ENCODINGS, CameraInfo, calibration_from_camera_info, decode_image,
                                       default_info_topic, header_stamp)

__all__ = ["BAG_KINDS", "IMAGE_ENCODINGS", "BagFrame", "BagPair", "CameraInfo", "StereoBag", "bag_kind",
           "match_stamps", "select_pairs", "decode_image", "calibration_from_camera_info", "default_info_topic",
           "stamp_text", "rosbags_module", "bag_topics", "ros2_messages", "typestore"]

#: What :func:`bag_kind` returns: ROS 1, ROS 2 with sqlite3 storage, ROS 2 with MCAP storage.
BAG_KINDS: Tuple[str, ...] = ("ros1", "ros2-sqlite3", "ros2-mcap")
IMAGE = "sensor_msgs/msg/Image"
COMPRESSED = "sensor_msgs/msg/CompressedImage"
CAMERA_INFO = "sensor_msgs/msg/CameraInfo"


def rosbags_module() -> Any:
    """The ``rosbags`` package, or an :class:`InputError` saying how to install it."""
    try:
        import rosbags.highlevel  # noqa: F401
        import rosbags
    except ImportError:
        raise InputError("reading and writing ROS bags needs rosbags: pip install rosbags "
                         "(or the package's extra: pip install 'monsterpp[ros]')") from None
    return rosbags


def stamp_text(stamp: int) -> str:
    """A stamp in nanoseconds as ``SEC.NANOSEC`` (how messages name frames)."""
    return f"{stamp // 1_000_000_000}.{stamp % 1_000_000_000:09d}"


def bag_kind(path: PathLike) -> str:
    """``"ros1"`` (a ``.bag`` file), ``"ros2-sqlite3"`` or ``"ros2-mcap"`` (a ROS 2 folder with
    ``metadata.yaml``, or a bare ``.db3`` / ``.mcap`` file)."""
    p = os.fspath(path)
    if not os.path.exists(p):
        raise FileNotFoundError(f"bag not found: {p}")
    if os.path.isdir(p):
        meta = os.path.join(p, "metadata.yaml")
        if not os.path.isfile(meta):
            raise FormatError(f"{p} is a folder without metadata.yaml: not a ROS 2 bag")
        with open(meta, "rb") as f:
            text = f.read().decode("utf-8", "replace")
        for line in text.splitlines():
            key, _, value = line.strip().partition(":")
            if key == "storage_identifier":
                storage = value.strip().strip("'\"")
                if storage in ("sqlite3", "mcap"):
                    return "ros2-" + storage
                raise FormatError(f"{p}: ROS 2 storage {storage!r} is not supported (sqlite3 or mcap)")
        raise FormatError(f"{p}/metadata.yaml names no storage_identifier: not a ROS 2 bag, or a truncated one")
    ext = os.path.splitext(p)[1].lower()
    kinds = {".bag": "ros1", ".db3": "ros2-sqlite3", ".mcap": "ros2-mcap"}
    if ext not in kinds:
        raise FormatError(f"{p}: not a ROS bag (a ROS 1 .bag file, a ROS 2 bag folder with metadata.yaml, "
                          "or a .mcap / .db3 file)")
    return kinds[ext]


# ------------------------------------------------------------------------------------------ frames
@dataclass(frozen=True)
class BagFrame:
    """One image message: its ``topic`` and ``number`` there (0, 1, ...), log ``time`` (ns) and ``occurrence`` among the topic's messages of
    that time (which identify it on a second pass), header ``stamp`` (ns) and ``frame_id``, and for raw
    images ``height``, ``width`` and ``encoding`` (``None`` / ``""`` for compressed ones)."""

    topic: str
    number: int
    time: int
    occurrence: int
    stamp: int
    frame_id: str
    height: Optional[int] = None
    width: Optional[int] = None
    encoding: str = ""

    def where(self) -> str:
        """``TOPIC frame N (stamp S.NS, frame_id F)``, for messages."""
        return f"{self.topic} frame {self.number} (stamp {stamp_text(self.stamp)}, frame_id {self.frame_id or '-'})"


@dataclass(frozen=True)
class BagPair:
    """A matched pair: ``index`` among the bag's matched pairs (in stamp order), ``left`` and ``right``
    frames. ``stamp`` and ``frame_id`` are the left frame's; ``name`` (the stamp in ns) names its files."""

    index: int
    left: BagFrame
    right: BagFrame

    @property
    def stamp(self) -> int:
        return self.left.stamp

    @property
    def frame_id(self) -> str:
        return self.left.frame_id

    @property
    def name(self) -> str:
        return str(self.left.stamp)


def match_stamps(left: Sequence[int], right: Sequence[int], tolerance_ns: int = 0) -> List[Tuple[int, int]]:
    """Pairs ``(i, j)`` of indices into ``left`` and ``right`` stamps (ns), in left-stamp order.

    ``tolerance_ns == 0``: equal stamps. Otherwise frame ``i`` and ``j`` pair when ``j`` is the right
    frame nearest to ``i``, ``i`` the left frame nearest to ``j`` (ties: the earlier), and they are at most
    ``tolerance_ns`` apart; so no frame is used twice and the result does not depend on the order of the
    messages in the bag."""
    if tolerance_ns < 0:
        raise InputError(f"`sync_tolerance` must be >= 0, got {tolerance_ns / 1e9:g}")
    lo = sorted(range(len(left)), key=lambda k: (left[k], k))
    ro = sorted(range(len(right)), key=lambda k: (right[k], k))
    ls = [left[k] for k in lo]
    rs = [right[k] for k in ro]

    def nearest(values: List[int], x: int) -> int:
        k = bisect.bisect_left(values, x)
        best = -1
        for c in (k - 1, k):
            if 0 <= c < len(values) and (best < 0 or abs(values[c] - x) < abs(values[best] - x)):
                best = c
        return best

    pairs = []
    for a, x in enumerate(ls):
        b = nearest(rs, x)
        if b >= 0 and abs(rs[b] - x) <= tolerance_ns and nearest(ls, rs[b]) == a:
            pairs.append((lo[a], ro[b]))
    return pairs


def select_pairs(pairs: Sequence[BagPair], start: Optional[int] = None, end: Optional[int] = None,
                 every: Optional[int] = None) -> List[BagPair]:
    """``pairs[start:end:every]``, counted in matched pairs (``end`` exclusive); errors name the option."""
    for name, value, least in (("start", start, 0), ("end", end, 1), ("every", every, 1)):
        if value is not None and value < least:
            raise InputError(f"`{name}` must be at least {least}, got {value}")
    if start is not None and end is not None and end <= start:
        raise InputError(f"`end` ({end}) must be greater than `start` ({start})")
    if start is not None and start >= len(pairs) > 0:
        raise InputError(f"`start` {start} is past the last of the {len(pairs)} matched pairs")
    return list(pairs[slice(start, end, every)])


# ------------------------------------------------------------------------------------------ the bag
class _Reader:
    """``rosbags``' AnyReader with every failure as a :class:`FormatError` naming the bag."""

    def __init__(self, path: str) -> None:
        rosbags_module()
        from pathlib import Path

        from rosbags.highlevel import AnyReader

        self.path = path
        try:
            self.reader = AnyReader([Path(path)], default_typestore=typestore())
            self.reader.open()
        except FileNotFoundError:
            raise
        except Exception as e:  # rosbags, sqlite, zstd/lz4 and struct errors of a damaged file
            raise FormatError(f"cannot read bag {path}: {_reason(e)} (a corrupt or truncated bag?)") from None

    def close(self) -> None:
        try:
            self.reader.close()
        except Exception:
            pass

    def topics(self) -> Dict[str, str]:
        return {t: (info.msgtype or "?") for t, info in sorted(self.reader.topics.items())}

    def messages(self, topics: Sequence[str], start: Optional[int] = None, stop: Optional[int] = None
                 ) -> Iterator[Tuple[str, str, int, Any]]:
        """``(topic, msgtype, log time, message)`` in log-time order."""
        conns = [c for c in self.reader.connections if c.topic in topics]
        last = "the start of the bag"
        it = self.reader.messages(connections=conns, start=start, stop=stop)
        while True:
            try:
                item = next(it, None)
                if item is None:
                    return
                conn, t, raw = item
                msg = self.reader.deserialize(raw, conn.msgtype)
            except MonsterError:
                raise
            except Exception as e:
                raise FormatError(f"cannot read bag {self.path} after {last}: {_reason(e)} "
                                  "(a corrupt or truncated bag?)") from None
            last = f"{conn.topic} at {stamp_text(t)}"
            yield conn.topic, conn.msgtype, t, msg


def bag_topics(path: PathLike) -> Dict[str, str]:
    """A bag's topics and their message types (``{"/cam/left/image_raw": "sensor_msgs/msg/Image"}``)."""
    p = os.fspath(path)
    bag_kind(p)
    reader = _Reader(p)
    try:
        return reader.topics()
    finally:
        reader.close()


def ros2_messages(path: PathLike, topics: Sequence[str]) -> Iterator[Tuple[str, str, int, Any]]:
    """The messages of ``topics`` in ``path`` (any bag kind) in log-time order, as ``(topic, msgtype, log time
    ns, message)`` with ``message`` of the ROS 2 (Humble) type: a ROS 1 message is converted field by field
    (``D`` -> ``d``, ``Header.seq`` dropped), so that :func:`typestore`'s ``serialize_cdr`` writes
    what a ROS 2 subscriber reads."""
    p = os.fspath(path)
    kind = bag_kind(p)
    ts2 = typestore()
    reader = _Reader(p)
    try:
        for topic, msgtype, t, msg in reader.messages(topics):
            yield topic, msgtype, t, (msg if kind != "ros1" else _to_ros2(msg, msgtype, ts2))
    finally:
        reader.close()


def typestore(kind: str = "ros2-sqlite3") -> Any:
    """``rosbags``' message types of a bag ``kind`` (:data:`BAG_KINDS`): ROS 1 Noetic's for ``ros1``, ROS 2
    Humble's otherwise."""
    rosbags_module()
    from rosbags.typesys import Stores, get_typestore

    if kind not in BAG_KINDS:
        raise InputError(f"unknown bag kind {kind!r}; known: {', '.join(BAG_KINDS)}")
    return get_typestore(Stores.ROS1_NOETIC if kind == "ros1" else Stores.ROS2_HUMBLE)


def _to_ros2(msg: Any, msgtype: str, ts2: Any) -> Any:
    """A ROS 1 message object as the ROS 2 type of the same name (fields matched without regard to case)."""
    import dataclasses

    cls = ts2.types[msgtype]
    have = {f.name.lower(): f.name for f in dataclasses.fields(msg) if f.name != "__msgtype__"}
    values = {}
    for f in dataclasses.fields(cls):
        if f.name == "__msgtype__":
            continue
        v = getattr(msg, have[f.name.lower()])
        if dataclasses.is_dataclass(v) and hasattr(v, "__msgtype__"):
            v = _to_ros2(v, v.__msgtype__, ts2)
        values[f.name] = v
    return cls(**values)


def _reason(e: BaseException) -> str:
    text = " ".join(str(e).split()) or type(e).__name__
    return text if len(text) < 300 else text[:297] + "..."


@dataclass
class StereoBag:
    """A stereo stream of a bag: every matched pair (in stamp order), the counts of unmatched frames and
    the calibration of the ``camera_info`` topics (module docstring). Build with :meth:`open`; read
    images with :meth:`frames`."""

    path: str
    kind: str
    left_topic: str
    right_topic: str
    pairs: List[BagPair]
    unmatched_left: int
    unmatched_right: int
    frames_left: int
    frames_right: int
    topics: Dict[str, str] = field(default_factory=dict)
    info_topics: Tuple[Optional[str], Optional[str]] = (None, None)
    calibration: Optional[StereoCalibration] = None
    calibration_error: Optional[str] = None

    @classmethod
    def open(cls, path: PathLike, left_topic: str, right_topic: str, *, left_info_topic: Optional[str] = None,
             right_info_topic: Optional[str] = None, sync_tolerance: float = 0.0) -> "StereoBag":
        """Read the headers of ``left_topic`` / ``right_topic`` and the first ``camera_info`` of each
        camera, match the pairs (``sync_tolerance`` in seconds; 0: equal stamps)."""
        p = os.fspath(path)
        kind = bag_kind(p)
        if left_topic == right_topic:
            raise InputError(f"`left_topic` and `right_topic` are both {left_topic}; give the two cameras' topics")
        if not (np.isfinite(sync_tolerance) and sync_tolerance >= 0):
            raise InputError(f"`sync_tolerance` must be a number of seconds >= 0, got {sync_tolerance}")
        reader = _Reader(p)
        try:
            topics = reader.topics()
            listing = ", ".join(f"{t} ({m.rsplit('/', 1)[-1]})" for t, m in topics.items()) or "none"
            for name, topic in (("left_topic", left_topic), ("right_topic", right_topic),
                                ("left_info_topic", left_info_topic), ("right_info_topic", right_info_topic)):
                if topic is not None and topic not in topics:
                    raise InputError(f"{p} has no topic {topic} (`{name}`); its topics: {listing}")
                want = CAMERA_INFO if "info" in name else (IMAGE, COMPRESSED)
                if topic is not None and topics[topic] not in want:
                    raise InputError(f"{topic} (`{name}`) carries {topics[topic]}, not "
                                     f"{' or '.join(want) if isinstance(want, tuple) else want}")
            infos = (left_info_topic or default_info_topic(left_topic),
                     right_info_topic or default_info_topic(right_topic))
            have_info = all(t in topics and topics[t] == CAMERA_INFO for t in infos)
            frames: Dict[str, List[BagFrame]] = {left_topic: [], right_topic: []}
            info: Dict[str, CameraInfo] = {}
            counts: Dict[Tuple[str, int], int] = {}
            read = [left_topic, right_topic] + (list(infos) if have_info else [])
            for topic, msgtype, t, msg in reader.messages(read):
                if msgtype == CAMERA_INFO:
                    if topic not in info:
                        info[topic] = CameraInfo.from_message(msg, topic)
                    continue
                k = counts.get((topic, t), 0)
                counts[(topic, t)] = k + 1
                raw = msgtype == IMAGE
                frames[topic].append(BagFrame(topic, len(frames[topic]), t, k, header_stamp(msg), str(msg.header.frame_id),
                                              int(msg.height) if raw else None, int(msg.width) if raw else None,
                                              str(msg.encoding) if raw else ""))
        finally:
            reader.close()
        for topic in (left_topic, right_topic):
            if not frames[topic]:
                raise InputError(f"{topic} in {p} holds no messages")
            _check_sizes(frames[topic])
        left, right = frames[left_topic], frames[right_topic]
        matched = match_stamps([f.stamp for f in left], [f.stamp for f in right], int(round(sync_tolerance * 1e9)))
        pairs = [BagPair(n, left[i], right[j]) for n, (i, j) in enumerate(matched)]
        calib, error = None, None
        if have_info and len(info) == 2:
            try:
                calib = calibration_from_camera_info(info[infos[0]], info[infos[1]])
            except FormatError as e:
                error = str(e)
        elif left_info_topic or right_info_topic:
            missing = [t for t in infos if t not in info]
            error = f"{', '.join(missing)} in {p} holds no camera_info messages"
        return cls(p, kind, left_topic, right_topic, pairs, len(left) - len(pairs), len(right) - len(pairs),
                   len(left), len(right), topics, infos if have_info else (None, None), calib, error)

    def frames(self, pairs: Sequence[BagPair], *, on_error: Optional[Callable[[BagPair, Exception], None]] = None
               ) -> Iterator[Tuple[BagPair, np.ndarray, np.ndarray]]:
        """Decoded ``(pair, left, right)`` uint8 RGB views of ``pairs`` (a selection of :attr:`pairs`), in
        their order; only the messages of the selection are decoded. A frame that cannot be decoded (or
        whose size is not its stream's) raises, or with ``on_error`` is reported there and its pair left out."""
        if not pairs:
            return
        want: Dict[Tuple[str, int, int], Tuple[int, int]] = {}
        for n, pair in enumerate(pairs):
            want[(pair.left.topic, pair.left.time, pair.left.occurrence)] = (n, 0)
            want[(pair.right.topic, pair.right.time, pair.right.occurrence)] = (n, 1)
        start = min(t for _, t, _ in want)
        stop = max(t for _, t, _ in want) + 1
        got: Dict[int, List[Any]] = {}
        sizes: Dict[str, Tuple[int, int]] = {}
        if self.calibration is not None and self.calibration.width and self.calibration.height:
            sizes = {t: (self.calibration.height, self.calibration.width) for t in (self.left_topic, self.right_topic)}
        counts: Dict[Tuple[str, int], int] = {}
        nxt = 0
        reader = _Reader(self.path)
        try:
            for topic, _, t, msg in reader.messages([self.left_topic, self.right_topic], start, stop):
                k = counts.get((topic, t), 0)
                counts[(topic, t)] = k + 1
                slot = want.get((topic, t, k))
                if slot is None:
                    continue
                n, side = slot
                pair = pairs[n]
                frame = pair.left if side == 0 else pair.right
                try:
                    img = decode_image(msg, frame.where())
                    expect = sizes.setdefault(topic, img.shape[:2])
                    if img.shape[:2] != expect:
                        what = "its camera_info says" if self.calibration is not None and self.calibration.width \
                            else "the stream's first frame is"
                        raise FormatError(f"{frame.where()} is {img.shape[1]}x{img.shape[0]}, {what} "
                                          f"{expect[1]}x{expect[0]} (the image size changes within the stream)")
                except FormatError as e:
                    if on_error is None:
                        raise
                    on_error(pair, e)
                    img = None
                got.setdefault(n, [None, None, False, False])
                got[n][side] = img
                got[n][2 + side] = True
                while nxt in got and got[nxt][2] and got[nxt][3]:
                    left_img, right_img, _, _ = got.pop(nxt)
                    nxt += 1
                    if left_img is None or right_img is None:
                        continue  # reported to on_error
                    yield pairs[nxt - 1], left_img, right_img
                if nxt == len(pairs):
                    return
        finally:
            reader.close()
        missing = pairs[nxt]
        raise FormatError(f"{self.path}: {missing.left.where()} or its right view was not found on "
                          "the second reading (the bag changed while it was read?)")


def _check_sizes(frames: Sequence[BagFrame]) -> None:
    first = frames[0]
    if first.height is None:
        return
    for f in frames:
        if (f.height, f.width) != (first.height, first.width):
            raise FormatError(f"{f.where()} is {f.width}x{f.height}, the stream's first frame {first.width}x"
                              f"{first.height} (the image size changes within the stream)")
