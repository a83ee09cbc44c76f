"""ROS bags out: disparity, depth, confidence and point-cloud messages, spooled per pair and merged into one
bag that appears complete or not at all.

:class:`BagMessages` serialises, for one bag kind (:data:`monsterpp.io.ros.bags.BAG_KINDS`), the output
messages of :class:`monsterpp.io.ros.messages.OutputMessages` (which lists what each holds).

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
from typing import Any, Dict, Iterable, List, Sequence, Tuple

from monsterpp.core.errors import InputError
from monsterpp.core.types import PathLike
from monsterpp.io.formats import FormatError, atomic_write
from monsterpp.io.ros.bags import rosbags_module, typestore
from monsterpp.io.ros.messages import DISPARITY, IMAGE, POINTS, OutputMessages

__all__ = ["BagMessages", "SpooledMessage", "write_spool", "read_spool", "write_bag", "check_bag_target",
           "DISPARITY", "IMAGE", "POINTS"]

#: ``(topic, msgtype, stamp ns, serialised message)``
SpooledMessage = Tuple[str, str, int, bytes]


class BagMessages:
    """The output messages of bags of ``kind``: :attr:`out` builds them (rosbags' types), :meth:`serialize`
    turns one into the bag's bytes."""

    def __init__(self, kind: str) -> None:
        self.kind = kind
        self.ts = typestore(kind)
        self.ros1 = kind == "ros1"
        self.out = OutputMessages(lambda typename, **fields: self.ts.types[typename](**fields), ros1=self.ros1)

    def serialize(self, msg: Any, msgtype: str) -> bytes:
        data = self.ts.serialize_ros1(msg, msgtype) if self.ros1 else self.ts.serialize_cdr(msg, msgtype)
        return bytes(data)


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
    ts = typestore(kind)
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
