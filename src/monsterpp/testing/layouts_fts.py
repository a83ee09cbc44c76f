"""Tiny copies of the Full Training Set extras and DrivingStereo in their real layouts (as
:mod:`monsterpp.testing.layouts`): raw encodings written with plain numpy / h5py / OpenEXR, known GT returned."""

from __future__ import annotations

import gzip
import json
import os
from typing import Tuple

import numpy as np

from monsterpp.io.formats import write_image, write_pfm
from monsterpp.testing.layouts import Truth, _calib, _mk, _pair, _png, stereo_pair


def _depth(h: int, w: int, lo: float, hi: float) -> np.ndarray:
    z = np.linspace(lo, hi, h * w).reshape(h, w).astype(np.float32)
    z[0, 0] = 0.0  # no depth: invalid
    return z


def _exr(path: str, arr: np.ndarray, channel: str = "Y") -> None:
    import OpenEXR
    OpenEXR.File({"type": OpenEXR.scanlineimage}, {channel: np.ascontiguousarray(arr, np.float32)}).write(_mk(path))


def make_va(root: str, layout: str = "official", h: int = 12, w: int = 20) -> Tuple[str, Truth]:
    truth: Truth = {}
    for i in range(2):
        name = f"{i:08d}.png"
        _pair(f"{root}/camera_0/{name}", f"{root}/camera_1/{name}", h, w, 2, 20 + i)
        z = _depth(h, w, 0.5 + i, 6.0)
        if layout == "official":
            write_pfm(_mk(f"{root}/gt_depth_camera_0/{i:06d}.pfm"), z)
        else:
            write_pfm(_mk(f"{root}/gt_depth_rectify/cam0_frame{i:04d}.depth.pfm"), z)
            write_pfm(_mk(f"{root}/gt_depth_rectify/cam1_frame{i:04d}.depth.pfm"), z * 2)  # the right view, unused
        valid = z > 1e-6
        truth[name] = {"disp": np.where(valid, 320 * 0.131202 / np.maximum(z, 1e-6), 0).astype(np.float32), "valid": valid}
    return root, truth


def make_simsin(root: str, h: int = 12, w: int = 20) -> Tuple[str, Truth]:
    d = os.path.join(root, "SimSIN", "baseline_13cm", "replica", "apartment_0", "seq0")
    _pair(f"{d}/000_0.png", f"{d}/000_1.png", h, w, 2, 30)
    z = _depth(h, w, 0.3, 9.0)
    np.save(_mk(f"{d}/000_0_depth.npy"), z)
    valid = z > 1e-6
    return root, {"SimSIN/baseline_13cm/replica/apartment_0/seq0/000_0.png":
                  {"disp": np.where(valid, 256 * 0.131202 / np.maximum(z, 1e-6), 0).astype(np.float32), "valid": valid}}


def make_unrealstereo4k(root: str, h: int = 12, w: int = 20) -> Tuple[str, Truth]:
    sd = os.path.join(root, "00000")
    _pair(f"{sd}/Image0/00001.jpg", f"{sd}/Image1/00001.jpg", h, w, 2, 31)
    disp = np.linspace(0.5, 400.0, h * w).reshape(h, w).astype(np.float32)
    disp[0, :3] = [0.0, np.inf, np.nan]
    np.save(_mk(f"{sd}/Disp0/00001.npy"), disp)
    valid = np.isfinite(disp) & (disp > 0)
    return root, {"00000/Image0/00001.jpg": {"disp": np.where(valid, disp, 0), "valid": valid}}


def make_spring(root: str, h: int = 12, w: int = 20) -> Tuple[str, Truth]:
    import h5py
    sd = os.path.join(root, "train", "0001")
    _pair(f"{sd}/frame_left/frame_left_0001.png", f"{sd}/frame_right/frame_right_0001.png", h, w, 2, 32)
    full = np.linspace(1.0, 90.0, 4 * h * w).reshape(2 * h, 2 * w).astype(np.float32)
    full[0, 0] = np.nan  # no GT
    full[1::2, :] = -7.0  # the rows the reader must skip
    with h5py.File(_mk(f"{sd}/disp1_left/disp1_left_0001.dsp5"), "w") as f:
        f.create_dataset("disparity", data=full)
    d = np.nan_to_num(full[::2, ::2], nan=0.0)
    return root, {"train/0001/frame_left/frame_left_0001.png": {"disp": d, "valid": d > 0}}


def make_stereoblur(root: str, h: int = 12, w: int = 20) -> Tuple[str, Truth]:
    sd = os.path.join(root, "HD720-02-15-53-26", "seq_1")
    disp = np.linspace(1.0, 60.0, h * w).reshape(h, w).astype(np.float32)
    disp[0, :2] = [0.0, np.inf]
    valid = np.isfinite(disp) & (disp > 0)
    truth: Truth = {}
    for folder in ("image_left", "image_left_blur_ga"):
        right = folder.replace("left", "right")
        _pair(f"{sd}/{folder}/0001.png", f"{sd}/{right}/0001.png", h, w, 2, 33)
        truth[f"HD720-02-15-53-26/seq_1/{folder}/0001.png"] = {"disp": np.where(valid, disp, 0), "valid": valid}
    _exr(f"{sd}/disparity_left/0001.exr", disp)
    return root, truth


def dynamic_replica_frames(h: int, w: int, fx_ndc: float = 2.0, baseline: float = 0.5):
    def frame(cam: str, num: int, tx: float) -> dict:
        return {"sequence_name": "scene_a", "frame_number": num, "frame_timestamp": num / 30.0,
                "camera_name": cam,
                "image": {"path": f"scene_a/images/scene_a_{cam}-{num:04d}.png", "size": [h, w]},
                "depth": {"path": f"scene_a/depths/scene_a_{cam}-{num:04d}.geometric.png", "scale_adjustment": 1.0,
                          "mask_path": None},
                "viewpoint": {"R": [[1, 0, 0], [0, 1, 0], [0, 0, 1]], "T": [tx, 0.0, 0.0],
                              "focal_length": [fx_ndc, fx_ndc * w / h], "principal_point": [0.0, 0.0],
                              "intrinsics_format": "ndc_norm_image_bounds"}}
    # the official list orders all left frames, then all right frames; we shuffle to test the pairing
    return [frame("right", 1, baseline), frame("left", 0, 0.0), frame("left", 1, 0.0), frame("right", 0, baseline)]


def make_dynamic_replica(root: str, h: int = 12, w: int = 20) -> Tuple[str, Truth]:
    base = os.path.join(root, "train")
    frames = dynamic_replica_frames(h, w)
    with gzip.open(_mk(f"{base}/frame_annotations_train.jgz"), "wt", encoding="utf8") as f:
        json.dump(frames, f)
    truth: Truth = {}
    scale = 2.0 * w / 2 * 0.5  # fx_px = f_ndc * W / 2, times the baseline
    for num in (0, 1):
        lt, rt = stereo_pair(h, w, 2, 34 + num)
        write_image(_mk(f"{base}/scene_a/images/scene_a_left-{num:04d}.png"), lt)
        write_image(_mk(f"{base}/scene_a/images/scene_a_right-{num:04d}.png"), rt)
        z = _depth(h, w, 0.5 + num, 8.0).astype(np.float16)
        _png(f"{base}/scene_a/depths/scene_a_left-{num:04d}.geometric.png", z.view(np.uint16))
        zf = z.astype(np.float32)
        valid = zf > 1e-5
        truth[f"scene_a/{num:06d}"] = {"disp": np.where(valid, scale / np.maximum(zf, 1e-5), 0).astype(np.float32),
                                       "valid": valid}
    return root, truth


def make_drivingstereo(root: str, h: int = 10, w: int = 22) -> Tuple[str, Truth]:
    """train (1 seq, 1 frame), test (1), each weather half (2) + full (1, at 2x size)."""
    truth: Truth = {}
    raw = (np.arange(h * w).reshape(h, w) * 97 % 20000).astype(np.uint16)
    raw[0, :3] = 0
    seq, frame = "2018-07-09-16-11-56", "2018-07-09-16-11-56_2018-07-09-16-11-56-502"
    for split in ("train", "test"):
        _pair(f"{root}/{split}-left-image/{seq}/{frame}.jpg", f"{root}/{split}-right-image/{seq}/{frame}.jpg", h, w, 2, 40)
        _png(_mk(f"{root}/{split}-disparity-map/{seq}/{frame}.png"), raw)
        truth[f"{split}/{seq}/{frame}"] = {"disp": raw / 256.0, "valid": raw > 0}
    for k, weather in enumerate(("sunny", "cloudy", "foggy", "rainy")):
        wd = os.path.join(root, weather)
        for i in range(2):
            name = f"2018-10-1{k}-09-30-39_2018-10-1{k}-09-30-5{i}-123"
            _pair(f"{wd}/left-image-half-size/{name}.jpg", f"{wd}/right-image-half-size/{name}.jpg", h, w, 2, 41 + i)
            r = (raw + 256 * (k + 1)).astype(np.uint16)
            r[0, :3] = 0
            _png(_mk(f"{wd}/disparity-map-half-size/{name}.png"), r)
            truth[f"{weather}/half/{name}"] = {"disp": r / 256.0, "valid": r > 0}
        name = f"2018-10-1{k}-09-30-39_2018-10-1{k}-09-30-50-123"
        _pair(f"{wd}/left-image-full-size/{name}.png", f"{wd}/right-image-full-size/{name}.png", 2 * h, 2 * w, 4, 45)
        full = np.repeat(np.repeat(raw, 2, 0), 2, 1)
        _png(_mk(f"{wd}/disparity-map-full-size/{name}.png"), full)
        truth[f"{weather}/full/{name}"] = {"disp": full / 128.0, "valid": full > 0}
    return root, truth


def make_irs(root: str, h: int = 12, w: int = 20) -> Tuple[str, Truth]:
    sd = os.path.join(root, "ArchVizInterior03Data")
    _pair(f"{sd}/left_image/l_1.png", f"{sd}/right_image/r_1.png", h, w, 2, 50)
    disp = np.linspace(1.0, 100.0, h * w).reshape(h, w).astype(np.float32)
    _exr(f"{sd}/depth/d_1.exr", disp)
    return root, {"ArchVizInterior03Data/left_image/l_1.png": {"disp": disp, "valid": np.ones((h, w), bool)}}


def make_middlebury_legacy(root: str, h: int = 12, w: int = 20) -> Tuple[str, Truth]:
    sd = os.path.join(root, "Art")
    _pair(f"{sd}/view1.png", f"{sd}/view5.png", h, w, 2, 51)
    raw = np.full((h, w), 2, np.uint8)
    raw[0, 0] = 0
    _png(f"{sd}/disp1.png", raw)
    return root, {"Art": {"disp": raw.astype(np.float32), "valid": raw > 0}}


def make_middlebury2021(root: str, h: int = 12, w: int = 20) -> Tuple[str, Truth]:
    sd = os.path.join(root, "data", "artroom1")
    _pair(f"{sd}/im0.png", f"{sd}/im1.png", h, w, 2, 52)
    write_pfm(f"{sd}/disp0.pfm", np.full((h, w), 2.0, np.float32))
    _calib(f"{sd}/calib.txt", w, h, ndisp=16)
    return root, {"artroom1/im1": {"disp": np.full((h, w), 2.0, np.float32), "valid": np.ones((h, w), bool)}}
