"""Tiny DDAD- and KITTI-Eigen-layout folders in their real file formats, with known values.

DDAD: ``<root>/<split>/<timestamp>_<CAMERA>.npz`` (rgb BGR uint8, depth, pose camera-to-world,
intrinsics) at the native 1216x1936 (compressed, mostly constant, so small and quick), and the
split json. KITTI: raw-drive folders (``image_02``, ``oxts``, the three calibration files), the
annotated depth PNGs (uint16 = depth * 256) and a split list, at KITTI's 1242x375.
"""

from __future__ import annotations

import json
import math
import os
from typing import Dict, List, Optional, Sequence

import numpy as np
from PIL import Image

DDAD_H, DDAD_W = 1216, 1936
FX = 2120.0


def ddad_pose(ts: int) -> np.ndarray:
    """Camera-to-world pose of frame ``ts``: moving 0.5 m per 100 along x, a slight yaw."""
    a = 0.001 * ts
    p = np.eye(4)
    p[:3, :3] = [[math.cos(a), 0, math.sin(a)], [0, 1, 0], [-math.sin(a), 0, math.cos(a)]]
    p[:3, 3] = [0.005 * ts, 0.0, 1.0]
    return p


def write_ddad_frame(path: str, ts: int, *, value: int = 0, depth_fn=None, fx: float = FX) -> None:
    """One npz frame: rgb B=10, G=20 + value, R=30; ``depth_fn(depth)`` fills the depth map in place."""
    rgb = np.zeros((DDAD_H, DDAD_W, 3), np.uint8)
    rgb[..., 0], rgb[..., 1], rgb[..., 2] = 10, 20 + value, 30
    depth = np.zeros((DDAD_H, DDAD_W), np.float32)
    if depth_fn is not None:
        depth_fn(depth)
    K = np.array([[fx, 0, 968.0], [0, fx, 608.0], [0, 0, 1]])
    os.makedirs(os.path.dirname(path), exist_ok=True)
    np.savez_compressed(path, rgb=rgb, depth=depth, pose=ddad_pose(ts), intrinsics=K)


def make_ddad(root: str, split: str = "val", cameras: Sequence[str] = ("CAMERA_01",), times: Sequence[int] = (100, 200, 300),
              depth_fns: Optional[Dict[int, object]] = None, values: Optional[Dict[int, int]] = None,
              json_entries: Optional[List[dict]] = None) -> str:
    for cam in cameras:
        for ts in times:
            write_ddad_frame(os.path.join(root, split, f"{ts}_{cam}.npz"), ts, value=(values or {}).get(ts, 0),
                             depth_fn=(depth_fns or {}).get(ts))
    if json_entries is not None:
        with open(os.path.join(root, "DDAD_video.json"), "w") as f:
            json.dump({split: json_entries}, f)
    return root


# ----------------------------------------------------------------------------------------- KITTI
KITTI_H, KITTI_W = 375, 1242
DATE, DRIVE = "2011_09_26", "0002"
SEQ = f"{DATE}_drive_{DRIVE}_sync"
R_VELO_CAM = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])   # velodyne x forward -> camera z
P2 = np.array([[700.0, 0, 600.0, 700.0 * 0.06], [0, 700.0, 180.0, 0], [0, 0, 1.0, 0]])
METRE_LON = 180.0 / (math.pi * 6378137.0)       # degrees of longitude per metre east at latitude 0


def kitti_image(frame: int) -> np.ndarray:
    """R = x mod 256, G = y, B = frame: every pixel says where it came from."""
    ys, xs = np.mgrid[0:KITTI_H, 0:KITTI_W]
    return np.stack([xs % 256, ys, np.full_like(xs, frame)], -1).astype(np.uint8)


def make_kitti(root: str, frames=(3, 5, 7), refs=(5,), yaw: Optional[Dict[int, float]] = None,
               gt: Optional[Dict[int, Dict[tuple, float]]] = None, part: str = "val") -> str:
    """Drive ``SEQ`` with ``frames``; frame f is f/2 metres east at latitude 0 (yaw per ``yaw``)."""
    raw = os.path.join(root, "rawdata", DATE)
    drive = os.path.join(raw, SEQ)
    os.makedirs(os.path.join(drive, "image_02", "data"), exist_ok=True)
    os.makedirs(os.path.join(drive, "oxts", "data"), exist_ok=True)
    with open(os.path.join(raw, "calib_cam_to_cam.txt"), "w") as f:
        f.write("calib_time: 09-Jan-2012 13:57:47\ncorner_dist: 9.950000e-02\n")
        f.write("R_rect_00: " + " ".join(map(str, np.eye(3).ravel())) + "\n")
        f.write("P_rect_02: " + " ".join(map(str, P2.ravel())) + "\n")
    with open(os.path.join(raw, "calib_velo_to_cam.txt"), "w") as f:
        f.write("calib_time: 15-Mar-2012 11:37:16\nR: " + " ".join(map(str, R_VELO_CAM.ravel())) + "\nT: 0 0 0\n")
    with open(os.path.join(raw, "calib_imu_to_velo.txt"), "w") as f:
        f.write("calib_time: 25-May-2012 16:47:16\nR: 1 0 0 0 1 0 0 0 1\nT: 0 0 0\n")
    for fr in frames:
        Image.fromarray(kitti_image(fr)).save(os.path.join(drive, "image_02", "data", f"{fr:010d}.png"))
        packet = [0.0, fr * 0.5 * METRE_LON, 10.0, 0.0, 0.0, (yaw or {}).get(fr, 0.0)] + [0.0] * 19 + [4, 11, 6, 6, 6]
        with open(os.path.join(drive, "oxts", "data", f"{fr:010d}.txt"), "w") as f:
            f.write(" ".join(str(v) for v in packet) + "\n")
    gt_dir = os.path.join(root, part, SEQ, "proj_depth", "groundtruth", "image_02")
    os.makedirs(gt_dir, exist_ok=True)
    for r in refs:
        raw16 = np.zeros((KITTI_H, KITTI_W), np.uint16)
        for (y, x), d in (gt or {}).get(r, {(25, 16): 12.5}).items():
            raw16[y, x] = int(round(d * 256))
        Image.fromarray(raw16).save(os.path.join(gt_dir, f"{r:010d}.png"))
    os.makedirs(os.path.join(root, "data_split"), exist_ok=True)
    with open(os.path.join(root, "data_split", "kitti_eigen_test.txt"), "w") as f:
        f.write("".join(f"{DATE} {DRIVE} {part} {r}\n" for r in refs))
    return root
