"""COLMAP sparse models: ``cameras``, ``images`` and ``points3D``, text and binary, read and written.

The file layouts are COLMAP's (``doc/format.rst``; binary little-endian)::

    cameras.txt   CAMERA_ID MODEL WIDTH HEIGHT PARAMS...
    images.txt    IMAGE_ID QW QX QY QZ TX TY TZ CAMERA_ID NAME      (then one line of X Y POINT3D_ID triplets)
    points3D.txt  POINT3D_ID X Y Z R G B ERROR (IMAGE_ID POINT2D_IDX)...
    cameras.bin   uint64 n; per camera int32 id, int32 model_id, uint64 width, uint64 height, float64 params[k]
    images.bin    uint64 n; per image int32 id, float64 q[4], float64 t[3], int32 camera_id, NAME '\\0',
                  uint64 n2d, n2d x (float64 x, float64 y, int64 point3D_id)
    points3D.bin  uint64 n; per point uint64 id, float64 xyz[3], uint8 rgb[3], float64 error,
                  uint64 track_length, track_length x (int32 image_id, int32 point2D_idx)

Poses are world-to-camera; the quaternion is ``(w, x, y, z)``, Hamilton. COLMAP puts the centre of
the top-left pixel at ``(0.5, 0.5)`` (its docs; colmap/colmap#2587, #4566), one half pixel from the
integer-centre convention of this package, so :func:`colmap_views` subtracts 0.5 from the principal
point and :func:`camera_from_intrinsics` adds it back (both in :mod:`.colmap_convert`; the files
themselves are read and written verbatim here, so a read-write round trip is exact).

Only undistorted pinhole cameras (``SIMPLE_PINHOLE``, ``PINHOLE``) become :class:`View` s
(:func:`~.colmap_convert.colmap_views`): plane sweeping assumes straight epipolar lines. Any other
model is refused with the ``colmap image_undistorter`` command that produces a pinhole model.
Newer COLMAP versions also write ``rigs.txt`` / ``frames.txt``; they do not change the files read
here and are ignored.
"""

from __future__ import annotations

import os
import struct
from dataclasses import dataclass, field
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np

from monsterpp.core.types import PathLike
from monsterpp.io.formats import atomic_write

from .common import CameraFormatError, qvec_to_rotmat


__all__ = ["CAMERA_MODELS", "ColmapCamera", "ColmapImage", "ColmapPoint3D", "ColmapModel", "read_colmap_model",
           "write_colmap_model", "read_cameras_text", "read_cameras_binary", "read_images_text",
           "read_images_binary", "read_points3D_text", "read_points3D_binary", "write_cameras_text",
           "write_cameras_binary", "write_images_text", "write_images_binary", "write_points3D_text",
           "write_points3D_binary"]

#: COLMAP model id -> (name, number of parameters) (COLMAP ``src/colmap/sensor/models.h``)
CAMERA_MODELS: Dict[int, Tuple[str, int]] = {
    0: ("SIMPLE_PINHOLE", 3), 1: ("PINHOLE", 4), 2: ("SIMPLE_RADIAL", 4), 3: ("RADIAL", 5), 4: ("OPENCV", 8),
    5: ("OPENCV_FISHEYE", 8), 6: ("FULL_OPENCV", 12), 7: ("FOV", 5), 8: ("SIMPLE_RADIAL_FISHEYE", 4),
    9: ("RADIAL_FISHEYE", 5), 10: ("THIN_PRISM_FISHEYE", 12),
}
_MODEL_IDS = {name: (mid, n) for mid, (name, n) in CAMERA_MODELS.items()}


@dataclass
class ColmapCamera:
    id: int
    model: str
    width: int
    height: int
    params: np.ndarray            # float64 (k,), COLMAP's order for the model


@dataclass
class ColmapImage:
    id: int
    qvec: np.ndarray              # (4,) w, x, y, z
    tvec: np.ndarray              # (3,)
    camera_id: int
    name: str
    xys: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))            # (P, 2) float64
    point3D_ids: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))  # (P,) int64, -1 = none

    @property
    def pose(self) -> np.ndarray:
        """World-to-camera 4x4."""
        m = np.eye(4)
        m[:3, :3] = qvec_to_rotmat(self.qvec)
        m[:3, 3] = self.tvec
        return m


@dataclass
class ColmapPoint3D:
    id: int
    xyz: np.ndarray               # (3,) float64
    rgb: np.ndarray               # (3,) uint8
    error: float
    image_ids: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int32))
    point2D_idxs: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int32))


@dataclass
class ColmapModel:
    cameras: Dict[int, ColmapCamera]
    images: Dict[int, ColmapImage]
    points3D: Optional[Dict[int, ColmapPoint3D]] = None
    path: str = ""
    format: str = ""              # "bin" or "txt"

    def points_xyz(self) -> Tuple[np.ndarray, np.ndarray]:
        """All 3-D points as ``(ids (M,) int64, xyz (M, 3) float64)`` (empty without points3D)."""
        if not self.points3D:
            return np.zeros(0, np.int64), np.zeros((0, 3))
        ids = np.fromiter(self.points3D.keys(), np.int64, len(self.points3D))
        return ids, np.stack([p.xyz for p in self.points3D.values()])


# ------------------------------------------------------------------------------------- text
def _lines(path: str) -> List[Tuple[int, str]]:
    if not os.path.isfile(path):
        raise FileNotFoundError(f"COLMAP file not found: {path}")
    with open(path, "r", encoding="utf-8", errors="replace") as f:
        return [(i + 1, line.rstrip("\r\n")) for i, line in enumerate(f)]


def _num(tok: str, kind: type, path: str, lineno: int, what: str) -> float:
    try:
        return kind(tok)
    except ValueError:
        raise CameraFormatError(f"{path}:{lineno}: {what} {tok!r} is not {'an integer' if kind is int else 'a number'}") from None


def read_cameras_text(path: PathLike) -> Dict[int, ColmapCamera]:
    p = os.fspath(path)
    cams: Dict[int, ColmapCamera] = {}
    for n, line in _lines(p):
        s = line.strip()
        if not s or s.startswith("#"):
            continue
        e = s.split()
        if len(e) < 4:
            raise CameraFormatError(f"{p}:{n}: expected 'CAMERA_ID MODEL WIDTH HEIGHT PARAMS...', got {s!r}")
        cid = int(_num(e[0], int, p, n, "CAMERA_ID"))
        model = e[1].upper()
        if model not in _MODEL_IDS:
            raise CameraFormatError(f"{p}:{n}: unknown camera model {e[1]!r} (known: {', '.join(_MODEL_IDS)})")
        want = _MODEL_IDS[model][1]
        if len(e) - 4 != want:
            raise CameraFormatError(f"{p}:{n}: camera model {model} has {want} parameters, the line gives {len(e) - 4}")
        w, h = int(_num(e[2], int, p, n, "WIDTH")), int(_num(e[3], int, p, n, "HEIGHT"))
        if w <= 0 or h <= 0:
            raise CameraFormatError(f"{p}:{n}: camera {cid} has an empty size {w}x{h}")
        params = np.array([_num(t, float, p, n, "parameter") for t in e[4:]], np.float64)
        if cid in cams:
            raise CameraFormatError(f"{p}:{n}: camera id {cid} appears twice")
        cams[cid] = ColmapCamera(cid, model, w, h, params)
    return cams


def read_images_text(path: PathLike) -> Dict[int, ColmapImage]:
    """``images.txt``: a header line per image followed by its (possibly empty) line of 2-D points."""
    p = os.fspath(path)
    lines = [(n, s) for n, s in _lines(p) if not s.lstrip().startswith("#")]
    images: Dict[int, ColmapImage] = {}
    i = 0
    while i < len(lines):
        n, s = lines[i]
        if not s.strip():               # blank lines between images; the points line after a header is never skipped
            i += 1
            continue
        e = s.split()
        if len(e) < 10:
            raise CameraFormatError(f"{p}:{n}: expected 'IMAGE_ID QW QX QY QZ TX TY TZ CAMERA_ID NAME', got {s.strip()!r}")
        iid = int(_num(e[0], int, p, n, "IMAGE_ID"))
        vals = [_num(t, float, p, n, "pose value") for t in e[1:8]]
        cam = int(_num(e[8], int, p, n, "CAMERA_ID"))
        name = " ".join(e[9:])          # COLMAP names may not hold spaces, but keep them whole if they do
        pts = lines[i + 1][1].split() if i + 1 < len(lines) else []
        pn = lines[i + 1][0] if i + 1 < len(lines) else n
        if len(pts) % 3:
            raise CameraFormatError(f"{p}:{pn}: the points line of image {iid} holds {len(pts)} values, "
                                    "not a multiple of 3 (X Y POINT3D_ID)")
        arr = np.array([_num(t, float, p, pn, "point value") for t in pts], np.float64).reshape(-1, 3)
        if iid in images:
            raise CameraFormatError(f"{p}:{n}: image id {iid} appears twice")
        try:
            qvec_to_rotmat(vals[:4])
        except ValueError as e_:
            raise CameraFormatError(f"{p}:{n}: image {iid}: {e_}") from None
        images[iid] = ColmapImage(iid, np.array(vals[:4]), np.array(vals[4:7]), cam, name, arr[:, :2].copy(),
                                  arr[:, 2].astype(np.int64))
        i += 2
    return images


def read_points3D_text(path: PathLike) -> Dict[int, ColmapPoint3D]:
    p = os.fspath(path)
    pts: Dict[int, ColmapPoint3D] = {}
    for n, line in _lines(p):
        s = line.strip()
        if not s or s.startswith("#"):
            continue
        e = s.split()
        if len(e) < 8 or (len(e) - 8) % 2:
            raise CameraFormatError(f"{p}:{n}: expected 'POINT3D_ID X Y Z R G B ERROR (IMAGE_ID POINT2D_IDX)...', "
                                    f"got {len(e)} values")
        pid = int(_num(e[0], int, p, n, "POINT3D_ID"))
        xyz = np.array([_num(t, float, p, n, "coordinate") for t in e[1:4]])
        rgb = np.array([int(_num(t, int, p, n, "colour")) for t in e[4:7]])
        if rgb.min() < 0 or rgb.max() > 255:
            raise CameraFormatError(f"{p}:{n}: colour {rgb.tolist()} is outside 0..255")
        track = np.array([int(_num(t, int, p, n, "track value")) for t in e[8:]], np.int64).reshape(-1, 2)
        pts[pid] = ColmapPoint3D(pid, xyz, rgb.astype(np.uint8), float(_num(e[7], float, p, n, "ERROR")),
                                 track[:, 0].astype(np.int32), track[:, 1].astype(np.int32))
    return pts


def _f(x: float) -> str:
    return repr(float(x))   # shortest string that reads back to the same float64: exact round trips


def write_cameras_text(path: PathLike, cameras: Dict[int, ColmapCamera]) -> None:
    out = ["# Camera list with one line of data per camera:", "#   CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]",
           f"# Number of cameras: {len(cameras)}"]
    for c in cameras.values():
        _check_params(c)
        out.append(" ".join([str(c.id), c.model, str(c.width), str(c.height)] + [_f(v) for v in c.params]))
    _write_text(path, out)


def write_images_text(path: PathLike, images: Dict[int, ColmapImage]) -> None:
    out = ["# Image list with two lines of data per image:",
           "#   IMAGE_ID, QW, QX, QY, QZ, TX, TY, TZ, CAMERA_ID, NAME",
           "#   POINTS2D[] as (X, Y, POINT3D_ID)", f"# Number of images: {len(images)}"]
    for im in images.values():
        out.append(" ".join([str(im.id)] + [_f(v) for v in im.qvec] + [_f(v) for v in im.tvec]
                            + [str(im.camera_id), im.name]))
        out.append(" ".join(f"{_f(x)} {_f(y)} {int(pid)}" for (x, y), pid in zip(im.xys, im.point3D_ids)))
    _write_text(path, out)


def write_points3D_text(path: PathLike, points: Dict[int, ColmapPoint3D]) -> None:
    out = ["# 3D point list with one line of data per point:",
           "#   POINT3D_ID, X, Y, Z, R, G, B, ERROR, TRACK[] as (IMAGE_ID, POINT2D_IDX)",
           f"# Number of points: {len(points)}"]
    for pt in points.values():
        track = " ".join(f"{int(a)} {int(b)}" for a, b in zip(pt.image_ids, pt.point2D_idxs))
        out.append(" ".join([str(pt.id)] + [_f(v) for v in pt.xyz] + [str(int(v)) for v in pt.rgb]
                            + [_f(pt.error)] + ([track] if track else [])))
    _write_text(path, out)


def _write_text(path: PathLike, lines: Sequence[str]) -> None:
    with atomic_write(path) as f:
        f.write(("\n".join(lines) + "\n").encode("utf-8"))


# ----------------------------------------------------------------------------------- binary
class _Reader:
    """Bounds-checked little-endian reads from a file's bytes; errors name the file and the offset."""

    def __init__(self, path: str) -> None:
        if not os.path.isfile(path):
            raise FileNotFoundError(f"COLMAP file not found: {path}")
        with open(path, "rb") as f:
            self.data = f.read()
        self.path, self.pos = path, 0

    def read(self, fmt: str) -> tuple:
        size = struct.calcsize("<" + fmt)
        if self.pos + size > len(self.data):
            raise CameraFormatError(f"{self.path} is truncated: {size} more bytes expected at offset {self.pos}, "
                                    f"the file has {len(self.data)}")
        vals = struct.unpack_from("<" + fmt, self.data, self.pos)
        self.pos += size
        return vals

    def array(self, dtype: np.dtype, count: int) -> np.ndarray:
        size = np.dtype(dtype).itemsize * count
        if count < 0 or self.pos + size > len(self.data):
            raise CameraFormatError(f"{self.path} is truncated: {count} records of {np.dtype(dtype).itemsize} bytes "
                                    f"expected at offset {self.pos}, the file has {len(self.data)} bytes")
        out = np.frombuffer(self.data, dtype=dtype, count=count, offset=self.pos)
        self.pos += size
        return out

    def cstring(self) -> str:
        end = self.data.find(b"\0", self.pos)
        if end < 0:
            raise CameraFormatError(f"{self.path} is truncated: an image name at offset {self.pos} has no terminating NUL")
        s = self.data[self.pos:end].decode("utf-8", errors="replace")
        self.pos = end + 1
        return s

    def count(self, what: str, record_min: int) -> int:
        (n,) = self.read("Q")
        if n * record_min > len(self.data) - self.pos:
            raise CameraFormatError(f"{self.path}: header says {n} {what}, but only {len(self.data) - self.pos} bytes "
                                    "follow (truncated, or not a COLMAP binary file)")
        return int(n)

    def done(self) -> None:
        if self.pos != len(self.data):
            raise CameraFormatError(f"{self.path}: {len(self.data) - self.pos} unexpected bytes after the last record "
                                    "(corrupt, or not a COLMAP binary file)")


def read_cameras_binary(path: PathLike) -> Dict[int, ColmapCamera]:
    r = _Reader(os.fspath(path))
    cams: Dict[int, ColmapCamera] = {}
    for _ in range(r.count("cameras", 24)):
        cid, mid, w, h = r.read("iiQQ")
        if mid not in CAMERA_MODELS:
            raise CameraFormatError(f"{r.path}: camera {cid} has model id {mid}, unknown to this reader "
                                    f"(known: {', '.join(f'{k} {v[0]}' for k, v in CAMERA_MODELS.items())})")
        name, k = CAMERA_MODELS[mid]
        cams[cid] = ColmapCamera(cid, name, int(w), int(h), np.array(r.read("d" * k), np.float64))
    r.done()
    return cams


_P2D = np.dtype([("x", "<f8"), ("y", "<f8"), ("id", "<i8")])
_TRACK = np.dtype([("image_id", "<i4"), ("point2D_idx", "<i4")])


def read_images_binary(path: PathLike) -> Dict[int, ColmapImage]:
    r = _Reader(os.fspath(path))
    images: Dict[int, ColmapImage] = {}
    for _ in range(r.count("images", 73)):
        vals = r.read("idddddddi")
        iid, q, t, cam = vals[0], np.array(vals[1:5]), np.array(vals[5:8]), vals[8]
        name = r.cstring()
        (n2d,) = r.read("Q")
        pts = r.array(_P2D, int(n2d))
        try:
            qvec_to_rotmat(q)
        except ValueError as e:
            raise CameraFormatError(f"{r.path}: image {iid}: {e}") from None
        images[iid] = ColmapImage(iid, q, t, cam, name, np.stack([pts["x"], pts["y"]], 1).astype(np.float64),
                                  pts["id"].astype(np.int64))
    r.done()
    return images


def read_points3D_binary(path: PathLike) -> Dict[int, ColmapPoint3D]:
    r = _Reader(os.fspath(path))
    pts: Dict[int, ColmapPoint3D] = {}
    for _ in range(r.count("points", 51)):
        vals = r.read("QdddBBBd")
        (tl,) = r.read("Q")
        tr = r.array(_TRACK, int(tl))
        pid = int(vals[0])
        pts[pid] = ColmapPoint3D(pid, np.array(vals[1:4]), np.array(vals[4:7], np.uint8), float(vals[7]),
                                 tr["image_id"].astype(np.int32), tr["point2D_idx"].astype(np.int32))
    r.done()
    return pts


def _check_params(c: ColmapCamera) -> None:
    if c.model not in _MODEL_IDS:
        raise CameraFormatError(f"camera {c.id}: unknown model {c.model!r}")
    if len(c.params) != _MODEL_IDS[c.model][1]:
        raise CameraFormatError(f"camera {c.id}: model {c.model} takes {_MODEL_IDS[c.model][1]} parameters, "
                                f"got {len(c.params)}")


def write_cameras_binary(path: PathLike, cameras: Dict[int, ColmapCamera]) -> None:
    buf = [struct.pack("<Q", len(cameras))]
    for c in cameras.values():
        _check_params(c)
        buf.append(struct.pack("<iiQQ", c.id, _MODEL_IDS[c.model][0], c.width, c.height))
        buf.append(struct.pack("<" + "d" * len(c.params), *c.params))
    with atomic_write(path) as f:
        f.write(b"".join(buf))


def write_images_binary(path: PathLike, images: Dict[int, ColmapImage]) -> None:
    buf = [struct.pack("<Q", len(images))]
    for im in images.values():
        buf.append(struct.pack("<idddddddi", im.id, *im.qvec, *im.tvec, im.camera_id))
        buf.append(im.name.encode("utf-8") + b"\0")
        pts = np.zeros(len(im.point3D_ids), _P2D)
        if len(pts):
            pts["x"], pts["y"], pts["id"] = im.xys[:, 0], im.xys[:, 1], im.point3D_ids
        buf.append(struct.pack("<Q", len(pts)) + pts.tobytes())
    with atomic_write(path) as f:
        f.write(b"".join(buf))


def write_points3D_binary(path: PathLike, points: Dict[int, ColmapPoint3D]) -> None:
    buf = [struct.pack("<Q", len(points))]
    for pt in points.values():
        buf.append(struct.pack("<QdddBBBd", pt.id, *pt.xyz, *[int(v) for v in pt.rgb], pt.error))
        tr = np.zeros(len(pt.image_ids), _TRACK)
        if len(tr):
            tr["image_id"], tr["point2D_idx"] = pt.image_ids, pt.point2D_idxs
        buf.append(struct.pack("<Q", len(tr)) + tr.tobytes())
    with atomic_write(path) as f:
        f.write(b"".join(buf))


# ------------------------------------------------------------------------------------ model
def read_colmap_model(path: PathLike) -> ColmapModel:
    """Read a sparse model folder (``sparse/0`` or the ``sparse`` of ``image_undistorter``'s output).

    Binary files are preferred when both kinds exist (COLMAP's own rule). ``points3D`` is optional
    (``points3D`` is ``None`` when absent); cameras and images are required."""
    d = os.fspath(path)
    if not os.path.isdir(d):
        raise FileNotFoundError(f"COLMAP model folder not found: {d}")
    for ext in ("bin", "txt"):
        if os.path.isfile(os.path.join(d, f"cameras.{ext}")) and os.path.isfile(os.path.join(d, f"images.{ext}")):
            break
    else:
        sub = os.path.join(d, "sparse")
        hint = f"; it has a 'sparse' subfolder, pass {sub} (or {os.path.join(sub, '0')})" if os.path.isdir(sub) else ""
        raise FileNotFoundError(f"{d} holds no COLMAP model: expected cameras.bin + images.bin or cameras.txt + "
                                f"images.txt{hint}")
    reader = {"bin": (read_cameras_binary, read_images_binary, read_points3D_binary),
              "txt": (read_cameras_text, read_images_text, read_points3D_text)}[ext]
    cams = reader[0](os.path.join(d, f"cameras.{ext}"))
    images = reader[1](os.path.join(d, f"images.{ext}"))
    ppath = os.path.join(d, f"points3D.{ext}")
    points = reader[2](ppath) if os.path.isfile(ppath) else None
    for im in images.values():
        if im.camera_id not in cams:
            raise CameraFormatError(f"{os.path.join(d, 'images.' + ext)}: image {im.id} ({im.name}) uses camera "
                                    f"{im.camera_id}, which cameras.{ext} does not define")
    return ColmapModel(cams, images, points, d, ext)


def write_colmap_model(path: PathLike, model: ColmapModel, binary: bool = False) -> None:
    """Write ``cameras``, ``images`` (and ``points3D`` if the model has them) as text or binary."""
    d = os.fspath(path)
    os.makedirs(d, exist_ok=True)
    if binary:
        write_cameras_binary(os.path.join(d, "cameras.bin"), model.cameras)
        write_images_binary(os.path.join(d, "images.bin"), model.images)
        if model.points3D is not None:
            write_points3D_binary(os.path.join(d, "points3D.bin"), model.points3D)
    else:
        write_cameras_text(os.path.join(d, "cameras.txt"), model.cameras)
        write_images_text(os.path.join(d, "images.txt"), model.images)
        if model.points3D is not None:
            write_points3D_text(os.path.join(d, "points3D.txt"), model.points3D)
