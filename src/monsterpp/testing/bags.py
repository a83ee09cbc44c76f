"""Small ROS bags of generated stereo sequences, for the tests and the bag benchmark (needs ``rosbags``).

:func:`write_test_bag` writes ROS 1 (``.bag``, optionally bz2/lz4 chunks) or ROS 2 (sqlite3 or MCAP,
optionally zstd-compressed) bags from ``(topic, msgtype, log time, message)`` records built with
:func:`image_message`, :func:`camera_info_message`; :func:`stereo_sequence_bag` does the whole thing for a
textured plane sequence with its ``camera_info``.
"""

from __future__ import annotations

import io
import os
from typing import Any, Dict, Iterable, List, Optional, Sequence, Tuple

import numpy as np

__all__ = ["typestore", "image_message", "camera_info_message", "write_test_bag", "stereo_sequence_bag",
           "stereo_frames", "Record"]

#: ``(topic, msgtype, log time ns, message object)``
Record = Tuple[str, str, int, Any]


def typestore(kind: str) -> Any:
    """:func:`monsterpp.io.ros.bags.typestore` (``"ros2"`` is any ROS 2 kind)."""
    from monsterpp.io.ros.bags import typestore as of_kind

    return of_kind("ros1" if kind == "ros1" else "ros2-sqlite3")


def _header(ts: Any, kind: str, stamp: int, frame_id: str) -> Any:
    t = ts.types["builtin_interfaces/msg/Time"](sec=stamp // 1_000_000_000, nanosec=stamp % 1_000_000_000)
    if kind == "ros1":
        return ts.types["std_msgs/msg/Header"](seq=0, stamp=t, frame_id=frame_id)
    return ts.types["std_msgs/msg/Header"](stamp=t, frame_id=frame_id)


def image_message(kind: str, stamp: int, frame_id: str, rgb: np.ndarray, encoding: str = "rgb8",
                  pad: int = 0) -> Tuple[str, Any]:
    """``(msgtype, message)`` of a uint8 RGB view: a ``sensor_msgs/Image`` in ``encoding`` (rgb8, bgr8,
    rgba8, bgra8, mono8, mono16, or any other name with the RGB bytes), rows padded by ``pad`` bytes, or a
    ``CompressedImage`` for ``encoding`` ``jpeg`` / ``png``."""
    from PIL import Image

    ts = typestore(kind)
    header = _header(ts, kind, stamp, frame_id)
    rgb = np.asarray(rgb, dtype=np.uint8)
    h, w = rgb.shape[:2]
    if encoding in ("jpeg", "png"):
        buf = io.BytesIO()
        Image.fromarray(rgb).save(buf, format="JPEG" if encoding == "jpeg" else "PNG", quality=95)
        msg = ts.types["sensor_msgs/msg/CompressedImage"](header=header, format=encoding,
                                                           data=np.frombuffer(buf.getvalue(), np.uint8))
        return "sensor_msgs/msg/CompressedImage", msg
    gray = np.rint(rgb.astype(np.float64).mean(axis=2))
    alpha = np.full((h, w, 1), 255, np.uint8)
    px = {"rgb8": rgb, "bgr8": rgb[:, :, ::-1], "rgba8": np.concatenate([rgb, alpha], 2),
          "bgra8": np.concatenate([rgb[:, :, ::-1], alpha], 2), "mono8": gray.astype(np.uint8)[:, :, None],
          "mono16": (gray.astype(np.uint16) * 257).astype("<u2")[:, :, None]}.get(encoding, rgb)
    rows = np.ascontiguousarray(px).view(np.uint8).reshape(h, -1)
    if pad:
        rows = np.concatenate([rows, np.zeros((h, pad), np.uint8)], axis=1)
    msg = ts.types["sensor_msgs/msg/Image"](header=header, height=h, width=w, encoding=encoding, is_bigendian=0,
                                            step=rows.shape[1], data=rows.reshape(-1).copy())
    return "sensor_msgs/msg/Image", msg


def camera_info_message(kind: str, stamp: int, frame_id: str, w: int, h: int, *, fx: float, cx: float, cy: float,
                        tx: float = 0.0, D: Sequence[float] = (0.0,) * 5, R: Optional[np.ndarray] = None,
                        K: Optional[np.ndarray] = None) -> Tuple[str, Any]:
    """``(msgtype, message)`` of a ``sensor_msgs/CameraInfo``: ``P = [[fx 0 cx tx] [0 fx cy 0] [0 0 1 0]]``
    (``tx = -fx B`` for the right camera), ``K`` (default P's), ``D``, ``R`` (default identity)."""
    ts = typestore(kind)
    P = np.array([[fx, 0, cx, tx], [0, fx, cy, 0], [0, 0, 1, 0]], np.float64)
    K = P[:, :3] if K is None else np.asarray(K, np.float64)
    R = np.eye(3) if R is None else np.asarray(R, np.float64)
    roi = ts.types["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0, do_rectify=False)
    fields: Dict[str, Any] = dict(header=_header(ts, kind, stamp, frame_id), height=h, width=w,
                                  distortion_model="plumb_bob", binning_x=0, binning_y=0, roi=roi)
    names = ("D", "K", "R", "P") if kind == "ros1" else ("d", "k", "r", "p")
    for name, value in zip(names, (np.asarray(D, np.float64), K.reshape(-1), R.reshape(-1), P.reshape(-1))):
        fields[name] = np.array(value, np.float64)
    return "sensor_msgs/msg/CameraInfo", ts.types["sensor_msgs/msg/CameraInfo"](**fields)


def write_test_bag(path: str, kind: str, records: Iterable[Record], compression: Optional[str] = None) -> str:
    """Write ``records`` (in log-time order) into a new bag of ``kind`` (``ros1``, ``ros2-sqlite3``,
    ``ros2-mcap``); ``compression``: ``bz2`` / ``lz4`` (ROS 1 chunks), ``file`` / ``message`` (ROS 2 zstd)
    or ``storage`` (MCAP's zstd chunks)."""
    ts = typestore(kind)
    if kind == "ros1":
        from rosbags.rosbag1 import Writer

        writer: Any = Writer(path)
        if compression:
            writer.set_compression({"bz2": Writer.CompressionFormat.BZ2, "lz4": Writer.CompressionFormat.LZ4}[compression])
        serialize = ts.serialize_ros1
    else:
        from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer

        writer = Writer(path, version=9, storage_plugin=StoragePlugin.MCAP if kind == "ros2-mcap"
                        else StoragePlugin.SQLITE3)
        if compression:
            writer.set_compression(getattr(CompressionMode, compression.upper()), CompressionFormat.ZSTD)
        serialize = ts.serialize_cdr
    conns: Dict[Tuple[str, str], Any] = {}
    with writer:
        for topic, msgtype, t, msg in sorted(records, key=lambda r: r[2]):
            if (topic, msgtype) not in conns:
                conns[(topic, msgtype)] = writer.add_connection(topic, msgtype, typestore=ts)
            writer.write(conns[(topic, msgtype)], int(t), serialize(msg, msgtype))
    return path


def stereo_frames(n: int, h: int, w: int, seed: int = 0) -> List[Tuple[np.ndarray, np.ndarray]]:
    """``n`` left/right views of a textured plane at disparity 2 + frame % 3 (smooth enough for JPEG)."""
    from monsterpp.testing.layouts import stereo_pair

    return [stereo_pair(h, w, 2 + k % 3, seed + k) for k in range(n)]


def stereo_sequence_bag(path: str, kind: str, *, n: int = 4, h: int = 32, w: int = 48, encoding: str = "rgb8",
                        compression: Optional[str] = None, fx: float = 50.0, baseline: float = 0.2,
                        cx: float = 23.5, cy: float = 15.5, doffs: float = 1.5, period_ns: int = 100_000_000,
                        right_delay_ns: int = 0, start_ns: int = 1_700_000_000_000_000_000, seed: int = 0,
                        camera_info: bool = True, prefix: str = "/cam",
                        frames: Optional[Sequence[Tuple[np.ndarray, np.ndarray]]] = None
                        ) -> Tuple[str, List[Tuple[int, np.ndarray, np.ndarray]]]:
    """A bag of ``n`` pairs on ``PREFIX/left/image_raw`` and ``PREFIX/right/image_raw`` (``/compressed``
    appended for jpeg/png) with ``camera_info`` of the rectified pair (focal ``fx``, ``baseline`` m, the
    right principal point ``doffs`` px to the right). ``frames``: the ``(left, right)`` views to write
    (default: :func:`stereo_frames` of ``n``, ``h``, ``w``, ``seed``). Returns the path and
    ``[(stamp, left, right)]``."""
    topic = "image_raw/compressed" if encoding in ("jpeg", "png") else "image_raw"
    records: List[Record] = []
    truth = []
    for k, (left, right) in enumerate(stereo_frames(n, h, w, seed) if frames is None else frames):
        h, w = left.shape[:2]
        stamp = start_ns + k * period_ns
        for side, img, delay in (("left", left, 0), ("right", right, right_delay_ns)):
            msgtype, msg = image_message(kind, stamp + delay, f"{prefix.strip('/')}_{side}_optical", img, encoding)
            records.append((f"{prefix}/{side}/{topic}", msgtype, stamp + delay, msg))
            if camera_info:
                c = cx + (doffs if side == "right" else 0.0)
                msgtype, msg = camera_info_message(kind, stamp + delay, f"{prefix.strip('/')}_{side}_optical", w, h,
                                                   fx=fx, cx=c, cy=cy, tx=-fx * baseline if side == "right" else 0.0)
                records.append((f"{prefix}/{side}/camera_info", msgtype, stamp + delay, msg))
        truth.append((stamp, left, right))
    if os.path.exists(path):
        raise FileExistsError(path)
    return write_test_bag(path, kind, records, compression), truth
