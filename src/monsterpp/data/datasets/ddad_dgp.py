"""Reader of released DDAD scenes (TRI's DGP format) and a converter to the per-frame layout of :mod:`.ddad`.

What the DGP format documents (``TRI-ML/dgp``: ``dgp/proto/*.proto``, ``dgp/utils/protobuf.py``,
``dgp/datasets/base_dataset.py``, ``dgp/utils/camera.py``) and is implemented here:

* ``ddad.json`` (``SceneDataset``): ``scene_splits`` maps a split id (``0`` train, ``1`` val, ``2``
  test) to ``{"filenames": [".../scene_<sha1>.json", ...]}`` relative to the json's folder.
* ``scene_<sha1>.json`` (``Scene``, protobuf JSON with the proto field names): ``samples`` (each with
  ``id.timestamp``, ``datum_keys``, ``calibration_key``) and ``data`` (each ``Datum`` with ``key``,
  ``id.name`` (sensor, matched case-insensitively), ``id.timestamp`` and ``datum.image`` or
  ``datum.point_cloud``: ``filename`` relative to the scene folder and ``pose``, the sensor's pose in
  the scene's world frame (sensor-to-world: ``translation`` x, y, z, ``rotation`` qw, qx, qy, qz; an
  all-zero pose means identity)). Timestamps are RFC 3339 strings (protobuf JSON).
* ``calibration/<calibration_key>.json`` (``SampleCalibration``): parallel lists ``names``,
  ``intrinsics`` (``fx, fy, cx, cy, skew``, distortion fields) and ``extrinsics`` (sensor to vehicle).
* Point clouds: ``.npz`` with key ``data``, ``(N, >=3)`` x, y, z in the sensor frame (or a structured
  array with fields X, Y, Z).
* Depth maps are the LiDAR projected into the camera, as DGP's ``generate_depth_map``: world points
  into the camera with its world-to-camera pose, ``u = int(fx x / z + skew y / z + cx)`` (truncation,
  as DGP), in front of the camera and inside the image. One difference: where several points land
  in a pixel we keep the nearest (DGP keeps whichever is written last), so occluded returns do not
  leak through foreground objects.

What is not documented, so chosen here and stated: the npz keys follow AFNet's reader (``rgb`` BGR,
``depth``, ``pose`` camera-to-world, ``intrinsics``); file names use the *sample's* timestamp in
microseconds since the epoch (``<us>_<CAMERA_XX>.npz``), so the six cameras of a sample share it;
``timestamp_back`` / ``timestamp_forward`` are the previous / next sample of the same scene.
Distortion coefficients in the calibration are ignored, as DGP's own depth projection ignores them;
the converter reports cameras that have any.

Run: ``python -m monsterpp.cli.ddad_dgp ddad_train_val/ddad.json OUT [--splits val] [--cameras ...]``.
"""

from __future__ import annotations

import calendar
import json
import os
import re
from dataclasses import dataclass
from typing import Any, Callable, Dict, List, Optional, Sequence, Tuple

import numpy as np

from monsterpp.data.cameras import invert_pose, qvec_to_rotmat
from monsterpp.io.formats import atomic_write, read_image

from .base import DatasetLayoutError
from .ddad import DDAD_CAMERAS

__all__ = ["DGPDatum", "DGPScene", "project_depth", "convert_ddad_scene", "convert_ddad"]

_SPLITS = {"0": "train", "1": "val", "2": "test"}
_TS = re.compile(r"^(\d{4})-(\d\d)-(\d\d)T(\d\d):(\d\d):(\d\d)(?:\.(\d+))?(Z|[+-]\d\d:\d\d)$")
_DISTORTION = ("k1", "k2", "k3", "k4", "k5", "k6", "p1", "p2", "s1", "s2", "s3", "s4", "xi", "alpha", "beta")


def _get(d: Dict[str, Any], name: str, default: Any = None) -> Any:
    """A protobuf-JSON field by its proto name or its lowerCamelCase JSON name (parsers accept both)."""
    if name in d:
        return d[name]
    parts = name.split("_")
    return d.get(parts[0] + "".join(p.title() for p in parts[1:]), default)


def timestamp_us(ts: Any, where: str = "") -> int:
    """Microseconds since the epoch of a protobuf ``Timestamp`` (RFC 3339 string or ``{seconds, nanos}``)."""
    if isinstance(ts, dict):
        return int(ts.get("seconds", 0)) * 1_000_000 + int(ts.get("nanos", 0)) // 1000
    m = _TS.match(str(ts))
    if not m:
        raise DatasetLayoutError(f"ddad: {where}: timestamp {ts!r} is not RFC 3339 (YYYY-MM-DDThh:mm:ss[.f]Z)")
    y, mo, d, h, mi, s, frac, tz = m.groups()
    sec = calendar.timegm((int(y), int(mo), int(d), int(h), int(mi), int(s), 0, 0, 0))
    if tz != "Z":
        sign = 1 if tz[0] == "+" else -1
        sec -= sign * (int(tz[1:3]) * 3600 + int(tz[4:6]) * 60)
    return sec * 1_000_000 + int(((frac or "") + "000000")[:6])


def pose_matrix(p: Optional[Dict[str, Any]]) -> np.ndarray:
    """4x4 of a DGP ``Pose`` (all-zero or absent: identity, as DGP's ``get_datum_pose``)."""
    m = np.eye(4)
    if not p:
        return m
    t, r = _get(p, "translation", {}) or {}, _get(p, "rotation", {}) or {}
    q = np.array([float(r.get(k, 0.0)) for k in ("qw", "qx", "qy", "qz")])
    if np.linalg.norm(q) > 0:
        m[:3, :3] = qvec_to_rotmat(q)
    m[:3, 3] = [float(t.get(k, 0.0)) for k in ("x", "y", "z")]
    return m


@dataclass
class DGPDatum:
    key: str
    name: str            # sensor name, lower case
    kind: str            # "image" or "point_cloud"
    filename: str        # absolute path
    pose: np.ndarray     # (4, 4) sensor-to-world
    timestamp_us: int


class DGPScene:
    """One ``scene_<sha1>.json`` with its calibration files."""

    def __init__(self, scene_json: str) -> None:
        self.path, self.dir = scene_json, os.path.dirname(os.path.abspath(scene_json))
        try:
            with open(scene_json, "r", encoding="utf-8") as f:
                raw = json.load(f)
        except (OSError, ValueError) as e:
            raise DatasetLayoutError(f"ddad: cannot read DGP scene {scene_json}: {e}") from None
        self.name = str(raw.get("name", os.path.basename(self.dir)))
        self.data: Dict[str, DGPDatum] = {}
        for d in raw.get("data", []):
            value = d.get("datum", {})
            kind = "image" if "image" in value else "point_cloud" if ("point_cloud" in value or "pointCloud" in value) else ""
            if not kind:
                continue
            body = value.get("image") or _get(value, "point_cloud")
            ident = d.get("id", {})
            self.data[d["key"]] = DGPDatum(d["key"], str(ident.get("name", "")).lower(), kind,
                                           os.path.join(self.dir, body["filename"]), pose_matrix(body.get("pose")),
                                           timestamp_us(ident.get("timestamp", "1970-01-01T00:00:00Z"), scene_json))
        self.samples: List[Dict[str, Any]] = []
        for s in raw.get("samples", []):
            datums = {self.data[k].name: self.data[k] for k in _get(s, "datum_keys", []) if k in self.data}
            self.samples.append({"timestamp_us": timestamp_us(s.get("id", {}).get("timestamp", "1970-01-01T00:00:00Z"),
                                                              scene_json),
                                 "calibration_key": _get(s, "calibration_key", ""), "datums": datums})
        if not self.samples:
            raise DatasetLayoutError(f"ddad: DGP scene {scene_json} has no samples")
        self._calib: Dict[str, Dict[str, Tuple[np.ndarray, Dict[str, float]]]] = {}

    def calibration(self, key: str) -> Dict[str, Tuple[np.ndarray, Dict[str, float]]]:
        """``{sensor name (lower case): (K (3, 3), distortion coefficients that are non-zero)}``."""
        if key not in self._calib:
            path = os.path.join(self.dir, "calibration", f"{key}.json")
            try:
                with open(path, "r", encoding="utf-8") as f:
                    raw = json.load(f)
            except (OSError, ValueError) as e:
                raise DatasetLayoutError(f"ddad: cannot read calibration {path}: {e}") from None
            out = {}
            for name, intr in zip(raw.get("names", []), raw.get("intrinsics", [])):
                K = np.array([[float(intr.get("fx", 0)), float(intr.get("skew", 0)), float(intr.get("cx", 0))],
                              [0.0, float(intr.get("fy", 0)), float(intr.get("cy", 0))], [0.0, 0.0, 1.0]])
                dist = {k: float(intr[k]) for k in _DISTORTION if float(intr.get(k, 0) or 0) != 0}
                out[str(name).lower()] = (K, dist)
            self._calib[key] = out
        return self._calib[key]

    def point_cloud_world(self, datum: DGPDatum) -> np.ndarray:
        """LiDAR points (N, 3) in the scene's world frame."""
        try:
            with np.load(datum.filename) as z:
                X = z["data"]
        except (OSError, KeyError, ValueError) as e:
            raise DatasetLayoutError(f"ddad: cannot read point cloud {datum.filename} (key 'data'): {e}") from None
        if X.dtype.fields is not None:
            X = np.stack([X["X"], X["Y"], X["Z"]], 1)
        X = np.asarray(X, np.float64).reshape(len(X), -1)[:, :3]
        return X @ datum.pose[:3, :3].T + datum.pose[:3, 3]


def project_depth(points_world: np.ndarray, K: np.ndarray, pose_cw: np.ndarray, shape: Tuple[int, int]) -> np.ndarray:
    """Sparse depth ``(H, W)`` float32 of world points seen by a camera with world-to-camera ``pose_cw``
    (DGP's truncating projection; the nearest point per pixel wins)."""
    h, w = shape
    Xc = points_world @ pose_cw[:3, :3].T + pose_cw[:3, 3]
    z = Xc[:, 2]
    front = z > 0
    Xc, z = Xc[front], z[front]
    uvw = Xc @ np.asarray(K, np.float64).T
    u = (uvw[:, 0] / z).astype(np.int64)
    v = (uvw[:, 1] / z).astype(np.int64)
    ok = (u >= 0) & (u < w) & (v >= 0) & (v < h)
    u, v, z = u[ok], v[ok], z[ok]
    depth = np.full(h * w, np.inf)
    np.minimum.at(depth, v * w + u, z)     # the nearest point of each pixel (unbuffered, so repeats count)
    depth[np.isinf(depth)] = 0.0
    return depth.reshape(h, w).astype(np.float32)


def convert_ddad_scene(scene_json: str, out_dir: str, split: str, cameras: Sequence[str] = DDAD_CAMERAS,
                       lidar: str = "lidar", log: Optional[Callable[[str], None]] = None) -> List[Dict[str, Any]]:
    """Write ``out_dir/<split>/<us>_<CAMERA>.npz`` for every sample and camera of one scene; returns the
    split-file entries (``timestamp``, ``timestamp_back``, ``timestamp_forward``, ``Camera``, ``scene``)."""
    scene = DGPScene(scene_json)
    folder = os.path.join(out_dir, split)
    os.makedirs(folder, exist_ok=True)
    cams = [c.lower() for c in cameras]
    warned = set()
    for s in scene.samples:
        if lidar.lower() not in s["datums"]:
            raise DatasetLayoutError(f"ddad: a sample of {scene_json} has no '{lidar}' point cloud to make depth from")
        pts = scene.point_cloud_world(s["datums"][lidar.lower()])
        calib = scene.calibration(s["calibration_key"])
        for cam in cams:
            if cam not in s["datums"]:
                continue
            d = s["datums"][cam]
            if cam not in calib:
                raise DatasetLayoutError(f"ddad: calibration {s['calibration_key']} of {scene_json} has no {cam}")
            K, dist = calib[cam]
            if dist and cam not in warned and log is not None:
                log(f"ddad: {scene.name} {cam.upper()} has distortion {dist}; ignored, as DGP's depth does")
                warned.add(cam)
            rgb = read_image(d.filename)
            depth = project_depth(pts, K, invert_pose(d.pose), rgb.shape[:2])
            path = os.path.join(folder, f"{s['timestamp_us']}_{cam.upper()}.npz")
            with atomic_write(path) as f:
                np.savez_compressed(f, rgb=np.ascontiguousarray(rgb[:, :, ::-1]), depth=depth, pose=d.pose,
                                    intrinsics=K)
    entries = []
    ts = [s["timestamp_us"] for s in scene.samples]
    for i, s in enumerate(scene.samples):
        for cam in cams:
            if cam not in s["datums"]:
                continue
            e: Dict[str, Any] = {"timestamp": ts[i], "Camera": cam.upper(), "scene": scene.name}
            if i > 0 and cam in scene.samples[i - 1]["datums"]:
                e["timestamp_back"] = ts[i - 1]
            if i + 1 < len(ts) and cam in scene.samples[i + 1]["datums"]:
                e["timestamp_forward"] = ts[i + 1]
            entries.append(e)
    return entries


def convert_ddad(dataset_json: str, out_root: str, splits: Sequence[str] = ("train", "val"),
                 cameras: Sequence[str] = DDAD_CAMERAS, lidar: str = "lidar",
                 log: Optional[Callable[[str], None]] = None) -> str:
    """Convert the scenes of ``ddad.json`` for ``splits``; writes ``out_root/DDAD_video.json`` and returns its path."""
    try:
        with open(dataset_json, "r", encoding="utf-8") as f:
            raw = json.load(f)
    except (OSError, ValueError) as e:
        raise DatasetLayoutError(f"ddad: cannot read {dataset_json}: {e}") from None
    base = os.path.dirname(os.path.abspath(dataset_json))
    table = {_SPLITS.get(str(k), str(k)): v for k, v in (_get(raw, "scene_splits", {}) or {}).items()}
    out: Dict[str, List[Dict[str, Any]]] = {}
    for split in splits:
        if split not in table:
            raise DatasetLayoutError(f"ddad: {dataset_json} has no '{split}' split (it has {', '.join(table)})")
        entries = []
        for fn in table[split].get("filenames", []):
            if log is not None:
                log(f"ddad: converting {fn} ({split})")
            entries += convert_ddad_scene(os.path.join(base, fn), out_root, split, cameras, lidar, log)
        out[split] = entries
    path = os.path.join(out_root, "DDAD_video.json")
    with atomic_write(path) as f:
        f.write(json.dumps(out, indent=1).encode("utf-8"))
    return path
