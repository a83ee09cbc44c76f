"""ROS bags out: disparity, depth, confidence and point-cloud messages, spooled per pair and merged into one
bag that appears complete or not at all.

:class:`BagMessages` serialises, for one bag kind (:data:`monsterpp.data.bags.BAG_KINDS`):

* ``stereo_msgs/DisparityImage``: a 32FC1 image of the disparity (px), ``f`` (px) and ``T`` (baseline, m),
  ``min_disparity`` / ``max_disparity`` (the range searched), the whole image as ``valid_window``;
* ``sensor_msgs/Image`` 32FC1: depth in metres with NaN where there is none (REP 118), or a confidence
  in [0, 1];
* ``sensor_msgs/PointCloud2``: the valid points, ``x y z`` float32 (m, the camera's optical frame) and
  ``rgb`` (float32 holding ``0x00RRGGBB``, PCL's packing), unordered (height 1).

A run writes each pair's messages into one small *spool* file (:func:`write_spool`, atomically), so a
killed run keeps every finished pair; :func:`write_bag` then writes all of them in stamp order into a bag
in a hidden temporary folder beside the target and renames it into place. ROS 1 bags are one ``.bag``
file; ROS 2 bags a folder (``metadata.yaml`` and one ``.db3`` or ``.mcap`` file).
"""

from __future__ import annotations

import os
import shutil
import struct
import uuid
from typing import Any, Dict, Iterable, List, Optional, Sequence, Tuple

import numpy as np

from monsterpp.data.bags import BAG_KINDS, rosbags_module
from monsterpp.data.formats import FormatError, atomic_write
from monsterpp.errors import InputError
from monsterpp.types import PathLike

__all__ = ["BagMessages", "SpooledMessage", "write_spool", "read_spool", "write_bag", "check_bag_target",
           "DISPARITY", "IMAGE", "POINTS"]

DISPARITY = "stereo_msgs/msg/DisparityImage"
IMAGE = "sensor_msgs/msg/Image"
POINTS = "sensor_msgs/msg/PointCloud2"
_FLOAT32 = 7  # sensor_msgs/PointField.FLOAT32

#: ``(topic, msgtype, stamp ns, serialised message)``
SpooledMessage = Tuple[str, str, int, bytes]


def _typestore(kind: str) -> Any:
    rosbags_module()
    from rosbags.typesys import Stores, get_typestore

    if kind not in BAG_KINDS:
        raise InputError(f"unknown bag kind {kind!r}; known: {', '.join(BAG_KINDS)}")
    return get_typestore(Stores.ROS1_NOETIC if kind == "ros1" else Stores.ROS2_HUMBLE)


class BagMessages:
    """Serialises the output messages for bags of ``kind`` (module docstring)."""

    def __init__(self, kind: str) -> None:
        self.kind = kind
        self.ts = _typestore(kind)
        self.ros1 = kind == "ros1"

    def _serialize(self, msg: Any, msgtype: str) -> bytes:
        data = self.ts.serialize_ros1(msg, msgtype) if self.ros1 else self.ts.serialize_cdr(msg, msgtype)
        return bytes(data)

    def header(self, stamp: int, frame_id: str) -> Any:
        T = self.ts.types
        time = T["builtin_interfaces/msg/Time"](sec=stamp // 1_000_000_000, nanosec=stamp % 1_000_000_000)
        if self.ros1:
            return T["std_msgs/msg/Header"](seq=0, stamp=time, frame_id=frame_id)
        return T["std_msgs/msg/Header"](stamp=time, frame_id=frame_id)

    def _image(self, header: Any, values: np.ndarray) -> Any:
        a = np.ascontiguousarray(np.asarray(values, dtype="<f4"))
        if a.ndim != 2:
            raise InputError(f"a 32FC1 image takes (H, W) values, got shape {tuple(a.shape)}")
        h, w = a.shape
        return self.ts.types[IMAGE](header=header, height=h, width=w, encoding="32FC1", is_bigendian=0,
                                    step=4 * w, data=np.frombuffer(a.tobytes(), dtype=np.uint8))

    def image32(self, stamp: int, frame_id: str, values: np.ndarray) -> bytes:
        """A 32FC1 ``sensor_msgs/Image`` (depth in metres with NaN for none, or a confidence)."""
        return self._serialize(self._image(self.header(stamp, frame_id), values), IMAGE)

    def disparity(self, stamp: int, frame_id: str, disp: np.ndarray, *, focal: float, baseline: float,
                  min_disparity: float, max_disparity: float, delta_d: float = 1.0 / 256.0) -> bytes:
        """A ``stereo_msgs/DisparityImage`` of ``disp`` (px)."""
        header = self.header(stamp, frame_id)
        h, w = np.asarray(disp).shape
        roi = self.ts.types["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=h, width=w,
                                                                 do_rectify=False)
        fields = dict(header=header, image=self._image(header, disp), f=float(focal), valid_window=roi,
                      min_disparity=float(min_disparity), max_disparity=float(max_disparity), delta_d=float(delta_d))
        fields["T" if self.ros1 else "t"] = float(baseline)
        return self._serialize(self.ts.types[DISPARITY](**fields), DISPARITY)

    def points(self, stamp: int, frame_id: str, xyz: np.ndarray, rgb: Optional[np.ndarray]) -> bytes:
        """A ``sensor_msgs/PointCloud2`` of ``xyz`` ``(N, 3)`` and uint8 ``rgb`` ``(N, 3)``."""
        T = self.ts.types
        pts = np.asarray(xyz, dtype="<f4").reshape(-1, 3)
        n = pts.shape[0]
        rec = np.zeros(n, dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("rgb", "<u4")])
        rec["x"], rec["y"], rec["z"] = pts[:, 0], pts[:, 1], pts[:, 2]
        if rgb is not None:
            c = np.asarray(rgb, dtype=np.uint32).reshape(-1, 3)
            rec["rgb"] = (c[:, 0] << 16) | (c[:, 1] << 8) | c[:, 2]
        names = ("x", "y", "z", "rgb")
        fields = [T["sensor_msgs/msg/PointField"](name=nm, offset=4 * k, datatype=_FLOAT32, count=1)
                  for k, nm in enumerate(names)]
        msg = T[POINTS](header=self.header(stamp, frame_id), height=1, width=n, fields=fields, is_bigendian=False,
                        point_step=16, row_step=16 * n, data=np.frombuffer(rec.tobytes(), dtype=np.uint8),
                        is_dense=True)
        return self._serialize(msg, POINTS)


# ------------------------------------------------------------------------------------------ spool files
_MAGIC = b"MONSTERPP-SPOOL 1\n"


def write_spool(path: PathLike, messages: Sequence[SpooledMessage]) -> None:
    """One pair's messages into ``path``, atomically."""
    os.makedirs(os.path.dirname(os.path.abspath(os.fspath(path))), exist_ok=True)
    with atomic_write(path) as f:
        f.write(_MAGIC + struct.pack("<I", len(messages)))
        for topic, msgtype, stamp, data in messages:
            t, m = topic.encode(), msgtype.encode()
            f.write(struct.pack("<HHqQ", len(t), len(m), int(stamp), len(data)) + t + m)
            f.write(data)


def read_spool(path: PathLike) -> List[SpooledMessage]:
    """The messages :func:`write_spool` wrote."""
    p = os.fspath(path)
    with open(p, "rb") as f:
        blob = f.read()
    try:
        if not blob.startswith(_MAGIC):
            raise ValueError("not a spool file")
        off = len(_MAGIC)
        (count,) = struct.unpack_from("<I", blob, off)
        off += 4
        out = []
        for _ in range(count):
            lt, lm, stamp, ld = struct.unpack_from("<HHqQ", blob, off)
            off += struct.calcsize("<HHqQ")
            if off + lt + lm + ld > len(blob):
                raise ValueError("truncated")
            topic = blob[off:off + lt].decode()
            msgtype = blob[off + lt:off + lt + lm].decode()
            off += lt + lm
            out.append((topic, msgtype, stamp, blob[off:off + ld]))
            off += ld
        if off != len(blob):
            raise ValueError(f"{len(blob) - off} bytes after the last message")
    except (ValueError, struct.error, UnicodeDecodeError) as e:
        raise FormatError(f"cannot read the spooled messages {p}: {e}") from None
    return out


# ------------------------------------------------------------------------------------------ the bag
def check_bag_target(path: PathLike, kind: str) -> str:
    """Refuse an output bag path that exists or does not fit ``kind`` (``.bag`` for ROS 1 only)."""
    p = os.fspath(path)
    is_bag = p.lower().endswith(".bag")
    if kind == "ros1" and not is_bag:
        raise InputError(f"`out_bag` {p}: the input is a ROS 1 bag, so the output is one too; name it NAME.bag")
    if kind != "ros1" and (is_bag or p.lower().endswith((".mcap", ".db3"))):
        raise InputError(f"`out_bag` {p}: the input is a ROS 2 bag, so the output is a ROS 2 bag folder; "
                         "give a folder name without .bag/.mcap/.db3")
    if os.path.lexists(p):
        raise InputError(f"`out_bag` {p} exists; remove it or choose another name")
    return p


def write_bag(path: PathLike, kind: str, messages: Iterable[SpooledMessage]) -> int:
    """Write ``messages`` (in the order given) into a new bag of ``kind`` at ``path``: into a hidden folder
    beside it, renamed into place when complete. Returns the number of messages."""
    rosbags_module()
    p = os.path.abspath(check_bag_target(path, kind))
    parent, name = os.path.split(p)
    os.makedirs(parent, exist_ok=True)
    tmp = os.path.join(parent, f".{name}.partial-{uuid.uuid4().hex[:12]}")
    os.mkdir(tmp)
    inner = os.path.join(tmp, name)
    ts = _typestore(kind)
    count = 0
    try:
        if kind == "ros1":
            from rosbags.rosbag1 import Writer as Writer1

            writer: Any = Writer1(inner)
        else:
            from rosbags.rosbag2 import StoragePlugin, Writer as Writer2

            plugin = StoragePlugin.MCAP if kind == "ros2-mcap" else StoragePlugin.SQLITE3
            writer = Writer2(inner, version=8, storage_plugin=plugin)
        conns: Dict[Tuple[str, str], Any] = {}
        with writer:
            for topic, msgtype, stamp, data in messages:
                conn = conns.get((topic, msgtype))
                if conn is None:
                    conn = conns[(topic, msgtype)] = writer.add_connection(topic, msgtype, typestore=ts)
                writer.write(conn, int(stamp), data)
                count += 1
        os.rename(inner, p)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return count
