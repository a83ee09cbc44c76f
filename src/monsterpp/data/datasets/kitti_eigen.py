"""The KITTI Eigen split for multi-view depth, as AFNet / MaGNet read it (``../shared/reference/mvs.md`` 1b, 2).

Layout::

    <root>/rawdata/<date>/calib_cam_to_cam.txt, calib_imu_to_velo.txt, calib_velo_to_cam.txt
    <root>/rawdata/<date>/<date>_drive_<drive>_sync/image_02/data/<frame:010d>.png     left colour camera
    <root>/rawdata/<date>/<date>_drive_<drive>_sync/oxts/data/<frame:010d>.txt         GPS/IMU packets
    <root>/{train,val}/<date>_drive_<drive>_sync/proj_depth/groundtruth/image_02/<frame:010d>.png
                                                      KITTI depth "annotated" maps, uint16 / 256 = m, 0 = none
    split list: lines "<date> <drive> <train|val> <frame>"

The split files (``kitti_eigen_{train,val,test}.txt``; test = the 652 Eigen frames with annotated
depth) come from MaGNet (github.com/baegwangbin/MaGNet, ``data_split/``; AFNet ships byte-identical
copies). Their licence is not stated, so they are not shipped here: pass ``split_file`` or put them
in ``<root>/data_split/``.

Views: reference ``t``, then ``t - 2``, ``t + 2`` (``offsets``). Poses from OXTS as pykitti computes
them: per frame ``T_w_imu`` = rotation ``Rz(yaw) Ry(pitch) Rx(roll)`` and a Mercator translation
(``scale = cos(lat0)``; ``tx = scale * lon * pi * r / 180``, ``ty = scale * r * ln tan((90 + lat) pi / 360)``,
``tz = alt``, ``r = 6378137``) relative to the first loaded frame, whose latitude gives ``lat0`` (pykitti
loads ``[t-2, t, t+2]``, so that is ``t-2``); world-to-camera ``= T_cam2_imu inv(T_w_imu)`` with
``T_cam2_imu = T2 R_rect_00 T_velo_to_cam T_imu_to_velo`` (``T2``: the x shift
``P_rect_02[0, 3] / P_rect_02[0, 0]``), and ``K = P_rect_02[:3, :3]``. KITTI-benchmark crop 352x1216:
the bottom 352 rows, horizontally centred (``left = (W - 1216) // 2``), for images and depth alike,
principal point shifted. Depth range 1-60 m (AFNet's bins and evaluation caps).
"""

from __future__ import annotations

import math
import os
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np
from PIL import Image, UnidentifiedImageError

from monsterpp.io.formats import read_image

from .base import DatasetLayoutError, PathLike, Sample
from .mvs_base import MVSDataset, MVSRecord, crop_views

__all__ = ["KITTIEigen", "read_calib_file", "cam2_calibration", "read_oxts", "oxts_poses", "read_depth_png16",
           "KB_CROP", "EARTH_RADIUS"]

KB_CROP = (352, 1216)
EARTH_RADIUS = 6378137.0
SPLIT_HINT = ("the split lists kitti_eigen_{train,val,test}.txt are MaGNet's (github.com/baegwangbin/MaGNet, folder "
              "data_split; AFNet ships identical copies); they are not bundled here because their licence is not "
              "stated: pass the file (--split-file) or copy it to <root>/data_split/")


def read_calib_file(path: str) -> Dict[str, np.ndarray]:
    """``key: numbers`` lines of a KITTI calibration file (non-numeric values such as dates skipped)."""
    if not os.path.isfile(path):
        raise DatasetLayoutError(f"kitti_eigen: calibration file {path} is missing")
    out: Dict[str, np.ndarray] = {}
    with open(path, "r", encoding="utf-8", errors="replace") as f:
        for line in f:
            if ":" not in line:
                continue
            key, value = line.split(":", 1)
            try:
                out[key.strip()] = np.array([float(x) for x in value.split()])
            except ValueError:
                continue
    return out


def _rigid(calib: Dict[str, np.ndarray], path: str) -> np.ndarray:
    if "R" not in calib or "T" not in calib or calib["R"].size != 9 or calib["T"].size != 3:
        raise DatasetLayoutError(f"kitti_eigen: {path} needs 'R:' (9 values) and 'T:' (3 values)")
    m = np.eye(4)
    m[:3, :3], m[:3, 3] = calib["R"].reshape(3, 3), calib["T"]
    return m


def cam2_calibration(calib_dir: str) -> Tuple[np.ndarray, np.ndarray]:
    """``(K (3, 3), T_cam2_imu (4, 4))`` of a drive date's calibration folder (pykitti's composition)."""
    p_imu, p_velo, p_cam = (os.path.join(calib_dir, f) for f in
                            ("calib_imu_to_velo.txt", "calib_velo_to_cam.txt", "calib_cam_to_cam.txt"))
    T_velo_imu = _rigid(read_calib_file(p_imu), p_imu)
    T_cam0_velo = _rigid(read_calib_file(p_velo), p_velo)
    cc = read_calib_file(p_cam)
    for k, n in (("P_rect_02", 12), ("R_rect_00", 9)):
        if k not in cc or cc[k].size != n:
            raise DatasetLayoutError(f"kitti_eigen: {p_cam} needs '{k}:' with {n} values")
    P2 = cc["P_rect_02"].reshape(3, 4)
    R0 = np.eye(4)
    R0[:3, :3] = cc["R_rect_00"].reshape(3, 3)
    T2 = np.eye(4)
    T2[0, 3] = P2[0, 3] / P2[0, 0]
    return P2[:3, :3].copy(), T2 @ R0 @ T_cam0_velo @ T_velo_imu


def read_oxts(path: str) -> np.ndarray:
    """The numbers of one OXTS packet file (lat, lon, alt, roll, pitch, yaw, ...; at least 6)."""
    if not os.path.isfile(path):
        raise DatasetLayoutError(f"kitti_eigen: OXTS file {path} is missing")
    with open(path, "r", encoding="utf-8", errors="replace") as f:
        tokens = f.read().split()
    try:
        vals = np.array([float(t) for t in tokens])
    except ValueError:
        raise DatasetLayoutError(f"kitti_eigen: {path} is not an OXTS packet (non-numeric values)") from None
    if vals.size < 6:
        raise DatasetLayoutError(f"kitti_eigen: {path} holds {vals.size} values; an OXTS packet has 30")
    return vals


def _rot(axis: int, a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    i, j = [(1, 2), (0, 2), (0, 1)][axis]
    m = np.eye(3)
    m[i, i], m[j, j] = c, c
    # x and z: [[c, -s], [s, c]] on (i, j); y: [[c, s], [-s, c]] on (x, z)
    m[i, j], m[j, i] = (s, -s) if axis == 1 else (-s, s)
    return m


def oxts_poses(packets: Sequence[np.ndarray]) -> List[np.ndarray]:
    """``T_w_imu`` (4, 4) of each packet, in an East-North-Up frame at the first packet (pykitti)."""
    scale = math.cos(packets[0][0] * math.pi / 180.0)
    out, origin = [], None
    for p in packets:
        lat, lon, alt, roll, pitch, yaw = (float(x) for x in p[:6])
        t = np.array([scale * lon * math.pi * EARTH_RADIUS / 180.0,
                      scale * EARTH_RADIUS * math.log(math.tan((90.0 + lat) * math.pi / 360.0)), alt])
        if origin is None:
            origin = t
        m = np.eye(4)
        m[:3, :3] = _rot(2, yaw) @ _rot(1, pitch) @ _rot(0, roll)
        m[:3, 3] = t - origin
        out.append(m)
    return out


def read_depth_png16(path: str) -> np.ndarray:
    """A KITTI depth map: 16-bit PNG of ``depth * 256`` (0 = no depth) -> float32 metres."""
    try:
        with Image.open(path) as im:
            im.load()
            if im.mode not in ("I;16", "I;16B", "I;16L", "I"):
                raise DatasetLayoutError(f"kitti_eigen: depth map {path} is {im.mode}, not a 16-bit PNG (depth * 256)")
            raw = np.asarray(im).astype(np.float32)
    except (UnidentifiedImageError, OSError) as e:
        raise DatasetLayoutError(f"kitti_eigen: cannot read depth map {path}: {e}") from None
    return raw / 256.0


class KITTIEigen(MVSDataset):
    """KITTI raw drives + annotated depth over the Eigen split list (module docstring)."""

    name = "kitti_eigen"
    layout = ("<root>/rawdata/<date>/calib_{cam_to_cam,imu_to_velo,velo_to_cam}.txt\n"
              "<root>/rawdata/<date>/<date>_drive_<drive>_sync/{image_02,oxts}/data/<frame:010d>.{png,txt}\n"
              "<root>/{train,val}/<date>_drive_<drive>_sync/proj_depth/groundtruth/image_02/<frame:010d>.png\n"
              "split list (kitti_eigen_test.txt, MaGNet's): '<date> <drive> <train|val> <frame>' per line")
    depth_range = (1.0, 60.0)

    def __init__(self, root: PathLike, split: str = "test", split_file: Optional[str] = None,
                 offsets: Sequence[int] = (-2, 2), crop: str = "kb") -> None:
        if crop not in ("kb", "none"):
            raise ValueError(f"kitti_eigen crop must be 'kb' (352x1216, the KITTI-benchmark crop) or 'none', got {crop!r}")
        if not offsets or 0 in offsets:
            raise ValueError(f"kitti_eigen offsets must be non-zero frame offsets of the sources, got {list(offsets)}")
        self.split, self.split_file, self.offsets, self.crop = split, split_file, tuple(int(o) for o in offsets), crop
        self._calib: Dict[str, Tuple[np.ndarray, np.ndarray]] = {}
        super().__init__(root)

    def _list(self) -> str:
        if self.split_file is not None:
            if not os.path.isfile(self.split_file):
                raise DatasetLayoutError(f"kitti_eigen: split file {self.split_file} not found; {SPLIT_HINT}")
            return self.split_file
        fn = f"kitti_eigen_{self.split}.txt"
        for cand in (os.path.join(self.root, "data_split", fn), os.path.join(self.root, fn)):
            if os.path.isfile(cand):
                return cand
        raise DatasetLayoutError(f"kitti_eigen: no {fn} under {self.root} or {self.root}/data_split; {SPLIT_HINT}")

    def _scan(self) -> List[MVSRecord]:
        path = self._list()
        recs = []
        with open(path, "r", encoding="utf-8") as f:
            for n, line in enumerate(f, 1):
                tok = line.split()
                if not tok:
                    continue
                if len(tok) != 4 or tok[2] not in ("train", "val") or not tok[3].isdigit():
                    raise DatasetLayoutError(f"kitti_eigen: {path}:{n}: expected '<date> <drive> <train|val> <frame>', "
                                             f"got {line.strip()!r}")
                date, drive, part, frame = tok[0], tok[1], tok[2], int(tok[3])
                seq = f"{date}_drive_{drive}_sync"
                drive_dir = os.path.join(self.root, "rawdata", date, seq)
                frames = [frame] + [frame + o for o in self.offsets]
                if min(frames) < 0:
                    raise DatasetLayoutError(f"kitti_eigen: {path}:{n}: frame {frame} has no frame {min(frames)}")
                recs.append(MVSRecord(f"{seq}/{frame:010d}", {
                    "images": [os.path.join(drive_dir, "image_02", "data", f"{t:010d}.png") for t in frames],
                    "oxts": [os.path.join(drive_dir, "oxts", "data", f"{t:010d}.txt") for t in frames],
                    "depth": os.path.join(self.root, part, seq, "proj_depth", "groundtruth", "image_02",
                                          f"{frame:010d}.png"),
                    "calib": os.path.join(self.root, "rawdata", date), "frames": frames}))
        return recs

    def _calibration(self, calib_dir: str) -> Tuple[np.ndarray, np.ndarray]:
        if calib_dir not in self._calib:
            self._calib[calib_dir] = cam2_calibration(calib_dir)
        return self._calib[calib_dir]

    def _load(self, rec: MVSRecord) -> Sample:
        f = rec.files
        K, T_cam2_imu = self._calibration(f["calib"])
        images = [read_image(self._require(p, "image")) for p in f["images"]]
        h, w = images[0].shape[:2]
        for p, im in zip(f["images"][1:], images[1:]):
            if im.shape[:2] != (h, w):
                raise DatasetLayoutError(f"kitti_eigen: {p} is {im.shape[:2]}, the reference {f['images'][0]} is {(h, w)}")
        depth = read_depth_png16(self._require(f["depth"], "ground-truth depth map"))
        if depth.shape != (h, w):
            raise DatasetLayoutError(f"kitti_eigen: depth {f['depth']} is {depth.shape}, its image is {(h, w)}")
        # pykitti loads the frames in increasing order; the first fixes the Mercator scale and origin
        order = np.argsort(f["frames"], kind="stable")
        packets = [read_oxts(f["oxts"][i]) for i in order]
        T_w_imu = dict(zip(order.tolist(), oxts_poses(packets)))
        poses = np.stack([T_cam2_imu @ np.linalg.inv(T_w_imu[i]) for i in range(len(f["frames"]))])
        imgs, Ks = np.stack(images), np.repeat(K[None], len(images), 0)
        top = left = 0
        if self.crop == "kb":
            ch, cw = KB_CROP
            if h < ch or w < cw:
                raise DatasetLayoutError(f"kitti_eigen: {f['images'][0]} is {w}x{h}, smaller than the 1216x352 KB crop")
            top, left = h - ch, (w - cw) // 2
            imgs, Ks = crop_views(imgs, Ks, top, left, ch, cw)
            depth = depth[top:top + ch, left:left + cw]
        return {"images": imgs, "intrinsics": Ks, "poses": poses, "depth": depth,
                "meta": {"frames": list(f["frames"]), "crop": (top, left)}}
